name: exponential_trajectory_celsius
description: "One batch hour following the yield-optimal trajectory T_d(t) = 54 + 71 exp(-0.025 t) (eq. 3.20) from C_A = 1, C_B = 0, T = 25 degC (eq. 5.2), TDOF-NPID with the Table 5.3 gains and clamping anti-windup; Arrhenius in celsius."
protocol: thesis
h: 0.05
duration: 3600.0
plant:
  initial_state: [1.0, 0.0, 25.0]
  arrhenius_unit: celsius
controller:
  type: tdof_npid
  gains: {kp: 1.0971, ki: 0.1237, kd: 0.6151, alpha: 0.0046, beta: 0.0463, n: 10.0, sigma: .inf}
  derivative_filter: coefficient
  anti_windup: clamping
  initial_output: 0.0
setpoint: {profile: exponential, offset: 54.0, amplitude: 71.0, rate: 0.025}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: tracking, w: 0.0}
graph: {mode: lockstep, namespace: exponential_trajectory_celsius}
