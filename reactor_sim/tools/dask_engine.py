"""
Where studies and robust tuning run: in this process, on an embedded Dask cluster, or on a cluster by address.

``engine(connection)`` gives an engine with ``map(function, arguments, progress, weights)``:

- **in process** (``InProcess``) on this machine unless ``--workers N`` (N > 1) asks for a cluster: the tasks
  run here one after another, each on numba's threads (the lanes of a batch are spread over them), with no
  Dask at all: nothing to spin up, nothing listening, no pickling. On one machine the threads are as fast as
  worker processes (bench/bench_montecarlo.py), so a cluster pays only on several machines;
- an **embedded cluster** with ``--workers N``: a LocalCluster of N single-threaded worker processes on
  127.0.0.1, over TLS with a certificate made for this study alone
  (``distributed.security.Security.temporary``: a self-signed CA, its key in memory only; both ends must
  present it), so another user of the machine cannot connect to it and run code as us; no dashboard and
  no HTTP route (distributed's scheduler always opens an HTTP server: here on a free loopback port,
  serving nothing, never 8787);
- a **cluster by address** (``--scheduler tls://HOST:8786`` with ``--tls-ca-file``, ``--tls-cert``,
  ``--tls-key``; the README's recipe starts one). Plain ``tcp://`` is accepted for a loopback scheduler, and
  for any other host only with ``--allow-plain-tcp`` (whoever reaches that port runs code on the workers).

Every fault of a scheduler ends in ``EngineError``, one line, within ``timeout`` seconds (``--scheduler-timeout``,
default DEFAULT_TIMEOUT): a port that accepts and never answers, a service that is not a Dask scheduler,
refused or unknown hosts, a scheduler without workers (at the start, or all of them gone mid-study), the
scheduler lost mid-study, a finished task whose result cannot be fetched from its worker (killed or stalled
while its result is gathered). Dask's own log lines and tracebacks for these are silenced: the one line says it.

A worker that dies mid-study loses nothing: the scheduler reruns the tasks it held on the other workers (up to
ALLOWED_FAILURES deaths per task). Each task's result depends only on its arguments (per-sample seeds), so the
outcome is the same in process, on any cluster, any number of workers, any order of completion. What only a
cluster needs (distributed, asyncio, ssl, sockets) is imported by the cluster's functions, so a study in process
pays nothing for it.
"""
from __future__ import annotations

import contextlib
import ipaddress
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable
from urllib.parse import urlsplit

from reactor_sim.errors import UserError
from reactor_sim.tools.progress import Progress

ALLOWED_FAILURES = 5
DEFAULT_TIMEOUT = 30.0
MAX_HANDSHAKE = 1 << 20
POLL_S = 0.5
SCHEMES = ("tls", "tcp")


class EngineError(RuntimeError):
    """A fault of the Dask scheduler or its workers, in one line (exit status 1)."""


@dataclass(frozen=True)
class Connection:
    """Where to run: ``scheduler`` None for this machine (``workers`` sizes it), else a scheduler's address."""

    scheduler: str | None = None
    workers: int | None = None
    tls_ca_file: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    allow_plain_tcp: bool = False
    timeout: float = DEFAULT_TIMEOUT


def add_arguments(parser) -> None:
    """Add the engine's options (montecarlo, tune --scenarios)."""
    parser.add_argument("--scheduler", metavar="tls://HOST:8786", help="run on this Dask cluster (default: this "
                        "process, on numba's threads)")
    parser.add_argument("--workers", type=int, help="worker processes of an embedded TLS Dask cluster on this "
                        "machine (default and 1: none, in process)")
    parser.add_argument("--tls-ca-file", metavar="CA.pem", help="CA certificate of the cluster (with tls://)")
    parser.add_argument("--tls-cert", metavar="CERT.pem", help="this client's certificate (with tls://)")
    parser.add_argument("--tls-key", metavar="KEY.pem", help="its private key (with tls://; default: in CERT.pem)")
    parser.add_argument("--allow-plain-tcp", action="store_true", help="accept a tcp:// scheduler that is not on "
                        "loopback (unauthenticated, unencrypted: whoever reaches its port runs code on it)")
    parser.add_argument("--scheduler-timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
                        help=f"deadline of every scheduler fault: connect, first worker, scheduler or all workers "
                             f"lost, a result not fetched (default {DEFAULT_TIMEOUT:g} s)")


