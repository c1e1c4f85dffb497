name: realistic_tdof_npid_disturbance
description: "The thesis disturbance test (TDOF-NPID, thesis gains) on a real plant, started bumpless from the loop's own steady state: the jacket's heat transfer UA uncertain (one factor on alpha1 and alpha2, ±10 % uniform), sensor noise 0.05 °C, valve lag 0.5 s (exact), the README Monte Carlo table."
protocol: bumpless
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
setpoint: {profile: constant, value: 50.0}
disturbance: {profile: step, initial: 0.0, final: 1.0, time: 0.0}
metrics: {kind: disturbance, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: realistic_tdof_npid_disturbance}
reference: {M_peak: 0.05, t_rcy: 2.89, IAE: 0.05}
realism:
  seed: 0
  sensor: {noise_std: 0.05}
  actuator: {lag: 0.5}
  groups:
    heat_transfer: {constants: [alpha1, alpha2], distribution: uniform, fraction: 0.1}
