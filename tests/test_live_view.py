"""
The live view (issue 21): `reactor-sim run --foxglove` against the real Foxglove client library.

tests/live_client/client.mjs is @foxglove/ws-protocol's FoxgloveClient (installed from tests/live_client's
package-lock.json by tools/install.sh) decoding each message with the advertised ros2msg schema, as the app
does. Shown: every temperature sample of a lockstep run arrives, equal to the run's CSV; a gain set from the
client is the controller node's parameter and its law's (the run equals the offline loop with that gain); a bad
gain is refused in the node's own words and changes nothing; the client's default subprotocol is refused.
"""
from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

pytestmark = pytest.mark.ros

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (tools/install.sh installs it)")
CLIENT = ROOT / "tests" / "live_client" / "client.mjs"
NODE = shutil.which("node")
if NODE is None:
    pytest.skip("Node.js is not installed: no Foxglove client to test the live view with", allow_module_level=True)
if not (CLIENT.parent / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
    pytest.skip("tests/live_client/node_modules is missing (tools/install.sh runs npm ci there)",
                allow_module_level=True)

from reactor_control.laws.controllers import Gains  # noqa: E402
from reactor_control.loop import interface  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_control.loop.simulate import run_experiment  # noqa: E402
from reactor_sim.ros.stamps import sample_stamp_ns  # noqa: E402
from tests.rosgraph import NodeProcess, read_csv, ros_env  # noqa: E402

DOMAIN_ID = 81
EXPERIMENT = ROOT / "config" / "pid_setpoint.yaml"
NAMESPACE = "live_view"
KP_SET, KP_REFUSED = 2.0, -1.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def client(port: int, subprotocol: str, samples: int, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([NODE, str(CLIENT), f"ws://127.0.0.1:{port}", subprotocol, NAMESPACE, str(samples),
                           str(KP_SET), str(KP_REFUSED)], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """
    `reactor-sim run --foxglove` of the thesis PID setpoint test with the client attached.

    (client report, the run's JSON, its CSV).
    """
    out = tmp_path_factory.mktemp("live")
    port = free_port()
    run = NodeProcess.start([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(EXPERIMENT), "--json",
                             "--namespace", NAMESPACE, "--foxglove", f"127.0.0.1:{port}", "--csv",
                             str(out / "run.csv")], ros_env(DOMAIN_ID))
    try:
        steps = load_experiment(EXPERIMENT).steps
        seen = client(port, "foxglove.sdk.v1", steps + 1)
        code = run.wait(timeout=120)
    finally:
        run.kill_group()
    assert seen.returncode == 0, (seen.stdout[-2000:], seen.stderr[-2000:], run.output()[-3000:])
    assert code == 0, run.output()[-3000:]
    return json.loads(seen.stdout), run.output(), read_csv(out / "run.csv")


def test_every_temperature_sample_of_a_lockstep_run_reaches_the_client_equal_to_the_csv(live_run):
    seen, _, csv = live_run
    by_stamp = {}
    for stamp, value in seen["temperature"]:      # a re-published sample (a loaded loop) comes again, unchanged
        assert by_stamp.setdefault(int(stamp), value) == value
    expected_stamps = [sample_stamp_ns(k, 0.05) for k in range(len(csv["t"]))]
    assert sorted(by_stamp) == expected_stamps and len(expected_stamps) == 4001
    assert np.array_equal([by_stamp[stamp] for stamp in expected_stamps], csv["T"])


def test_every_topic_is_a_cdr_channel_with_its_ros2_schema_and_decodes_with_it(live_run):
    seen, _, _ = live_run
    for topic in interface.TOPICS:
        name = topic.name if topic.name == interface.DIAGNOSTICS_TOPIC else f"/{NAMESPACE}/{topic.base}"
        channel = seen["channels"][name]
        assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == ("cdr", "ros2msg", topic.type)
        assert seen["decoded"][name] > 0, name
    assert seen["serverInfo"]["capabilities"][:1] == ["parameters"]


def test_a_gain_set_from_the_client_is_the_controllers_parameter_and_drives_its_law(live_run):
    seen, _, csv = live_run
    kp = f"/{NAMESPACE}/controller.kp"
    assert seen["parameters"][kp] == 1.7684 and seen["parameters"][f"/{NAMESPACE}/plant.h"] == 0.05
    assert [p["value"] for p in seen["setGood"] + seen["afterGood"]] == [KP_SET, KP_SET]
    experiment = load_experiment(EXPERIMENT)
    offline = run_experiment(experiment, Gains(**dict(experiment.gains.as_dict(), kp=KP_SET)))
    assert np.max(np.abs(offline.y - csv["T"])) <= 1e-9
    nominal = run_experiment(experiment)
    assert np.max(np.abs(nominal.y - csv["T"])) > 0.1       # the set gain, not the file's, ran the loop


def test_a_bad_gain_is_refused_in_the_nodes_words_and_changes_nothing(live_run):
    seen, _, _ = live_run
    kp = f"/{NAMESPACE}/controller.kp"
    refusal = interface.parameter("controller", "kp").problem(KP_REFUSED)
    assert [(s["level"], s["message"], s["id"]) for s in seen["statuses"]] == [(2, f"{kp}: {refusal}", "set-bad")]
    assert [p["value"] for p in seen["setBad"] + seen["afterBad"]] == [KP_SET, KP_SET]


def test_the_client_libraries_default_subprotocol_is_refused_with_http_400():
    port = free_port()
    node = NodeProcess.start(["foxglove", "--ros-args", "-p", f"port:={port}",
                              "-r", f"__ns:=/{NAMESPACE}_alone"], ros_env(DOMAIN_ID + 1))
    try:
        refused = client(port, "foxglove.websocket.v1", 1, timeout=120)
    finally:
        node.kill_group()
    assert refused.returncode == 3 and json.loads(refused.stdout) == {"error": "HTTP 400"}


@pytest.mark.parametrize("value", ["8765", "localhost:port", "127.0.0.1:70000"])
def test_a_bad_foxglove_address_stops_the_run_before_any_node_with_exit_2(value):
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(EXPERIMENT), "--foxglove", value],
                         capture_output=True, text=True, timeout=120, env=ros_env(DOMAIN_ID + 2))
    assert out.returncode == 2
    assert out.stderr.strip() == (f"reactor-sim run: error: --foxglove {value}: expected HOST:PORT, a TCP port in "
                                  f"[0, 65535] (e.g. 127.0.0.1:8765)")


def test_a_port_in_use_stops_the_foxglove_node_in_one_line_with_exit_2():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        node = NodeProcess.start(["foxglove", "--ros-args", "-p", f"port:={port}"], ros_env(DOMAIN_ID + 3))
        try:
            code = node.wait(timeout=120)
        finally:
            node.kill_group()
    assert code == 2
    assert node.output().strip().splitlines()[-1].startswith(
        f"foxglove: error: port={port}: the WebSocket server cannot listen on 127.0.0.1:{port}: ")
