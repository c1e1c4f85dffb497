# The disturbance node of the thesis PID setpoint experiment (config/pid_setpoint.yaml, Table 5.4): the values
# it also starts with when given none.  ros2 run reactor_sim disturbance --ros-args --params-file config/disturbance.params.yaml
/**:
  ros__parameters:
    h: 0.05
    lockstep: true
    profile: constant
    value: 0.0
