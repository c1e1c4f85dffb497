name: npid_disturbance
description: "Thesis disturbance test (Table 5.5): NPID, sigma = 2 d = 2 as appendix B passes it."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 50.0]
  arrhenius_unit: celsius
controller:
  type: npid
  gains: {kp: 1.8512, ki: 0.4491, kd: 0.5954, alpha: 0.0, beta: 0.0, n: 10.0, sigma: 2.0}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: steady
setpoint: {profile: constant, value: 50.0}
disturbance: {profile: step, initial: 0.0, final: 1.0, time: 0.0}
metrics: {kind: disturbance, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: npid_disturbance}
reference: {M_peak: 0.12, t_rcy: 13.25, IAE: 0.59}
