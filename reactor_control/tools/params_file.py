"""The controller node's ROS params file (/**: {ros__parameters: ...}) written from tuned gains."""
from __future__ import annotations

from pathlib import Path

import yaml

from reactor_sim.tools.errors import UserError

PARAMETER_ORDER = ("controller_type", "kp", "ki", "kd", "alpha", "beta", "n", "sigma")


def params_document(controller_type: str, gains: dict) -> dict:
    """The controller node's ROS params file content: /**: {ros__parameters: {...}}."""
    values = {"controller_type": controller_type} | {k: float(gains[k]) for k in PARAMETER_ORDER[1:]}
    return {"/**": {"ros__parameters": values}}


def check_params_path(path) -> None:
    """Fail before any work when the params file cannot be written there."""
    path = Path(path)
    if not path.parent.is_dir():
        raise UserError(f"{path}: directory {path.parent} does not exist")
    if path.is_dir():
        raise UserError(f"{path}: is a directory, expected a file name")


def write_params(path, controller_type: str, gains: dict, header: str) -> None:
    path = Path(path)
    check_params_path(path)
    text = yaml.safe_dump(params_document(controller_type, gains), sort_keys=False)
    path.write_text("".join(f"# {line}\n" for line in header.splitlines()) + text)
