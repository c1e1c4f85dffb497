"""
Monte Carlo on Dask.

A real `dask scheduler` with two `dask worker` processes over TLS (the README's recipe, on 127.0.0.1) gives exactly the
embedded cluster's numbers, and the in-process engine's, also when one worker is killed with SIGKILL mid-study (its
tasks rerun elsewhere); neither cluster lets a client without its certificate in (each intruder in its own process), and
the embedded one listens on loopback only, with no HTTP route.
"""
import os
import signal

import numpy as np
import psutil
import pytest
import yaml

from conftest import CONFIG
from dask_cluster import free_port, intrude, listening, make_certificates, start_scheduler, start_worker, stop
from reactor_control.loop.experiment import experiment_from_dict
from reactor_sim.tools.dask_engine import Cluster, Connection, InProcess, engine
from reactor_sim.tools.study import run_study

pytestmark = pytest.mark.core

EIGHT = ("a10", "a20", "gamma1", "gamma2", "alpha1", "alpha2", "beta1", "beta2")
SAMPLES, CHUNK = 24, 2
INTRUSIONS = ("tcp", "tls-no-certificate", "own-certificate")


def study_experiment():
    data = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
    data["duration"] = 60.0
    data["realism"] = {"seed": 11, "sensor": {"noise_std": 0.05}, "actuator": {"lag": 0.5},
                       "uncertainty": {k: {"distribution": "uniform", "fraction": 0.1} for k in EIGHT}}
    return experiment_from_dict(data, source="study.yaml")


@pytest.fixture(scope="module")
def embedded():
    """Return the study on an embedded cluster of 2 workers, and that cluster, kept running for the module."""
    experiment = study_experiment()
    with engine(Connection(workers=2)) as cluster:
        assert isinstance(cluster, Cluster)
        yield cluster, run_study(cluster, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK)


@pytest.fixture(scope="module")
def tls(tmp_path_factory):
    return make_certificates(tmp_path_factory.mktemp("tls"))


@pytest.fixture
def cluster(tls):
    port = free_port()
    address = f"tls://127.0.0.1:{port}"
    processes = [start_scheduler(port, tls)]
    processes += [start_worker(address, tls) for _ in range(2)]
    try:
        yield address, processes
    finally:
        stop(processes)


def on(address, tls) -> Connection:
    return Connection(scheduler=address, tls_ca_file=tls["ca"], tls_cert=tls["cert"], tls_key=tls["key"],
                      timeout=120.0)


def assert_same(study, reference):
    assert np.array_equal(study.indices, reference.indices)
    for key, values in reference.figures.items():
        assert np.array_equal(study.figures[key], values, equal_nan=True), key
    assert np.array_equal(study.envelope_y, reference.envelope_y)


def test_in_process_gives_exactly_the_embedded_clusters_numbers(embedded):
    experiment = study_experiment()
    with engine(Connection()) as here:
        assert isinstance(here, InProcess)
        study = run_study(here, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK)
    assert_same(study, embedded[1])
    assert len(set(study.figures["IAE"])) == SAMPLES   # 24 different plants


def test_a_tls_scheduler_and_two_workers_give_exactly_the_embedded_numbers(embedded, cluster, tls, tmp_path):
    address, processes = cluster
    experiment = study_experiment()
    with engine(on(address, tls)) as remote:
        remote.client.wait_for_workers(2, timeout=120)
        study = run_study(remote, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK)
        ran_on = set(remote.client.has_what())
    assert_same(study, embedded[1])
    assert len(ran_on) == 2
    addresses = listening(processes)
    assert len(addresses) >= 6 and all(a.ip == "127.0.0.1" for a in addresses), addresses   # each: comm + HTTP
    for mode in INTRUSIONS:
        marker = tmp_path / f"{mode}.ran"
        assert intrude(address, marker, mode) != "CONNECTED", mode
        assert not marker.exists(), mode


def test_kill_9_of_a_worker_mid_study_gives_the_same_result(embedded, cluster, tls):
    address, processes = cluster
    workers = processes[1:]
    experiment = study_experiment()
    killed = {}

    def kill_one_worker(done, total):
        if not killed and done >= 2 * CHUNK:
            killed["at"] = (done, total)
            os.killpg(workers[0].pid, signal.SIGKILL)

    with engine(on(address, tls)) as remote:
        remote.client.wait_for_workers(2, timeout=120)
        study = run_study(remote, experiment, experiment.gains, "tdof_npid", SAMPLES, CHUNK, progress=kill_one_worker)
        survivors = len(remote.client.scheduler_info()["workers"])
    assert killed["at"][0] < SAMPLES, "the worker must die while tasks are left"
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    assert survivors == 1
    assert_same(study, embedded[1])


def test_the_embedded_cluster_admits_no_client_without_its_certificate(embedded, tmp_path):
    cluster, _ = embedded
    assert cluster.address.startswith("tls://127.0.0.1:")
    for mode in INTRUSIONS:
        marker = tmp_path / f"{mode}.ran"
        assert intrude(cluster.address, marker, mode).startswith(("REFUSED", "HUNG")), mode
        assert not marker.exists(), mode
    this = psutil.Process()
    listening = [c.laddr for p in [this, *this.children(recursive=True)] for c in p.net_connections("inet")
                 if c.status == psutil.CONN_LISTEN]
    assert len(listening) >= 4                     # scheduler, its HTTP server, a worker each
    assert all(address.ip == "127.0.0.1" for address in listening), listening
    assert 8787 not in {address.port for address in listening}
