"""Checks of command-line values shared by the sub-commands, made before any work or node starts (issue 11).

Each raises ValueError with one line naming the option, which `reactor-sim` prints as its error (exit 2):
an output file that is a directory or whose directory is missing, a plot file whose suffix matplotlib does
not write, a ROS domain id outside what ROS 2 supports, a namespace that rcl would refuse
(reactor_sim.core.ros_names).
"""
from __future__ import annotations

from pathlib import Path

from reactor_sim.core.ros_names import checked_namespace

#: ROS 2 domain ids: 0..232 (Fast DDS derives its ports from the id; beyond 232 they leave the port range).
MAX_DOMAIN_ID = 232
#: file types matplotlib's Agg backend writes, by suffix.
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


def output_file(path, option: str, suffixes: tuple = ()) -> Path:
    """A file the command will write: not a directory, in a directory that exists, with one of ``suffixes``."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a directory; give a file name"
                         + (f" ending in {suffixes[0]}" if suffixes else ""))
    if not path.parent.is_dir():
        raise ValueError(f"{option} {path}: no such directory {path.parent}")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path}: expected a file name ending in one of {', '.join(suffixes)}")
    return path


def plot_file(path, option: str = "--plot") -> Path:
    return output_file(path, option, PLOT_SUFFIXES)


def domain_id(value, option: str = "--domain-id") -> int | None:
    if value is not None and not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"{option} {value}: expected a ROS domain id in [0, {MAX_DOMAIN_ID}]")
    return value


def namespace(value, option: str = "--namespace") -> str | None:
    return None if value is None else checked_namespace(value, option)
