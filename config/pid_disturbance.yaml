name: pid_disturbance
description: "Thesis disturbance test (Table 5.5): PID-TL held at 50 degC, d = 1 from t = 0, integral preset to u0(50)."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 50.0]
  arrhenius_unit: celsius
controller:
  type: pid
  gains: {kp: 1.7684, ki: 3.2153, kd: 0.0702, alpha: 0.0, beta: 0.0, n: 10.0, sigma: .inf}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: steady
setpoint: {profile: constant, value: 50.0}
disturbance: {profile: step, initial: 0.0, final: 1.0, time: 0.0}
metrics: {kind: disturbance, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: pid_disturbance}
reference: {M_peak: 0.10, t_rcy: 1.52, IAE: 0.08}
