name: tdof_npid_disturbance
description: "Thesis disturbance test (Table 5.5): TDOF-NPID, sigma = 2 d = 2 as appendix B passes it."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 50.0]
  arrhenius_unit: celsius
controller:
  type: tdof_npid
  gains: {kp: 1.0971, ki: 0.1237, kd: 0.6151, alpha: 0.0046, beta: 0.0463, n: 10.0, sigma: 2.0}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: steady
setpoint: {profile: constant, value: 50.0}
disturbance: {profile: step, initial: 0.0, final: 1.0, time: 0.0}
metrics: {kind: disturbance, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: tdof_npid_disturbance}
reference: {M_peak: 0.05, t_rcy: 2.89, IAE: 0.05}
