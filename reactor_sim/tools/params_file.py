"""The controller node's ROS params file (/**: {ros__parameters: ...}): written from tuned gains, read back."""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from reactor_control.laws.controllers import CONTROLLER_TYPES, Gains, gain_errors
from reactor_sim.bounded_yaml import BoundedYAMLError, load_file
from reactor_sim.tools import arguments
from reactor_sim.errors import UserError

PARAMETER_ORDER = ("controller_type", "kp", "ki", "kd", "alpha", "beta", "n", "sigma", "tf", "gap", "gap_filter",
                   "gap_kp", "gap_ki", "trip", "trip_filter", "trip_ki", "trip_exit")


def params_document(controller_type: str, gains: dict) -> dict:
    """Return the controller node's ROS params file content: /**: {ros__parameters: {...}}."""
    values = {"controller_type": controller_type} | {k: float(gains[k]) for k in PARAMETER_ORDER[1:]}
    return {"/**": {"ros__parameters": values}}


def check_params_path(path) -> None:
    """Fail before any work when the params file cannot be written there."""
    path = Path(path)
    if not path.parent.is_dir():
        raise UserError(f"{path}: directory {path.parent} does not exist")
    if path.is_dir():
        raise UserError(f"{path}: is a directory, expected a file name")
    try:
        arguments.output_file(path, "--params-out")
    except ValueError as error:
        raise UserError(str(error)) from None


def write_params(path, controller_type: str, gains: dict, header: str) -> None:
    path = Path(path)
    check_params_path(path)
    text = yaml.safe_dump(params_document(controller_type, gains), sort_keys=False)
    with arguments.written(path, "--params-out") as target:
        target.write_text("".join(f"# {line}\n" for line in header.splitlines()) + text)


def load_controller_params(path) -> tuple[str, Gains]:
    """
    (controller_type, Gains) of a params file; gains it does not name keep their defaults.

    Read as an experiment file is (reactor_sim.bounded_yaml: a regular file of at most 1 MiB, no aliases, bounded depth,
    unique keys).
    """
    path = Path(path)
    try:
        document = load_file(path, "params file")
    except BoundedYAMLError as error:
        raise UserError(str(error)) from None
    try:
        (parameters,) = [entry["ros__parameters"] for entry in document.values()]
    except (AttributeError, KeyError, TypeError, ValueError):
        raise UserError(f"{path}: expected one node entry with ros__parameters") from None
    controller_type = parameters.get("controller_type", "pid")
    if controller_type not in CONTROLLER_TYPES:
        raise UserError(f"{path}: controller_type: expected one of {list(CONTROLLER_TYPES)}, got {controller_type!r}")
    try:
        gains = Gains(**{name: float(parameters[name]) for name in Gains.field_names() if name in parameters})
    except (TypeError, ValueError) as error:
        raise UserError(f"{path}: gains: {error}") from None
    errors = gain_errors(gains)
    if errors:
        raise UserError(f"{path}: {'; '.join(errors)}")
    return controller_type, gains


def tuning_seed(path) -> int | None:
    """
    Return the seed of the plants a params file's gains were tuned on, or None.

    The seed is ``--scenario-seed S`` in its regenerate header; None for gains not tuned on sampled plants.
    """
    for line in Path(path).read_text().splitlines():
        if not line.startswith("#"):
            break
        found = re.search(r"--scenario-seed (\d+)", line)
        if found:
            return int(found.group(1))
    return None
