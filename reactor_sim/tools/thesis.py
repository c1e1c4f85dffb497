"""The thesis' experiments: the config files of its three controllers and two tests, and their tables."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

CONTROLLERS = ("tdof_npid", "npid", "pid")
CONTROLLER_LABELS = {"tdof_npid": "TDOF-NPID", "npid": "NPID", "pid": "PID"}


class ThesisTest(NamedTuple):
    """One of the thesis' two tests: its table, the metrics the table compares, and its figure."""

    table: str
    metrics: tuple[str, ...]
    figure: str
    figure_title: str


TESTS = {
    "setpoint": ThesisTest("Table 5.4 Setpoint tracking performance", ("Mp", "ts", "IAE"), "figure_5_7_setpoint.png",
                           "Figure 5.7: step responses, 25 → 50 °C"),
    "disturbance": ThesisTest("Table 5.5 Disturbance rejection performance", ("M_peak", "t_rcy", "IAE"),
                              "figure_5_8_disturbance.png", "Figure 5.8: disturbance rejection, d = 1 at 50 °C"),
}


def config_dir() -> Path:
    """Return the installed share/reactor_sim/config, or the source tree's config/ (editable installs)."""
    source = Path(__file__).resolve().parents[2] / "config"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory("reactor_sim")) / "config"


def thesis_experiment_path(controller_type: str, test: str) -> Path:
    """config/<controller>_<test>.yaml, the thesis experiment of that controller and test."""
    return config_dir() / f"{controller_type}_{test}.yaml"


def thesis_experiment_paths(controller_type: str) -> list[Path]:
    """Return the controller's experiments of both tests, in the order of TESTS."""
    return [thesis_experiment_path(controller_type, test) for test in TESTS]
