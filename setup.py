"""ament_python package reactor_sim: the plant side (reactor_sim) and the controller side (reactor_control)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "reactor_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["reactor_sim", "reactor_sim.*", "reactor_control", "reactor_control.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.json"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools", "numpy", "scipy", "numba", "casadi", "dask[distributed]", "pyyaml", "matplotlib",
                      "psutil"],
    extras_require={"tclab": ["tclab==1.0.0"], "live": ["foxglove-sdk>=0.30,<0.31"]},
    zip_safe=True,
    maintainer="reactor_sim developers",
    maintainer_email="reactor-sim@example.org",
    description="Jacketed batch reactor simulator with PID/NPID/TDOF-NPID control as a ROS 2 node graph.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant = reactor_sim.nodes.plant:main",
            "setpoint = reactor_sim.nodes.setpoint:main",
            "disturbance = reactor_sim.nodes.disturbance:main",
            "recorder = reactor_sim.tools.recorder:main",
            "controller = reactor_sim.nodes.controller:main",
            "relay_autotuner = reactor_sim.nodes.relay_autotuner:main",
            "cascade = reactor_sim.nodes.cascade:main",
            "nmpc = reactor_sim.nodes.nmpc:main",
            "tclab = reactor_sim.nodes.tclab:main",
            "foxglove = reactor_sim.tools.live_view:main",
            "reactor-sim = reactor_sim.tools.cli:main",
        ],
    },
)
