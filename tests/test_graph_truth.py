"""
Issue 20, "every command says the truth" (round 2), through the real node graph.

The graph is processes over Fast DDS, localhost discovery: a run that is not the experiment's controller alone exits
nonzero and names why, and its JSON names the loop that ran.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from tests.rosgraph import ros_env, run_experiments_through_the_graph

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = 67
RUN_TIMEOUT_S = 600


def variant(source: str, out: Path, name: str, duration: float, **sections) -> Path:
    data = yaml.safe_load((ROOT / "config" / source).read_text())
    data.update(name=name, duration=duration)
    for section, values in sections.items():
        data[section].update(values)
    path = out / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("truth_runs")
    paths = [variant("nmpc_kelvin.yaml", out, "nmpc_cut_off", 30.0, nmpc={"period": 6.0, "max_iterations": 1}),
             variant("cascade_kelvin.yaml", out, "cascade_short", 30.0)]
    return run_experiments_through_the_graph(paths, out, ros_env(DOMAIN_ID), RUN_TIMEOUT_S)


def test_an_nmpc_run_whose_solves_fail_names_the_fallbacks_and_exits_5(graph_runs):
    """Item 3: every solve cut off after one IPOPT iteration: the run is not the NMPC's optimum."""
    code, output = graph_runs["nmpc_cut_off"]
    assert code == 5, output
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    assert report["controller"] == "nmpc" and report["complete"] is False
    assert any(f.startswith("the NMPC fell back ") and f.endswith("not the NMPC's optimum") for f in report["faults"])


def test_the_json_of_a_cascade_run_names_the_cascade(graph_runs):
    """Item 1: the JSON names the loop that ran (it said the inner controller's type, or 'pid' for the NMPC)."""
    code, output = graph_runs["cascade_short"]
    assert code == 0, output
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    assert report["controller"] == "cascade/tdof_npid" and report["complete"] is True


def test_an_nmpc_node_with_a_period_of_h_refuses_to_start_in_one_line():
    """Item 18: it built its problem for minutes, growing, deaf to SIGINT; now one line and exit 2 at start."""
    from tests.rosgraph import NodeProcess

    with NodeProcess.start(["nmpc", "--ros-args", "-p", "period:=0.05"], ros_env(DOMAIN_ID + 1)) as node:
        code = node.wait(timeout=60)
        output = node.output()
    assert code == 2, output
    assert "period: expected at least batch_end / 1000 = 3.6 s (at most 1000 moves up to the batch end), got 0.05" \
        in output and "Traceback" not in output


def test_live_values_that_would_poison_a_run_are_refused_with_a_short_reason():
    """
    Item 4 (a 1 M-pair points table) and items 10/11 (huge noise, tiny quantization) are refused live.

    Item 4: a 1 M-pair points table set live (the node sent 6 of 60 samples per 3 s, the run ended complete); item
    10/11: the plant's noise_std 1e308 (the controller's u was NaN for the rest of the run) and quantization 1e-320
    (every reading inf). Each is refused with the reason, in a reason of bounded length; the node keeps its value.
    """
    from tests.ros_cli import Cli
    from tests.rosgraph import NodeProcess, ros_context

    env = ros_env(DOMAIN_ID + 2)
    with NodeProcess.start(["setpoint"], env) as setpoint, \
            NodeProcess.start(["plant", "--ros-args", "-p", "running:=false"], env) as plant, \
            ros_context(DOMAIN_ID + 2) as context:
        cli = Cli(context)
        table = [float(v) for k in range(1_000_000) for v in (k, 25.0)]
        (points,) = cli.param_set("/setpoint", points=table)
        assert not points.successful and len(points.reason) < 200, points.reason[:300]
        assert points.reason.endswith("(2000000 values): setpoint.points: expected at most 10000 [time, value] "
                                      "pairs, got 1000000"), points.reason
        noise, quantization = cli.param_set("/plant", noise_std=1e308, quantization=1e-320)
        assert not noise.successful and noise.reason == "noise_std: 1e+308 out of range [0.0, 1000.0]"
        assert not quantization.successful and quantization.reason == (
            "quantization=1e-320: expected 0 (none) or a resolution of at least 1e-09 °C, got 1e-320")
        assert setpoint.alive() and plant.alive()


def test_ros2_param_load_of_a_nodes_own_dump_is_accepted_and_an_unknown_name_is_named():
    """
    Item 16: every .inf of the dump is taken, and an unknown name is refused naming it.

    Every .inf of the dump (sigma, end_time, rate_limit) was refused ('Wrong parameter type': ros2param sends it as the
    string 'inf'); an unknown name was refused as 'undeclared parameter(s): []'.
    """
    import math

    from tests.ros_cli import Cli
    from tests.rosgraph import NodeProcess, ros_context

    env = ros_env(DOMAIN_ID + 3)
    with NodeProcess.start(["controller"], env) as controller, \
            NodeProcess.start(["plant", "--ros-args", "-p", "running:=false", "-p", "end_time:=.inf"], env), \
            ros_context(DOMAIN_ID + 3) as context:
        cli = Cli(context)
        for node, infinite in (("/controller", "sigma"), ("/plant", "end_time"), ("/plant", "rate_limit")):
            dump = cli.param_dump(node)
            assert f"{infinite}: .inf" in dump
            results = cli.param_load(node, dump)
            refused = [r.reason for r in results if not r.successful and "read-only" not in r.reason
                       and "cannot be changed" not in r.reason]
            assert refused == [], refused
            assert math.isinf(cli.param_values(node)[infinite])
        (unknown,) = cli.param_set("/controller", kpp=1.0)
        assert not unknown.successful and unknown.reason.startswith(
            "Invalid access to undeclared parameter(s): ['kpp'] (no parameter of node controller; expected one of ["), \
            unknown.reason
        assert controller.alive()


