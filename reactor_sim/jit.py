"""
numba for the compiled core (model, control law, closed loop over lanes), its cache where the user can write.

Every compiled function is ``jit`` (nopython, ``cache=True``) or, for a ``prange`` over lanes,
``lane_kernels``: one source compiled twice, with ``parallel=True`` (batches, all threads) and without (one
lane: prange read as range, so a single-lane run neither compiles the parallel kernel, ~1.5 CPU-seconds of
a cold start, nor starts the threading layer). Floating point is IEEE as in numpy: ``error_model="numpy"``
(x/0 gives ±inf or NaN instead of raising ZeroDivisionError) and no fastmath (no reassociation, no contraction), so
the compiled law and model give numpy's results to the bit (exp from libm: numpy's AVX-512 exp may
differ from it in the last bit). The machine code is cached on disk, so only the first use on a
machine compiles (seconds); later processes load it (tens of ms).

numba's default cache sits beside the source (``__pycache__``), which is not writable in a read-only
install (site-packages owned by root, a colcon install tree). So, before numba is imported, the cache
directory is set to

    $NUMBA_CACHE_DIR                          if the user set it (numba's own variable), else
    $XDG_CACHE_HOME/reactor_sim/numba         ($XDG_CACHE_HOME defaults to ~/.cache), else, when that
    <tempdir>/reactor_sim-numba-<uid>         cannot be created or written (e.g. no home directory).

numba keys the cache files by the source file's path and modification time, so several checkouts or
installs share the directory without mixing their code.

The parallel kernels' OpenMP threads sleep when a kernel ends (OMP_WAIT_POLICY=PASSIVE, unless the user set
it) instead of spinning for the next one: between two kernels the process runs Python and numpy on one thread
(a study's metrics, a swarm's update), where a spinning thread burns the other core (6–19 % of a 2000-plant
Monte Carlo study's CPU in two runs).
"""
from __future__ import annotations

import functools
import os
import tempfile
import types
from pathlib import Path


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(directory, os.W_OK | os.X_OK)


def cache_directory() -> str:
    """Return the numba cache directory (module docstring), created if missing."""
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen:
        return chosen
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    directory = Path(xdg) / "reactor_sim" / "numba"
    if not _writable(directory):
        directory = Path(tempfile.gettempdir()) / f"reactor_sim-numba-{os.getuid()}"
        _writable(directory)
    return str(directory)


CACHE_DIR = cache_directory()
os.environ["NUMBA_CACHE_DIR"] = CACHE_DIR
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")     # read when numba's OpenMP layer is loaded (docstring)

import numba  # noqa: E402  (after NUMBA_CACHE_DIR is set)

numba.config.CACHE_DIR = CACHE_DIR   # in case numba was imported before this module

jit = functools.partial(numba.njit, cache=True, error_model="numpy")
parallel_jit = functools.partial(numba.njit, cache=True, error_model="numpy", parallel=True)
prange = numba.prange


def lane_kernels(function):
    """
    (parallel, serial): ``function`` compiled with parallel=True and, as ``<name>_serial``, without.

    The serial compilation is of a copy under its own name, so the two have their own cache files.
    """
    serial = types.FunctionType(function.__code__, function.__globals__, f"{function.__name__}_serial",
                                function.__defaults__, function.__closure__)
    serial.__qualname__ = f"{function.__qualname__}_serial"
    serial.__doc__ = function.__doc__
    return parallel_jit(function), jit(serial)


def lanes_one_at_a_time():
    """
    Return a context in which a prange hands its iterations to the threads one at a time, first come first served.

    numba's default splits a prange into equal blocks fixed up front; lanes differ in cost (a lane whose run
    diverges is frozen and skips its RK4 steps), so equal blocks leave a core idle at the end of a batch. The
    chunk size is numba's per calling thread (numba.parallel_chunksize), so it is set around each call.
    """
    return numba.parallel_chunksize(1)


def set_threads(count: int) -> None:
    """Threads the parallel kernels use (numba.set_num_threads; at most the cores numba found)."""
    numba.set_num_threads(count)


def thread_count() -> int:
    return numba.get_num_threads()
