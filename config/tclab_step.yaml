name: tclab_step
description: "Temperature Control Lab (tclab emulator, lockstep): T1 23 -> 40 degC at t = 0, PID with the gains of the relay test at 40 degC (reactor-sim lab-tune config/tclab_step.yaml relay), clamping anti-windup; heater 2 off."
h: 1.0
protocol: thesis                 # the lab starts from rest, the integral preset to initial_output
duration: 900.0
tclab: {hardware: false, ambient: 23.0, seed: 0}
controller:
  type: pid
  gains: {kp: 0.14814298146934102, ki: 0.0011821041553552432, kd: 1.3395014480929646, alpha: 0.0, beta: 0.0, n: 10.0, sigma: .inf}
  derivative_filter: coefficient
  anti_windup: clamping
  initial_output: 0.0
setpoint: {profile: step, initial: 23.0, final: 40.0, time: 0.0}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: setpoint, band: 0.0125, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: tclab_step}
