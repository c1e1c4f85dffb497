name: robust_tuning_tdof_npid_setpoint
description: "Robust tuning, setpoint test: as realistic_tdof_npid_setpoint.yaml (bumpless start, UA ±10 % shared, noise 0.05 °C, valve lag 0.5 s) with the step drawn per plant, 25 -> 40..60 °C, so the swarm cannot fit one step."
protocol: bumpless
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
setpoint: {profile: step, initial: 25.0, final: 50.0, time: 0.0}
disturbance: {profile: constant, value: 0.0}
metrics: {kind: setpoint, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: robust_tuning_tdof_npid_setpoint}
reference: {Mp: 28.46, ts: 25.51, IAE: 159.37}
realism:
  seed: 0
  sensor: {noise_std: 0.05}
  actuator: {lag: 0.5}
  groups:
    heat_transfer: {constants: [alpha1, alpha2], distribution: uniform, fraction: 0.1}
  uncertainty:
    setpoint.final: {distribution: uniform, half_width: 10.0}
