"""
Every fault of a Dask scheduler ends `reactor-sim montecarlo --scheduler …` in one line within its deadline.

The deadline is --scheduler-timeout, exit 1; a scheduler address that cannot be right, or plain tcp:// to another host,
is refused before any work (exit 2). Faults: a port that accepts and never answers, an HTTP service, a refused port, a
scheduler without workers, every worker killed mid-study, the scheduler killed mid-study, a worker stalled (SIGSTOP, as
one the OOM killer is taking) while its finished result is gathered. Each run is a process of its own.
"""
import http.server
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import pytest
import yaml

from conftest import CONFIG, ROOT
from dask_cluster import ENV, free_port, start_scheduler, start_worker, stop, wait_for_workers

pytestmark = pytest.mark.core

DEADLINE = 5.0
SLACK = 15.0          # from the fault to the exit: polling, Python's shutdown on a machine at load 30
START_UP = 120.0      # a command's start-up at load average 50-80 (measured: 23 s at 77)


def study_file(tmp_path, duration=60.0):
    data = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
    data["duration"] = duration
    data["realism"] = {"seed": 3, "sensor": {"noise_std": 0.05}}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def montecarlo(tmp_path, *options, samples=4, chunk=2):
    """Return the command's run and the monotonic time it ended."""
    run = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo", str(study_file(tmp_path)),
                          "--samples", str(samples), "--chunk", str(chunk), "--scheduler-timeout", str(DEADLINE),
                          *options], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    return run, time.monotonic()


def assert_one_line(run, code, *words):
    lines = run.stderr.strip().splitlines()
    assert run.returncode == code, run.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("reactor-sim montecarlo: error: "), run.stderr[-2000:]
    for word in words:
        assert word in lines[0], lines[0]
    assert run.stdout == ""


@pytest.fixture
def silent_port():
    """Return a port that accepts connections and never answers."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    accepted = []
    stop_accepting = threading.Event()

    def accept():
        server.settimeout(0.2)
        while not stop_accepting.is_set():
            try:
                accepted.append((server.accept()[0], time.monotonic()))
            except OSError:
                pass

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield server.getsockname()[1], accepted
    stop_accepting.set()
    thread.join()
    for connection, _ in accepted:
        connection.close()
    server.close()


def test_a_port_that_accepts_and_never_answers_is_one_line_within_the_deadline(tmp_path, silent_port):
    port, accepted = silent_port
    run, ended = montecarlo(tmp_path, "--scheduler", f"tcp://127.0.0.1:{port}")
    assert_one_line(run, 1, f"tcp://127.0.0.1:{port}", f"no answer within {DEADLINE:g} s")
    assert accepted, "the client must have reached the port"
    assert ended - accepted[0][1] < DEADLINE + SLACK


class RecordingHandler(http.server.BaseHTTPRequestHandler):
    connected = []

    def setup(self):
        self.connected.append(time.monotonic())
        super().setup()


def test_an_http_service_is_one_line_within_the_deadline(tmp_path):
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), RecordingHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        run, ended = montecarlo(tmp_path, "--scheduler", f"tcp://127.0.0.1:{server.server_address[1]}")
    finally:
        server.shutdown()
    assert_one_line(run, 1, f"no answer within {DEADLINE:g} s", "HTTP")
    assert "EiB" not in run.stderr
    assert ended - RecordingHandler.connected[0] < DEADLINE + SLACK


def test_a_service_that_greets_otherwise_is_not_a_dask_scheduler(tmp_path):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)

    greeted = []

    def greet():
        server.settimeout(300)
        connection, _ = server.accept()
        greeted.append(time.monotonic())
        connection.sendall(b"SSH-2.0-OpenSSH_9.2\r\n")
        time.sleep(2.0)
        connection.close()

    thread = threading.Thread(target=greet, daemon=True)
    thread.start()
    try:
        run, ended = montecarlo(tmp_path, "--scheduler", f"tcp://127.0.0.1:{server.getsockname()[1]}")
    finally:
        thread.join()
        server.close()
    assert_one_line(run, 1, "not a Dask scheduler", "SSH-2.0")
    assert ended - greeted[0] < SLACK


def test_a_refused_port_is_one_line(tmp_path):
    started = time.monotonic()
    run, ended = montecarlo(tmp_path, "--scheduler", f"tcp://127.0.0.1:{free_port()}")
    assert_one_line(run, 1, "cannot connect", "Connection refused")
    assert ended - started < START_UP


@pytest.mark.parametrize("options, words", [
    (["--scheduler", "tcp://127.0.0.1:99999"], ["port must be in [1, 65535]"]),
    (["--scheduler", "127.0.0.1:8786"], ["expected tls://HOST:PORT"]),
    (["--scheduler", "tcp://192.0.2.1:8786"], ["plain tcp://", "--allow-plain-tcp"]),
    (["--scheduler", "tls://127.0.0.1:8786"], ["tls:// needs --tls-ca-file and --tls-cert"]),
    (["--scheduler", "tls://127.0.0.1:8786", "--tls-ca-file", "/nonexistent/ca.pem", "--tls-cert", "/nonexistent/c"],
     ["--tls-ca-file /nonexistent/ca.pem: no such file"]),
    (["--scheduler", "tls://127.0.0.1:8786", "--tls-ca-file", str(ROOT / "README.md"), "--tls-cert",
      str(ROOT / "README.md")], ["cannot load them as a CA, certificate and key"]),
    (["--tls-cert", "c.pem"], ["for a --scheduler"]),
    (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], ["--workers sizes the embedded cluster"]),
    (["--scheduler-timeout", "0"], ["--scheduler-timeout must be in (0, 3600]"]),
    (["--workers", "0"], ["--workers must be in [1, 256]"]),
])
def test_a_scheduler_option_that_cannot_be_right_is_refused_before_any_work(tmp_path, options, words):
    run, _ = montecarlo(tmp_path, *options)
    assert_one_line(run, 2, *words)


def test_a_scheduler_without_workers_is_one_line_within_the_deadline(tmp_path):
    port = free_port()
    scheduler = start_scheduler(port, None)
    try:
        started = time.monotonic()
        run, ended = montecarlo(tmp_path, "--scheduler", f"tcp://127.0.0.1:{port}")
    finally:
        stop([scheduler])
    assert_one_line(run, 1, f"no worker within {DEADLINE:g} s")
    assert ended - started < START_UP + DEADLINE


def test_the_scheduler_killed_mid_study_is_one_line_within_the_deadline(tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    processes = [start_scheduler(port, None), start_worker(address, None)]
    try:
        wait_for_workers(address, 1)
        command = subprocess.Popen([sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo",
                                    str(study_file(tmp_path, duration=20000.0)), "--samples", "40", "--chunk", "1",
                                    "--scheduler", address, "--scheduler-timeout", str(DEADLINE)], cwd=ROOT,
                                   env={**ENV, "REACTOR_SIM_PROGRESS": "1"},      # progress on a pipe: asked for
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = command.stderr.readline()          # the progress's first line: 1 of 40 plants done
        assert "/40 plants" in first, first
        os.killpg(processes[0].pid, signal.SIGKILL)
        killed = time.monotonic()
        _, rest = command.communicate(timeout=300)
        after_kill = time.monotonic() - killed
    finally:
        stop(processes)
    lines = [line for line in rest.strip().splitlines() if "plants" not in line or "error" in line]
    assert command.returncode == 1, rest[-2000:]
    assert len(lines) == 1 and lines[0].startswith("reactor-sim montecarlo: error: "), rest[-2000:]
    assert "lost the scheduler mid-study" in lines[0]
    assert after_kill < DEADLINE + SLACK


STALLED_GATHER = textwrap.dedent("""
    import os, signal, sys, threading, time
    from reactor_sim.tools.dask_engine import Connection, EngineError, engine

    def task(i):
        time.sleep(0.5 * i)
        if i:   # this worker stops (as under the OOM killer) 1 s after finishing, before the result is fetched
            threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGSTOP)).start()
        return i

    def slow_progress(done, total):
        time.sleep(3.0)

    if __name__ == "__main__":
        with engine(Connection(scheduler=sys.argv[1], timeout=float(sys.argv[2]))) as cluster:
            started = time.monotonic()
            try:
                cluster.map(task, [(0,), (1,)], progress=slow_progress)
                print("GATHERED")
            except EngineError as error:
                print(f"{time.monotonic() - started:.1f} {error}")