def connection_of(args) -> Connection:
    """Return the engine options of ``args`` checked (UserError, one line, before any work)."""
    connection = Connection(args.scheduler, args.workers, args.tls_ca_file, args.tls_cert, args.tls_key,
                            args.allow_plain_tcp, args.scheduler_timeout)
    check(connection)
    return connection


def check(connection: Connection) -> None:
    if not connection.timeout > 0 or connection.timeout > 3600:
        raise UserError(f"--scheduler-timeout must be in (0, 3600] s, got {connection.timeout}")
    if connection.workers is not None and not 1 <= connection.workers <= 256:
        raise UserError(f"--workers must be in [1, 256], got {connection.workers}")
    tls_files = {"--tls-ca-file": connection.tls_ca_file, "--tls-cert": connection.tls_cert,
                 "--tls-key": connection.tls_key}
    if connection.scheduler is None:
        given = [name for name, value in tls_files.items() if value] + (
            ["--allow-plain-tcp"] if connection.allow_plain_tcp else [])
        if given:
            raise UserError(f"{', '.join(given)}: for a --scheduler; the embedded cluster makes its own certificate")
        return
    if connection.workers is not None:
        raise UserError("--workers sizes the embedded cluster; a --scheduler's cluster has its own workers")
    scheme, host, _ = parse_address(connection.scheduler)
    if scheme == "tls":
        missing = [name for name in ("--tls-ca-file", "--tls-cert") if not tls_files[name]]
        if missing:
            raise UserError(f"--scheduler {connection.scheduler}: tls:// needs {' and '.join(missing)}")
        for name, value in tls_files.items():
            if value and not Path(value).is_file():
                raise UserError(f"{name} {value}: no such file")
        _security_of(connection)
    else:
        given = [name for name, value in tls_files.items() if value]
        if given:
            raise UserError(f"{', '.join(given)}: only with a tls:// scheduler, got {connection.scheduler}")
        if not is_loopback(host) and not connection.allow_plain_tcp:
            raise UserError(f"--scheduler {connection.scheduler}: plain tcp:// to a host that is not loopback is "
                            "unauthenticated (whoever reaches the port runs code on the workers); use tls:// with "
                            "--tls-ca-file/--tls-cert/--tls-key, or --allow-plain-tcp")


def parse_address(address: str) -> tuple[str, str, int]:
    """(scheme, host, port) of ``tls://HOST:PORT`` or ``tcp://HOST:PORT``; UserError otherwise."""
    parts = urlsplit(address)
    if parts.scheme not in SCHEMES or parts.path or parts.query or parts.fragment or "@" in parts.netloc:
        raise UserError(f"--scheduler {address}: expected tls://HOST:PORT (or tcp://HOST:PORT)")
    try:
        port = parts.port
    except ValueError:
        raise UserError(f"--scheduler {address}: the port must be in [1, 65535]") from None
    if not parts.hostname or port is None or port < 1:
        raise UserError(f"--scheduler {address}: expected tls://HOST:PORT with a host and a port in [1, 65535]")
    return parts.scheme, parts.hostname, port


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@contextlib.contextmanager
def engine(connection: Connection | None = None, in_process: bool | None = None):
    """
    Give the engine of the module docstring, and close what it started.

    ``in_process`` overrides the choice (False: a cluster even for one worker, as a bench compares them).
    """
    connection = connection or Connection()
    check(connection)
    if in_process is None:
        in_process = runs_in_process(connection)
    if in_process:
        yield InProcess()
        return
    with _quiet_dask(), _cluster_client(connection) as (client, address):
        yield Cluster(client, address, connection.timeout)


def runs_in_process(connection: Connection) -> bool:
    """Return whether a study on ``connection`` runs in this process: no scheduler, at most one worker asked for."""
    return connection.scheduler is None and (connection.workers or 1) == 1


