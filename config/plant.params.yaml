# The plant node of the thesis PID setpoint experiment (config/pid_setpoint.yaml, Table 5.4): the values
# it also starts with when given none.  ros2 run reactor_sim plant --ros-args --params-file config/plant.params.yaml
/**:
  ros__parameters:
    h: 0.05
    initial_state: [0.0, 0.0, 25.0]
    arrhenius_unit: celsius
    lockstep: true
    real_time_factor: 1.0
    end_time: 200.0
    running: true
    a10: 1.1
    a20: 172.2
    e1: 20900.0
    e2: 41800.0
    r: 8.3143
    gamma1: 41.8
    gamma2: 83.6
    alpha1: 4.3145
    alpha2: -0.1099
    beta1: 1.4962
    beta2: 0.0515
