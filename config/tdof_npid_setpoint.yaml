name: tdof_npid_setpoint
description: "Thesis setpoint test (Table 5.4): TDOF-NPID; appendix B passes sigma = d = 0 here, which reproduces the thesis only as no Gaussian gain (sigma = inf)."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 25.0]
  arrhenius_unit: celsius
controller:
  type: tdof_npid
  gains: {kp: 1.0971, ki: 0.1237, kd: 0.6151, alpha: 0.0046, beta: 0.0463, n: 10.0, sigma: .inf}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: 0.0
setpoint: {profile: step, initial: 25.0, final: 50.0, time: 0.0}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: setpoint, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: tdof_npid_setpoint}
reference: {Mp: 28.46, ts: 25.51, IAE: 159.37}
