# controller node parameters from PSO tuning (J = 3.17957, seed 2)
# regenerate: reactor-sim tune --controller tdof_npid --seed 2 --swarm 24 --iterations 25 --w 0 --lower 0 0 0 0 0 --upper 5 20 2 1 1 --tune-sigma --sigma-bounds 0.1 10 --scenarios 32 --risk cvar --scenario-seed 1 --peak-weight 1 --filter-bounds 0 5 --params-out config/robust_tdof_npid.params.yaml
/**:
  ros__parameters:
    controller_type: tdof_npid
    kp: 0.5092000348978245
    ki: 0.02180444134884925
    kd: 1.9080496815453543
    alpha: 0.009613673306734806
    beta: 0.014541093352493933
    n: 10.0
    sigma: 3.9069105404801414
    tf: 4.1320301798027375
