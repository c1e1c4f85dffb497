"""reactor_sim: the plant side of the batch-reactor temperature-control system.

ROS-free core: :mod:`model`, :mod:`profiles`, :mod:`metrics`, :mod:`simulate`, :mod:`experiment`.
ROS wrappers: :mod:`reactor_sim.nodes`, :mod:`reactor_sim.tools.runner`.
"""
