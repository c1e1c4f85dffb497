# controller node parameters from PSO tuning (J = 4.34731, seed 3)
# (the exit level trip_exit was searched in [-0.05, 0.12] then; the law now takes it >= 0 and tune --trip searches [0, 0.12])
# regenerate: reactor-sim tune --controller tdof_npid --seed 3 --swarm 32 --iterations 25 --w 0 --experiments config/robust_tuning_tdof_npid_setpoint.yaml config/robust_tuning_tdof_npid_disturbance.yaml --lower 0 0 0 0 0 --upper 2 1 2 1 1 --sigma-bounds 0.1 10 --effort-weight 0.01 --scenarios 20 --risk cvar --scenario-seed 1 --peak-weight 2 --filter-bounds 2 10 --trip --reversal-limit 8 --holdout-seed 0 --params-out config/robust_trip_tdof_npid.params.yaml
/**:
  ros__parameters:
    controller_type: tdof_npid
    kp: 0.06284467583099504
    ki: 0.014861235081860477
    kd: 0.0
    alpha: 0.3199062962041113
    beta: 0.8716473380344932
    n: 10.0
    sigma: 9.443421512382024
    tf: 2.0
    gap: 0.0
    gap_filter: 0.0
    gap_kp: 0.0
    gap_ki: 0.0
    trip: 0.14750475864238644
    trip_filter: 0.03279913070719811
    trip_ki: 0.06377844923049779
    trip_exit: 0.09645893177478397
