"""
numba for the compiled core (model, control law, closed loop over lanes), loaded only when it pays.

Every compiled function is ``jit`` or, for a ``prange`` over lanes, ``lane_kernels``: one source compiled twice,
with ``parallel=True`` (batches, all threads) and without (one lane: prange read as range, so a single-lane run
neither compiles the parallel kernel, ~1.5 CPU-seconds of a cold start, nor starts the threading layer).

The decorators only register a function: it stays a plain Python function, and numba is not imported, until
``compile_all`` (through ``compiled`` or a module's load_compiled) compiles every registered function (nopython,
``cache=True``) and rebinds each module global that names one, and ``prange``, to the compiled one. From then on
every call in the process runs machine code. Before that a call runs the same source interpreted: numba's own
start (its import and the target context each process builds before its first cached call) costs ~1 CPU-second,
the interpreted closed loop ~17 µs a sample, so a short single-lane run (``reactor-sim simulate``, 4 001 samples)
is done before numba would have started (simulate.run_lanes keeps a per-process budget, INTERPRETED_STEPS).
Both are IEEE double arithmetic in the source's order with exp from libm: ``error_model="numpy"`` (x/0 gives
±inf or NaN instead of raising) and no fastmath (no reassociation, no contraction), so compiled and interpreted
give the same results to the bit (tests/test_jit.py), and numpy's (its AVX-512 exp may differ from libm's in the
last bit). Where the interpreted source raises what the compiled one turns into ±inf or NaN (math.exp overflow,
a float divided by 0.0), the caller runs it compiled instead (``interpreted_or_compiled``).

The machine code is cached on disk, so only the first use on a machine compiles (seconds); later processes load
it. numba's default cache sits beside the source (``__pycache__``), which is not writable in a read-only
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

import os
import sys
import tempfile
import threading
import types
from pathlib import Path

import numpy as np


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

#: every registered function -> its numba.njit options beyond NJIT_OPTIONS
_REGISTERED: dict = {}
#: every registered function -> its compiled dispatcher, once compile_all has run
_COMPILED: dict = {}
NJIT_OPTIONS = {"cache": True, "error_model": "numpy"}
_COMPILING = threading.Lock()      # a worker's threads may ask at once


def _numba():
    """Return numba, imported with the cache directory set (module docstring)."""
    import numba

    numba.config.CACHE_DIR = CACHE_DIR   # in case numba was imported before this module
    return numba


def __getattr__(name: str):
    """``jit.numba``: numba itself (imported on first use)."""
    if name == "numba":
        return _numba()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def prange(*args):
    """Range over lanes: ``range`` interpreted, numba.prange once compiled (compile_all rebinds it)."""
    return range(*args)


def jit(function):
    """Register ``function`` for compilation (nopython, cached); return it, interpreted until compile_all."""
    _REGISTERED[function] = {}
    return function


def renamed(function, suffix: str):
    """Return a copy of ``function`` named ``<name><suffix>`` (its own numba cache files when compiled)."""
    copy = types.FunctionType(function.__code__, function.__globals__, f"{function.__name__}{suffix}",
                              function.__defaults__, function.__closure__)
    copy.__qualname__ = f"{function.__qualname__}{suffix}"
    copy.__doc__ = function.__doc__
    return copy


def lane_kernels(function):
    """
    (parallel, serial): ``function`` registered with parallel=True and, as ``<name>_serial``, without.

    The serial one is a copy under its own name (renamed), so the two have their own cache files.
    """
    serial = renamed(function, "_serial")
    _REGISTERED[function] = {"parallel": True}
    _REGISTERED[serial] = {}
    return function, serial


def is_compiled() -> bool:
    return bool(_COMPILED)


def compile_all() -> None:
    """
    Compile every registered function (or load it from the cache when first called); rebind the modules to them.

    Each global of a loaded module that is a registered function, or ``prange``, is replaced by the compiled one (or
    numba.prange), so that compiled code calls compiled code and Python callers run machine code from now on.
    """
    if _COMPILED:
        return
    with _COMPILING:
        if not _COMPILED:
            _compile_and_rebind()


def _compile_and_rebind() -> None:
    numba = _numba()
    dispatchers = {function: numba.njit(**NJIT_OPTIONS, **options)(function)
                   for function, options in _REGISTERED.items()}
    replacement = {id(function): compiled for function, compiled in dispatchers.items()}
    replacement[id(prange)] = numba.prange
    for module in list(sys.modules.values()):
        namespace = getattr(module, "__dict__", None)
        if not isinstance(namespace, dict):
            continue
        for name, value in list(namespace.items()):
            if id(value) in replacement:
                namespace[name] = replacement[id(value)]
    _COMPILED.update(dispatchers)


def compiled(function):
    """Return the compiled form of ``function`` (compile_all first); one already rebound is returned as it is."""
    compile_all()
    return _COMPILED.get(function, function) if function in _REGISTERED else function


def interpreted_or_compiled(function, *args, mutable=()):
    """
    Call ``function`` interpreted (numpy's floating-point errors ignored, as error_model="numpy" does).

    Where the interpreted source raises what machine code turns into ±inf or NaN (OverflowError from math.exp,
    ZeroDivisionError, a math domain ValueError), the call is made again compiled, with the ``mutable`` arrays it
    writes in place restored first; so is every call once compile_all has run. ``function`` must return its results
    or write them into its arguments.
    """
    if _COMPILED:
        return compiled(function)(*args)
    kept = [array.copy() for array in mutable]
    try:
        with np.errstate(all="ignore"):
            return function(*args)
    except (ArithmeticError, ValueError):
        for array, copy in zip(mutable, kept):
            array[...] = copy
        return compiled(function)(*args)


def lanes_one_at_a_time():
    """
    Return a context in which a prange hands its iterations to the threads one at a time, first come first served.

    numba's default splits a prange into equal blocks fixed up front; lanes differ in cost (a lane whose run
    diverges is frozen and skips its RK4 steps), so equal blocks leave a core idle at the end of a batch. The
    chunk size is numba's per calling thread (numba.parallel_chunksize), so it is set around each call.
    """
    return _numba().parallel_chunksize(1)


def set_threads(count: int) -> None:
    """Threads the parallel kernels use (numba.set_num_threads; at most the cores numba found)."""
    _numba().set_num_threads(count)


def thread_count() -> int:
    return _numba().get_num_threads()
