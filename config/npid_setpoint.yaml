name: npid_setpoint
description: "Thesis setpoint test (Table 5.4): NPID, sigma = 25 degC, the size of the setpoint step (section 4.1.2)."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 25.0]
  arrhenius_unit: celsius
controller:
  type: npid
  gains: {kp: 1.8512, ki: 0.4491, kd: 0.5954, alpha: 0.0, beta: 0.0, n: 10.0, sigma: 25.0}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: 0.0
setpoint: {profile: step, initial: 25.0, final: 50.0, time: 0.0}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: setpoint, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: npid_setpoint}
reference: {Mp: 41.27, ts: 19.85, IAE: 148.78}
