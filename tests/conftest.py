"""Shared test setup: the repository on sys.path, DDS discovery kept on this machine, every test in a layer."""
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if os.environ.get("VIRTUAL_ENV") and os.environ["VIRTUAL_ENV"] not in os.environ.get("AMENT_PREFIX_PATH", ""):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (os.environ["VIRTUAL_ENV"], os.environ.get("AMENT_PREFIX_PATH")) if p)
CONFIG = ROOT / "config"

LAYERS = ("core", "ros")


def pytest_collection_modifyitems(config, items):
    """Every test is in exactly one layer (pytest.ini: `-m core` is the fast layer without ROS)."""
    unmarked = [item.nodeid for item in items if len({m.name for m in item.iter_markers()} & set(LAYERS)) != 1]
    if unmarked:
        raise pytest.UsageError(f"tests without exactly one layer marker {LAYERS} "
                                f"(pytestmark = pytest.mark.core or .ros): {', '.join(unmarked)}")
