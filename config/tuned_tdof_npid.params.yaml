# controller node parameters from PSO tuning (J = 0.739288, seed 1)
# regenerate: reactor-sim tune --controller tdof_npid --seed 1 --swarm 40 --iterations 30 --w 0 --lower 0 0 0 0 0 --upper 5 20 2 1 1 --tune-sigma --sigma-bounds 0.1 10 --params-out config/tuned_tdof_npid.params.yaml
/**:
  ros__parameters:
    controller_type: tdof_npid
    kp: 5.0
    ki: 20.0
    kd: 0.0
    alpha: 0.0
    beta: 0.1048729662377137
    n: 10.0
    sigma: 0.47153914151653975
    tf: 0.0
