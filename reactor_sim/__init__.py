"""reactor_sim: the plant side of the batch-reactor temperature-control system.

ROS-free core: :mod:`reactor_sim.plant` (model, profiles, metrics), :mod:`reactor_sim.loop` (simulate, experiment).
ROS wrappers: :mod:`reactor_sim.nodes`, :mod:`reactor_sim.tools.runner`.
"""
