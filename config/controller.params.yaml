# The controller node of the thesis PID setpoint experiment (config/pid_setpoint.yaml, Table 5.4): the values
# it also starts with when given none.  ros2 run reactor_sim controller --ros-args --params-file config/controller.params.yaml
/**:
  ros__parameters:
    controller_type: pid
    h: 0.05
    lockstep: true
    derivative_filter: coefficient
    anti_windup: none
    initial_output: 0.0
    kp: 1.7684
    ki: 3.2153
    kd: 0.0702
    alpha: 0.0
    beta: 0.0
    n: 10.0
    sigma: .inf
