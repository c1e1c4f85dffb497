"""Monte Carlo on Dask: a real `dask scheduler` with two `dask worker` processes (on 127.0.0.1) gives exactly the
embedded cluster's numbers, also when one worker is killed with SIGKILL mid-study (its tasks rerun elsewhere)."""
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CONFIG, ROOT
from reactor_sim.core.experiment import experiment_from_dict
from reactor_sim.tools.dask_engine import engine
from reactor_sim.tools.study import run_study

pytestmark = pytest.mark.core

DASK = str(Path(sys.executable).parent / "dask")
EIGHT = ("a10", "a20", "gamma1", "gamma2", "alpha1", "alpha2", "beta1", "beta2")
SAMPLES, CHUNK = 24, 2


def study_experiment():
    data = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
    data["duration"] = 60.0
    data["realism"] = {"seed": 11, "sensor": {"noise_std": 0.05}, "actuator": {"lag": 0.5},
                       "uncertainty": {k: {"distribution": "uniform", "fraction": 0.1} for k in EIGHT}}
    return experiment_from_dict(data, source="study.yaml")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def embedded():
    experiment = study_experiment()
    with engine(workers=2) as client:
        return run_study(client, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK)


@pytest.fixture
def cluster():
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    processes = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                  cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)]
    for _ in range(2):
        processes.append(subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny",
                                           "--no-dashboard", "--host", "127.0.0.1"], cwd=ROOT, env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          start_new_session=True))
    deadline = time.monotonic() + 120
    while True:                       # the scheduler listens (a loaded machine takes a while to start it)
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            assert time.monotonic() < deadline, "dask scheduler did not start within 120 s"
            time.sleep(0.2)
    try:
        yield address, processes[1:]
    finally:
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def wait_for_workers(client, count, timeout=120.0):
    client.wait_for_workers(count, timeout=timeout)


def assert_same(study, reference):
    assert np.array_equal(study.indices, reference.indices)
    for key, values in reference.figures.items():
        assert np.array_equal(study.figures[key], values, equal_nan=True), key
    assert np.array_equal(study.envelope_y, reference.envelope_y)


def test_a_scheduler_and_two_workers_give_exactly_the_embedded_numbers(embedded, cluster):
    address, workers = cluster
    experiment = study_experiment()
    with engine(scheduler=address) as client:
        wait_for_workers(client, 2)
        study = run_study(client, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK)
        ran_on = {worker for worker, keys in client.has_what().items()}
    assert_same(study, embedded)
    assert len(ran_on) == 2
    assert len(set(study.figures["IAE"])) == SAMPLES   # 24 different plants


def test_kill_9_of_a_worker_mid_study_gives_the_same_result(embedded, cluster):
    address, workers = cluster
    experiment = study_experiment()
    killed = {}

    def kill_one_worker(done, total):
        if not killed and done >= 2 * CHUNK:
            killed["at"] = (done, total)
            os.killpg(workers[0].pid, signal.SIGKILL)

    with engine(scheduler=address) as client:
        wait_for_workers(client, 2)
        study = run_study(client, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK,
                          progress=kill_one_worker)
        survivors = len(client.scheduler_info()["workers"])
    assert killed["at"][0] < SAMPLES, "the worker must die while tasks are left"
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    assert survivors == 1
    assert_same(study, embedded)
