# controller node parameters from PSO tuning (J = 7.24606, seed 3), then kd 1.646 -> 1.3 by hand: on 100 plants of
# the tuning seed 1 the swarm's gains made 11 reversals per 200 s at p50 in the setpoint test (its 20 plants: <= 10),
# kd 1.3 makes 7.5 (and 3 in the disturbance test); chosen on seed 1, never on the held-out seed 0
# regenerate: reactor-sim tune --controller tdof_npid --seed 3 --swarm 32 --iterations 25 --w 0 --experiments config/robust_tuning_tdof_npid_setpoint.yaml config/robust_tuning_tdof_npid_disturbance.yaml --lower 0 0 0 0 0 --upper 2 1 2 1 1 --sigma-bounds 0.1 10 --scenarios 20 --risk cvar --scenario-seed 1 --peak-weight 1 --filter-bounds 2 8 --gap-path --reversal-limit 10 --holdout-seed 0 --effort-weight 0.01 --params-out config/robust_tdof_npid.params.yaml
/**:
  ros__parameters:
    controller_type: tdof_npid
    kp: 0.18152632760465218
    ki: 0.008626001238878378
    kd: 1.3
    alpha: 0.8157186876023744
    beta: 0.0010676278286991087
    n: 0.4919555105541606
    sigma: 8.950879452017109
    tf: 7.95714609816455
    gap: 0.05
    gap_filter: 0.3
    gap_kp: 0.0
    gap_ki: 0.026998753845924116
