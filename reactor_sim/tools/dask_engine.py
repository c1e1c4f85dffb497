"""Where studies and robust tuning run: Dask distributed, embedded by default, or a cluster by address.

``engine(scheduler=None, workers=None)`` gives a dask.distributed Client: with no scheduler an embedded
LocalCluster of ``workers`` single-threaded worker processes (default: this machine's cores) on 127.0.0.1,
with no setup; with ``tcp://HOST:8786`` the cluster behind that scheduler (`dask scheduler` and
`dask worker tcp://HOST:8786` on the machines, each with reactor_sim installed).

``map_tasks`` submits one task per argument tuple (its compiled kernels on one thread: ``on_one_thread``) and
returns the results in submission order. A worker that
dies mid-study loses nothing: the scheduler reruns the tasks it held on the other workers (up to
ALLOWED_FAILURES deaths per task). Each task's result depends only on its arguments (per-sample seeds),
so the outcome is the same on any cluster, any number of workers, any order of completion.
"""
from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from typing import Callable, Iterable

ALLOWED_FAILURES = 5


@contextlib.contextmanager
def engine(scheduler: str | None = None, workers: int | None = None):
    """A Dask Client (the module docstring); closes what it started."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None and workers is not None:
        raise ValueError("--workers sizes the embedded cluster; a --scheduler's cluster has its own workers")
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          "distributed.worker.daemon": False}):
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as error:
                raise ConnectionError(f"cannot reach the Dask scheduler at {scheduler}: {error}") from None
            with client:
                yield client
            return
        count = workers or os.cpu_count() or 1
        if count < 1:
            raise ValueError(f"--workers must be >= 1, got {count}")
        with LocalCluster(n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None, silence_logs=logging.ERROR,
                          env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                               "NUMBA_NUM_THREADS": "1"}) \
                as cluster, Client(cluster) as client:
            yield client


def map_tasks(client, function: Callable, arguments: Iterable[tuple], progress: Callable | None = None,
              weights: Iterable[int] | None = None) -> list:
    """function(*args) for each args as a Dask task; results in the order of ``arguments``.

    ``progress(done_weight, total_weight)`` is called as tasks complete (weights default to 1 each).
    """
    from distributed import as_completed

    arguments = list(arguments)
    weights = list(weights) if weights is not None else [1] * len(arguments)
    futures = [client.submit(on_one_thread, function, *args, pure=False) for args in arguments]
    position = {future.key: i for i, future in enumerate(futures)}
    results = [None] * len(futures)
    done, total = 0, sum(weights)
    for future in as_completed(futures):
        i = position[future.key]
        results[i] = future.result()
        done += weights[i]
        if progress:
            progress(done, total)
    return results


def on_one_thread(function: Callable, *args):
    """function(*args) with the compiled kernels on the calling thread alone (numba's thread count is per
    thread). Dask runs one task per worker thread, so a study's parallelism is its tasks'. The embedded
    workers' NUMBA_NUM_THREADS=1 is not enough: a spawned worker re-imports the parent's __main__ first, and
    where that imports numba (a script, a bench) numba has read its thread count before the worker's
    environment is set, so each worker ran its kernels on every core of the machine."""
    from reactor_sim.core.jit import set_threads

    set_threads(1)
    return function(*args)


class ProgressBar:
    """A one-line progress bar on stderr (redrawn in place on a terminal, a line per 10 % otherwise)."""

    def __init__(self, label: str, unit: str, stream=None, width: int = 30):
        self.label, self.unit, self.width = label, unit, width
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()
        self.tty = self.stream.isatty()
        self.last_decile = -1

    def __call__(self, done: int, total: int) -> None:
        fraction = done / total if total else 1.0
        decile = int(fraction * 10)
        if not self.tty and decile == self.last_decile and done < total:
            return
        self.last_decile = decile
        filled = int(round(fraction * self.width))
        elapsed = time.perf_counter() - self.started
        line = (f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} {self.unit} "
                f"{elapsed:.1f} s")
        end = "\n" if not self.tty or done >= total else ""
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)
