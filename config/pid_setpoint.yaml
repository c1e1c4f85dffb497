name: pid_setpoint
description: "Thesis setpoint test (Table 5.4): PID-TL, 25 -> 50 degC at t = 0, integral preset to u = 0."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 25.0]
  arrhenius_unit: celsius
controller:
  type: pid
  gains: {kp: 1.7684, ki: 3.2153, kd: 0.0702, alpha: 0.0, beta: 0.0, n: 10.0, sigma: .inf}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: 0.0
setpoint: {profile: step, initial: 25.0, final: 50.0, time: 0.0}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: setpoint, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: pid_setpoint}
reference: {Mp: 70.96, ts: 44.10, IAE: 293.73}
