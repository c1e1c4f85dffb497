name: robust_tuning_tdof_npid_disturbance
description: "Robust tuning, disturbance test: as realistic_tdof_npid_disturbance.yaml (bumpless start, UA ±10 % shared, noise 0.05 °C, valve lag 0.5 s) with the disturbance magnitude drawn per plant, d in [0.25, 1.0] °C/s, so the swarm cannot fit one magnitude."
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
disturbance: {profile: step, initial: 0.0, final: 0.625, time: 0.0}
metrics: {kind: disturbance, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: robust_tuning_tdof_npid_disturbance}
reference: {M_peak: 0.05, t_rcy: 2.89, IAE: 0.05}
realism:
  seed: 0
  sensor: {noise_std: 0.05}
  actuator: {lag: 0.5}
  groups:
    heat_transfer: {constants: [alpha1, alpha2], distribution: uniform, fraction: 0.1}
  uncertainty:
    disturbance.final: {distribution: uniform, half_width: 0.375}
