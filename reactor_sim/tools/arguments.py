"""
Checks of command-line values shared by the sub-commands, made before any work or node starts (issue 11).

Each raises ValueError with one line naming the option, which `reactor-sim` prints as its error (exit 2):
an output file that is a directory or whose directory is missing or not writable, a plot file whose suffix
matplotlib does not write, a ROS domain id outside what ROS 2 supports, a namespace that rcl would refuse
(reactor_control.loop.ros_names). Output files are written all or nothing (``written``, issue 20): a full disk
leaves the old file or none, never a truncated one, and is one line too.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from reactor_control.loop.ros_names import namespace_error

#: ROS 2 domain ids: 0..232 (Fast DDS derives its ports from the id; beyond 232 they leave the port range).
MAX_DOMAIN_ID = 232
#: file types matplotlib's Agg backend writes, by suffix.
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


def output_file(path, option: str, suffixes: tuple = ()) -> Path:
    """Return a file the command will write: not a directory, in a directory that exists, with one of ``suffixes``."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a directory; give a file name"
                         + (f" ending in {suffixes[0]}" if suffixes else ""))
    if not path.parent.is_dir():
        raise ValueError(f"{option} {path}: no such directory {path.parent}")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path}: expected a file name ending in one of {', '.join(suffixes)}")
    _writable(path.parent, f"{option} {path}")
    return path


def output_directory(path, option: str) -> Path:
    """Return a directory the command will write files into: it exists and can be written."""
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"{option} {path}: no such directory")
    _writable(path, f"{option} {path}")
    return path


def _writable(directory: Path, what: str) -> None:
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: cannot write in {directory} (read-only or no permission)")


@contextlib.contextmanager
def written(path, option: str):
    """
    Write ``path`` all or nothing.

    Yields a temporary path beside it (same suffix, so matplotlib knows the format), renamed over ``path`` once the body
    is done; an OSError (a full disk) removes it and becomes one line naming the option. A path that exists and is not a
    regular file (/dev/null) is written in place.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        yield path
        return
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(descriptor)
    try:
        umask = os.umask(0o022)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        yield Path(temporary)
        os.replace(temporary, path)
    except OSError as error:
        raise ValueError(f"{option} {path}: cannot write ({error.strerror or error}); nothing written") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


def plot_file(path, option: str = "--plot") -> Path:
    return output_file(path, option, PLOT_SUFFIXES)


def domain_id(value, option: str = "--domain-id") -> int | None:
    if value is not None and not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"{option} {value}: expected a ROS domain id in [0, {MAX_DOMAIN_ID}]")
    return value


def host_port(value, option: str) -> tuple[str, int]:
    """'HOST:PORT' (an address to listen on, a TCP port in [0, 65535]) as (host, port)."""
    host, _, port = str(value).rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{option} {value}: expected HOST:PORT, a TCP port in [0, 65535] (e.g. 127.0.0.1:8765)")
    return host, int(port)


def namespace(value, option: str = "--namespace") -> str | None:
    """Return the value if None or a usable graph namespace, by ros_names.namespace_error; else raise ValueError."""
    if value is None:
        return None
    why = namespace_error(value)
    if why:
        raise ValueError(f"{option}: {value!r} is not a ROS namespace: {why}")
    return value
