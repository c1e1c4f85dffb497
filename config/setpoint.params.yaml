# The setpoint node of the thesis PID setpoint experiment (config/pid_setpoint.yaml, Table 5.4): the values
# it also starts with when given none.  ros2 run reactor_sim setpoint --ros-args --params-file config/setpoint.params.yaml
/**:
  ros__parameters:
    h: 0.05
    lockstep: true
    profile: step
    initial: 25.0
    final: 50.0
    time: 0.0