""")


def test_a_worker_stalled_while_its_result_is_gathered_is_one_line_within_the_deadline(tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    processes = [start_scheduler(port, None), start_worker(address, None), start_worker(address, None)]
    try:
        wait_for_workers(address, 2)
        run = subprocess.run([sys.executable, "-c", STALLED_GATHER, address, str(DEADLINE)], cwd=ROOT, env=ENV,
                             capture_output=True, text=True, timeout=300)
    finally:
        stop(processes)
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 1, run.stdout + run.stderr[-2000:]
    seconds, message = lines[0].split(" ", 1)
    assert "could not be fetched from its worker" in message
    assert float(seconds) < 3.0 + DEADLINE + SLACK     # the slow progress, the deadline, polling under load


WORKERS_GONE = textwrap.dedent("""
    import sys, time
    from reactor_sim.tools.dask_engine import Connection, EngineError, engine

    def task(i):
        time.sleep(0.5)
        return i

    if __name__ == "__main__":
        worker_pid = int(sys.argv[3])
        def kill_the_worker(done, total):
            if done == 1:
                import os, signal
                os.kill(worker_pid, signal.SIGKILL)
                kill_the_worker.at = time.monotonic()
        with engine(Connection(scheduler=sys.argv[1], timeout=float(sys.argv[2]))) as cluster:
            try:
                cluster.map(task, [(i,) for i in range(20)], progress=kill_the_worker)
                print("FINISHED")
            except EngineError as error:
                print(f"{time.monotonic() - kill_the_worker.at:.1f} {error}")
""")


def test_every_worker_gone_mid_study_is_one_line_within_the_deadline(tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    processes = [start_scheduler(port, None), start_worker(address, None)]
    try:
        wait_for_workers(address, 1)
        run = subprocess.run([sys.executable, "-c", WORKERS_GONE, address, str(DEADLINE), str(processes[1].pid)],
                             cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    finally:
        stop(processes)
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 1, run.stdout + run.stderr[-2000:]
    seconds, message = lines[0].split(" ", 1)
    assert message.endswith(f"no worker left for {DEADLINE:g} s (1 of 20 tasks done)"), message
    assert float(seconds) < DEADLINE + SLACK