class InProcess:
    """Tasks run here, in order, each on all of numba's threads: no Dask (this machine, unless ``--workers N``)."""

    where = "in process"

    def map(self, function: Callable, arguments: Iterable[tuple], progress: Callable | None = None,
            weights: Iterable[int] | None = None) -> list:
        arguments = list(arguments)
        weights = list(weights) if weights is not None else [1] * len(arguments)
        results, done, total = [], 0, sum(weights)
        for args, weight in zip(arguments, weights):
            results.append(function(*args))
            done += weight
            if progress:
                progress(done, total)
        return results


class Cluster:
    """A connected Dask client; ``map`` submits one task per argument tuple and watches every fault."""

    def __init__(self, client, address: str, timeout: float):
        self.client, self.address, self.timeout = client, address, timeout
        self.where = f"Dask scheduler {address}"

    def map(self, function: Callable, arguments: Iterable[tuple], progress: Callable | None = None,
            weights: Iterable[int] | None = None) -> list:
        """
        function(*args) for each args as a Dask task (its compiled kernels on one thread: ``on_one_thread``).

        The results in the order of ``arguments``. ``progress(done_weight, total_weight)`` as tasks complete.
        """
        from distributed import as_completed

        arguments = list(arguments)
        weights = list(weights) if weights is not None else [1] * len(arguments)
        futures = [self.client.submit(on_one_thread, function, *args, pure=False) for args in arguments]
        position = {future.key: i for i, future in enumerate(futures)}
        results = [None] * len(futures)
        completed, finished, done, total = as_completed(futures), 0, 0, sum(weights)
        watch = _Watch(self)
        try:
            while finished < len(futures):
                batch = completed.next_batch(block=False)
                for future in batch:
                    i = position[future.key]
                    results[i] = self._result(future, finished, len(futures))
                    finished += 1
                    done += weights[i]
                    if progress:
                        progress(done, total)
                if not batch:
                    watch.check(finished, len(futures))
                    time.sleep(POLL_S / 10)
        finally:
            with contextlib.suppress(Exception):
                self.client.cancel([future for future in futures if not future.done()])
        return results

    def _result(self, future, finished: int, tasks: int):
        from distributed.client import FutureCancelledError

        try:
            return future.result(timeout=self.timeout)
        except TimeoutError:
            raise EngineError(f"{self.where}: a finished task's result could not be fetched from its worker "
                              f"within {self.timeout:g} s (the worker was killed or stalls)") from None
        except (FutureCancelledError, OSError):
            raise EngineError(f"{self.where}: lost the scheduler mid-study ({finished} of {tasks} tasks finished)"
                              ": the connection to it closed") from None


class _Watch:
    """
    The faults a waiting study checks every POLL_S.

    The scheduler gone, no worker left (each allowed ``timeout`` seconds to come back).
    """

    def __init__(self, cluster: Cluster):
        self.cluster = cluster
        self.lost_since = self.no_workers_since = None
        self.checked = -math.inf

    def check(self, finished: int, total: int) -> None:
        client, timeout, now = self.cluster.client, self.cluster.timeout, time.monotonic()
        if now - self.checked < POLL_S:
            return
        self.checked = now
        if client.status != "running":
            self.lost_since = self.lost_since or now
            if now - self.lost_since > timeout:
                raise EngineError(f"{self.cluster.where}: lost the scheduler mid-study ({finished} of {total} tasks "
                                  f"done; no answer for {timeout:g} s)")
            return
        self.lost_since = None
        if not _has_workers(client, timeout):
            self.no_workers_since = self.no_workers_since or now
            if now - self.no_workers_since > timeout:
                raise EngineError(f"{self.cluster.where}: no worker left for {timeout:g} s ({finished} of {total} "
                                  "tasks done)")
        else:
            self.no_workers_since = None


def _has_workers(client, timeout: float) -> bool:
    """Whether the scheduler has a worker; a scheduler that does not answer counts as having none."""
    try:
        return bool(client.sync(client.scheduler.ncores, callback_timeout=timeout))
    except Exception:       # a scheduler that is going away: the next check sees the client's status
        return True


