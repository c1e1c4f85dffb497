"""Shared test setup: the repository on sys.path, and DDS discovery kept on this machine."""
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if os.environ.get("VIRTUAL_ENV") and os.environ["VIRTUAL_ENV"] not in os.environ.get("AMENT_PREFIX_PATH", ""):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (os.environ["VIRTUAL_ENV"], os.environ.get("AMENT_PREFIX_PATH")) if p)
CONFIG = ROOT / "config"
