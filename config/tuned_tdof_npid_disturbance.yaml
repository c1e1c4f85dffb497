name: tuned_tdof_npid_disturbance
description: "Thesis disturbance test with the PSO-tuned TDOF-NPID gains of config/tuned_tdof_npid.params.yaml (seed 1, Ki bound widened to 20, sigma tuned); reference = the thesis TDOF-NPID row."
protocol: thesis
h: 0.05
duration: 200.0
plant:
  initial_state: [0.0, 0.0, 50.0]
  arrhenius_unit: celsius
controller:
  type: tdof_npid
  gains: {kp: 5.0, ki: 20.0, kd: 0.0, alpha: 0.0, beta: 0.1048729662377137, n: 10.0, sigma: 0.47153914151653975}
  derivative_filter: coefficient
  anti_windup: none
  initial_output: steady
setpoint: {profile: constant, value: 50.0}
disturbance: {profile: step, initial: 0.0, final: 1.0, time: 0.0}
metrics: {kind: disturbance, band: 0.02, settling_base: final_value, w: 0.0}
graph: {mode: lockstep, namespace: tuned_tdof_npid_disturbance}
reference: {M_peak: 0.05, t_rcy: 2.89, IAE: 0.05}