def test_run_without_the_ament_prefix_finds_the_venvs_nodes(tmp_path):
    """
    Item 16: `reactor-sim run` without `. tools/env.sh` finds the nodes in the venv's prefix.

    It ended in OSError: Environment variable 'AMENT_PREFIX_PATH' is not set; the venv's prefix holds the index (and the
    nodes).
    """
    import os
    import sys

    from tests.rosgraph import NodeProcess

    path = variant("pid_setpoint.yaml", tmp_path, "no_ament_prefix", 5.0)
    env = {k: v for k, v in ros_env(DOMAIN_ID + 4).items() if k != "AMENT_PREFIX_PATH"}
    env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep) if not p.startswith(sys.prefix))
    with NodeProcess.start([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), "--json"], env) as run:
        code = run.wait(timeout=RUN_TIMEOUT_S)
        output = run.output()
    assert code == 0 and "Traceback" not in output, output
    assert json.loads(next(line for line in output.splitlines() if line.startswith("{")))["complete"] is True


def test_a_finished_lockstep_loop_goes_on_when_end_time_is_raised_and_refuses_a_second_plant():
    """
    Item 9 on a hand-started loop that reached end_time.

    `~/start` answered "successful" and did nothing, so did raising end_time; a second plant in the namespace made the
    first exit 3 on controller_timeout (its controller answered the newcomer) and the new one ran with the old nodes.
    Now ~/start says why not, a raised end_time resumes the integration, and both plants stop with the two-publisher
    error while the first stays up.
    """
    from sensor_msgs.msg import Temperature
    from std_srvs.srv import Trigger

    from reactor_sim.ros.qos import SAMPLE_QOS
    from reactor_sim.ros.stamps import stamp_ns
    from tests.ros_cli import Cli
    from tests.rosgraph import NodeProcess, ros_context, wait_until

    env = ros_env(DOMAIN_ID + 5)
    remap = ["--ros-args", "-r", "__ns:=/ns_end"]
    nodes = [NodeProcess.start([name, *remap], env) for name in ("controller", "setpoint", "disturbance")]
    plant = NodeProcess.start(["plant", *remap, "-p", "end_time:=1.0", "-p", "controller_timeout:=1.0", "-p",
                               "running:=false"], env)
    second = None
    try:
        with ros_context(DOMAIN_ID + 5) as context:
            cli = Cli(context)
            stamps = []
            probe = cli.node.create_subscription(Temperature, "/ns_end/temperature",
                                                 lambda msg: stamps.append(stamp_ns(msg.header.stamp)), SAMPLE_QOS)
            # the loop runs its second in a moment: started once the probe reads the plant
            assert wait_until(lambda: probe.get_publisher_count() == 1, 120, spin=cli.spin)
            assert cli.param_set("/ns_end/plant", running=True)[0].successful
            assert wait_until(lambda: stamps and max(stamps) == 1_000_000_000, 120, spin=cli.spin), stamps[-3:]
            start = cli.service_call("/ns_end/plant/start", Trigger)
            assert not start.success and start.message == ("end_time 1 s reached: nothing to start (raise end_time "
                                                           "to go on, or ~/reset to run again)")
            (raised,) = cli.param_set("/ns_end/plant", end_time=2.0)
            assert raised.successful
            assert wait_until(lambda: max(stamps) == 2_000_000_000, 60, spin=cli.spin), max(stamps)
            cli.spin(2.0)          # the controller_timeout of 1 s passes: a finished loop does not time out
            assert plant.alive(), plant.output()[-2000:]
            second = NodeProcess.start(["plant", *remap, "-p", "end_time:=1.0"], env)
            clash = "2 publishers on /ns_end/temperature: another plant runs in this namespace; integration stopped"
            assert wait_until(lambda: clash in plant.output() and clash in second.output(), 60, spin=cli.spin), (
                plant.output()[-2000:], second.output()[-2000:])
            cli.spin(2.0)
            assert plant.alive() and second.alive() and "no control_input" not in plant.output()
    finally:
        for process in nodes + [plant] + ([second] if second else []):
            process.kill_group()


def test_a_plant_node_with_a_sensor_delay_of_1e9_samples_refuses_to_start_in_one_line():
    """Item 12: the plant grew to 3 GiB for its delay line and was killed; now exit 2 at start, one line."""
    from tests.rosgraph import NodeProcess

    with NodeProcess.start(["plant", "--ros-args", "-p", "delay:=1000000000"], ros_env(DOMAIN_ID + 6)) as node:
        code = node.wait(timeout=60)
        output = node.output()
    assert code == 2, output
    assert output.strip().splitlines()[-1] == "plant: error: delay: 1000000000 out of range [0, 100000]", output
