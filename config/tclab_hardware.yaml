name: tclab_hardware
description: "Temperature Control Lab, the board on its USB port (real time, 15 lab-minutes): T1 23 -> 40 degC at t = 0 with the emulator's relay-tuned PID (config/tclab_step.yaml); re-tune on the board with the relay_autotuner node (README, A real plant). Start with the board at room temperature; set the setpoint's initial value to it."
h: 1.0
protocol: thesis                 # the lab starts from rest, the integral preset to initial_output
duration: 900.0
tclab: {hardware: true, port: ""}
controller:
  type: pid
  gains: {kp: 0.14814298146934102, ki: 0.0011821041553552432, kd: 1.3395014480929646, alpha: 0.0, beta: 0.0, n: 10.0, sigma: .inf}
  derivative_filter: coefficient
  anti_windup: clamping
  initial_output: 0.0
setpoint: {profile: step, initial: 23.0, final: 40.0, time: 0.0}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: setpoint, band: 0.0125, settling_base: final_value, w: 0.0}
graph: {mode: realtime, namespace: tclab, controller_timeout: 5.0}