@contextlib.contextmanager
def _cluster_client(connection: Connection):
    """(client, address): an embedded TLS cluster, or the scheduler of ``connection`` after a bounded probe."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          "distributed.worker.daemon": False,
                          "distributed.comm.timeouts.connect": f"{connection.timeout}s",
                          "distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}):
        if connection.scheduler is None:
            from distributed.security import Security

            security = Security.temporary()
            try:
                cluster = LocalCluster(n_workers=connection.workers or os.cpu_count() or 1, threads_per_worker=1,
                                       processes=True, host="127.0.0.1", protocol="tls://", security=security,
                                       dashboard_address=None, silence_logs=logging.CRITICAL,
                                       scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                                       env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                                            "MKL_NUM_THREADS": "1"})
            except Exception as error:      # a worker process that cannot start (memory, a broken install)
                raise EngineError(f"the embedded Dask cluster did not start: {_short(error)}") from None
            with cluster, Client(cluster, security=security) as client:
                yield client, cluster.scheduler_address
            return
        security = _security_of(connection)
        identity = probe(connection.scheduler, security, connection.timeout)
        if not identity.get("workers"):
            _wait_for_a_worker(connection, security)
        try:
            client = Client(connection.scheduler, security=security, timeout=connection.timeout)
        except (OSError, TimeoutError) as error:
            raise EngineError(f"Dask scheduler {connection.scheduler}: cannot connect: {_short(error)}") from None
        with client:
            yield client, connection.scheduler


def _security_of(connection: Connection):
    """
    Return the client's distributed Security for a tls:// scheduler (None for tcp://), its files loaded.

    UserError naming them when they are no CA, certificate and key.
    """
    if not connection.scheduler.startswith("tls://"):
        return None
    import ssl

    from distributed.security import Security

    try:
        security = Security(tls_ca_file=connection.tls_ca_file, tls_client_cert=connection.tls_cert,
                            tls_client_key=connection.tls_key, require_encryption=True)
        security.get_connection_args("client")
    except (OSError, ValueError, ssl.SSLError) as error:
        raise UserError(f"--tls-ca-file {connection.tls_ca_file} --tls-cert {connection.tls_cert} --tls-key "
                        f"{connection.tls_key}: cannot load them as a CA, certificate and key: "
                        f"{_short(error)}") from None
    return security


def probe(address: str, security, timeout: float, greet: bool = True) -> dict:
    """
    Return the scheduler's identity (its ``identity`` answer), asked within ``timeout`` s.

    EngineError naming the fault otherwise. distributed's Client has no deadline of its own for a port that accepts and
    never answers, and reads a length from the first bytes of any other service (an HTTP answer: 3 EiB); so the first
    bytes are read here first (``greeting``; ``greet`` False once they were): a Dask server sends its handshake as soon
    as it accepts.
    """
    import asyncio

    from distributed.comm import connect

    arguments = security.get_connection_args("client") if security else {}
    if greet:
        greeting(address, arguments.get("ssl_context"), timeout)

    async def ask() -> dict:
        comm = await connect(address, timeout=timeout, **arguments)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        answer = asyncio.run(asyncio.wait_for(ask(), timeout))
    except (TimeoutError, asyncio.TimeoutError):
        raise EngineError(f"Dask scheduler {address}: no answer to 'identity' within {timeout:g} s") from None
    except Exception as error:
        raise EngineError(f"Dask scheduler {address}: cannot connect: {_short(error)}") from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise EngineError(f"{address}: not a Dask scheduler (it answered {str(answer)[:80]!r})")
    return answer


def greeting(address: str, ssl_context, timeout: float) -> None:
    """
    Read the first 8 bytes the server at ``address`` sends on its own (after the TLS handshake for tls://).

    A Dask server's handshake begins with its length, a few hundred bytes. EngineError within ``timeout`` s when nothing
    comes, the bytes are no such length, or the connection or TLS handshake fails.
    """
    import socket
    import ssl
    import struct

    _, host, port = parse_address(address)
    deadline = time.monotonic() + timeout
    received = b""
    try:
        with socket.create_connection((host, port), timeout=timeout) as raw:
            channel = ssl_context.wrap_socket(raw) if ssl_context is not None else raw
            with channel:
                while len(received) < 8:
                    channel.settimeout(max(deadline - time.monotonic(), 1e-3))
                    chunk = channel.recv(8 - len(received))
                    if not chunk:
                        break
                    received += chunk
    except socket.gaierror as error:
        raise EngineError(f"Dask scheduler {address}: unknown host {host!r} ({error.strerror})") from None
    except (socket.timeout, TimeoutError):
        raise EngineError(f"Dask scheduler {address}: no answer within {timeout:g} s (nothing that speaks Dask: "
                          "a port that accepts and stays silent, a service that waits for a request such as "
                          "HTTP, or a TLS scheduler reached with tcp://)") from None
    except ssl.SSLError as error:
        raise EngineError(f"Dask scheduler {address}: the TLS handshake failed ({_short(error)}): not a TLS "
                          "server, or it does not accept this certificate") from None
    except OSError as error:
        raise EngineError(f"Dask scheduler {address}: cannot connect: {_short(error)}") from None
    if len(received) < 8:
        raise EngineError(f"{address}: not a Dask scheduler (it closed the connection after {len(received)} "
                          "bytes)")
    (length,) = struct.unpack("<Q", received)
    if not 0 < length <= MAX_HANDSHAKE:
        raise EngineError(f"{address}: not a Dask scheduler (its first bytes {received!r} are not Dask's framing: "
                          "another service on that port?)")


def _wait_for_a_worker(connection: Connection, security) -> None:
    deadline = time.monotonic() + connection.timeout
    while time.monotonic() < deadline:
        time.sleep(POLL_S)
        if probe(connection.scheduler, security, connection.timeout, greet=False).get("workers"):
            return
    raise EngineError(f"Dask scheduler {connection.scheduler}: no worker within {connection.timeout:g} s "
                      "(start a dask worker for it)")


@contextlib.contextmanager
def _quiet_dask():
    """
    Silence distributed's loggers and their handlers in this process while the engine runs.

    Its faults become one line. distributed gives its child loggers levels of their own, so each is set.
    """
    import logging

    import distributed  # noqa: F401  (its logging configuration first)

    names = [name for name in list(logging.root.manager.loggerDict)
             if name.split(".")[0] in ("distributed", "tornado", "asyncio")]
    loggers = [logging.getLogger(name) for name in ["distributed", "tornado", "asyncio", *names]]
    handlers = [handler for logger in loggers for handler in logger.handlers]
    saved = [logger.level for logger in loggers], [handler.level for handler in handlers]
    for item in loggers + handlers:
        item.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for item, level in zip(loggers + handlers, saved[0] + saved[1]):
            item.setLevel(level)


def _short(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:200] + "…"


def map_tasks(engine, function: Callable, arguments: Iterable[tuple], progress: Callable | None = None,
              weights: Iterable[int] | None = None) -> list:
    """``engine.map``: function(*args) for each args, results in the order of ``arguments``."""
    return engine.map(function, arguments, progress, weights)


def on_one_thread(function: Callable, *args):
    """
    function(*args) with the compiled kernels on the calling thread alone (numba's thread count is per thread).

    Dask runs one task per worker thread, so a study's parallelism is its tasks'. The count is set here, not by
    NUMBA_NUM_THREADS in the workers' environment: a spawned worker re-imports the parent's __main__ first, and where
    that imports numba (a script, a bench) numba has read its thread count before the worker's environment is set; a
    kernel compiled later (a cold cache) then re-read the variable and failed ("Cannot set NUMBA_NUM_THREADS to a
    different value once the threads have been launched").
    """
    from reactor_sim.jit import set_threads

    set_threads(1)
    return function(*args)


class ProgressBar:
    """A study's progress on stderr (reactor_sim.tools.progress: plants done, rate, ETA), as map_tasks reports it."""

    def __init__(self, label: str, unit: str, stream=None):
        self.label, self.unit, self.stream = label, unit, stream
        self.progress = None

    def __call__(self, done: int, total: int) -> None:
        if self.progress is None:
            self.progress = Progress(self.label, total, self.unit, self.stream)
        self.progress.update(done)
        if done >= total:
            self.progress.finish()
