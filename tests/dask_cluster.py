"""
A real Dask cluster for the tests, as the README's recipe starts one.

A CA and a certificate made with openssl, `dask scheduler` and `dask worker` over TLS on 127.0.0.1, no dashboard; and a
client without the certificate, run in a process of its own (a refused Client can hang the next one in the same
process).
"""
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from conftest import ROOT

DASK = str(Path(sys.executable).parent / "dask")
ENV = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))

#: The README's recipe ("A cluster of your own"), word for word: a CA, and one certificate signed by it for the
#: scheduler, the workers and the clients.
CERTIFICATE_COMMANDS = (
    "openssl req -x509 -newkey rsa:2048 -nodes -days 365 -subj /CN=reactor-sim-dask-ca -keyout ca.key -out ca.pem",
    "openssl req -newkey rsa:2048 -nodes -subj /CN=reactor-sim-dask -keyout dask.key -out dask.csr",
    "openssl x509 -req -in dask.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 365 -out dask.pem",
)


def make_certificates(directory: Path) -> dict:
    for command in CERTIFICATE_COMMANDS:
        subprocess.run(command.split(), cwd=directory, check=True, capture_output=True, timeout=60)
    return {"ca": str(directory / "ca.pem"), "cert": str(directory / "dask.pem"), "key": str(directory / "dask.key")}


def tls_options(tls: dict) -> list[str]:
    return ["--tls-ca-file", tls["ca"], "--tls-cert", tls["cert"], "--tls-key", tls["key"]]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(arguments: list[str]) -> subprocess.Popen:
    return subprocess.Popen([DASK, *arguments], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def start_scheduler(port: int, tls: dict | None) -> subprocess.Popen:
    protocol = ["--protocol", "tls", *tls_options(tls)] if tls else []
    process = start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", "--dashboard-address",
                     "127.0.0.1:0", *protocol])
    wait_listening(port)
    return process


def start_worker(address: str, tls: dict | None, nanny: bool = False) -> subprocess.Popen:
    return start(["worker", address, "--nthreads", "1", *([] if nanny else ["--no-nanny"]), "--no-dashboard",
                  "--dashboard-address", "127.0.0.1:0", "--host", "127.0.0.1", *(tls_options(tls) if tls else [])])


def wait_listening(port: int, timeout: float = 120.0) -> None:
    """Until the port accepts (a loaded machine takes a while to start the scheduler)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            assert time.monotonic() < deadline, f"nothing listens on port {port} within {timeout} s"
            time.sleep(0.2)


def wait_for_workers(address: str, count: int, timeout: float = 120.0) -> None:
    """Until the scheduler at ``address`` (plain tcp) has ``count`` workers, asked without a Client."""
    from reactor_sim.tools.dask_engine import probe

    deadline = time.monotonic() + timeout
    while len(probe(address, None, 10.0).get("workers", {})) < count:
        assert time.monotonic() < deadline, f"{count} workers did not join {address} within {timeout} s"
        time.sleep(0.5)


def listening(processes) -> list:
    """Return the addresses the processes (and their children) listen on."""
    import psutil

    found = []
    for process in processes:
        parent = psutil.Process(process.pid)
        for each in [parent, *parent.children(recursive=True)]:
            found += [c.laddr for c in each.net_connections("inet") if c.status == psutil.CONN_LISTEN]
    return found


def stop(processes) -> None:
    for process in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


INTRUDER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from distributed import Client

    address, marker, mode = sys.argv[1:4]
    kwargs = {}
    if mode == "own-certificate":
        from distributed.security import Security
        kwargs["security"] = Security.temporary()
    def intrude(path=marker):
        Path(path).write_text("ran")
    try:
        client = Client(address, timeout=5, **kwargs)
        client.run_on_scheduler(intrude)
        client.run(intrude)
        print("CONNECTED")
    except Exception as error:
        print("REFUSED", type(error).__name__)
""")


def intrude(address: str, marker: Path, mode: str) -> str:
    """
    Return what a client without the cluster's certificate gets: "REFUSED …", "CONNECTED" or "HUNG".

    ``mode``: "tcp" plain, "tls-no-certificate", "own-certificate": another self-signed one; run in its own process.
    """
    host_port = address.split("://", 1)[1]
    target = {"tcp": f"tcp://{host_port}", "tls-no-certificate": f"tls://{host_port}",
              "own-certificate": f"tls://{host_port}"}[mode]
    try:
        done = subprocess.run([sys.executable, "-c", INTRUDER, target, str(marker), mode], cwd=ROOT, env=ENV,
                              capture_output=True, text=True, timeout=90)
    except subprocess.TimeoutExpired:
        return "HUNG"
    return done.stdout.strip().splitlines()[-1] if done.stdout.strip() else f"EXIT {done.returncode}"
