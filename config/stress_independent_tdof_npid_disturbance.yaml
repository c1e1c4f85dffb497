name: stress_independent_tdof_npid_disturbance
description: "Stress test, not a plant a process engineer expects: the disturbance test with ±10 % uniform on eight model constants drawn independently (the issue-12 set; alpha1, alpha2 apart move the coolant temperature -alpha1/alpha2 over 32-48 °C and a third of the plants cannot hold 50 °C against d = 1), bumpless start, noise 0.05 °C, valve lag 0.5 s."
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
graph: {mode: lockstep, namespace: stress_independent_tdof_npid_disturbance}
reference: {M_peak: 0.05, t_rcy: 2.89, IAE: 0.05}
realism:
  seed: 0
  sensor: {noise_std: 0.05}
  actuator: {lag: 0.5}
  uncertainty:
    a10: {distribution: uniform, fraction: 0.1}
    a20: {distribution: uniform, fraction: 0.1}
    gamma1: {distribution: uniform, fraction: 0.1}
    gamma2: {distribution: uniform, fraction: 0.1}
    alpha1: {distribution: uniform, fraction: 0.1}
    alpha2: {distribution: uniform, fraction: 0.1}
    beta1: {distribution: uniform, fraction: 0.1}
    beta2: {distribution: uniform, fraction: 0.1}
