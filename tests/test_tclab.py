"""
The Temperature Control Lab as the plant (issue 21).

The tclab package's emulator under the project's controller with relay-tuned gains meets the step bars, relay autotuning
and PSO run on it, the graph gives the offline loop's samples bit for bit, and bad lab settings are refused in one line.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

pytest.importorskip("tclab", reason="the tclab package is not installed (tools/install.sh installs it)")

from reactor_control.laws.controllers import Gains  # noqa: E402
from reactor_control.tuning.lab import closed_loop, fit_lag_model, pso_tune, relay_test  # noqa: E402
from reactor_control.tuning.pso import PSOSettings  # noqa: E402
from reactor_control.laws.relay import tyreus_luyben  # noqa: E402
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict, load_experiment  # noqa: E402
from reactor_sim.plant.metrics import iae  # noqa: E402
from reactor_sim.plant.tclab_plant import LabSettings  # noqa: E402

EXPERIMENT = ROOT / "config" / "tclab_step.yaml"
DOMAIN_ID = 77
#: the relay test of config/tclab_step.yaml's gains (reactor-sim lab-tune ... relay: its defaults)
RELAY = {"amplitude": 0.3, "hysteresis": 0.3, "bias": 0.3}


def step_figures(t, y, final=40.0, band=0.5):
    """(overshoot above final, °C; the time from which |y - final| <= band stays, s)."""
    outside = np.flatnonzero(np.abs(y - final) > band)
    return float(np.max(y) - final), float(t[outside[-1] + 1]) if outside.size else 0.0


@pytest.mark.core
def test_relay_tuned_gains_settle_the_23_to_40_step_within_ten_lab_minutes_with_overshoot_below_1_degc():
    experiment = load_experiment(EXPERIMENT)
    lab = experiment.tclab
    result = relay_test(lab, 40.0, RELAY["amplitude"], RELAY["hysteresis"], RELAY["bias"], experiment.h, 3600.0)
    assert 0.3 < result.ku < 0.7 and 40.0 < result.pu < 80.0, (result.ku, result.pu)   # a plant mode, not 2h
    gains = tyreus_luyben(result.ku, result.pu, "thesis")
    assert {name: getattr(experiment.gains, name) for name in gains} == gains    # the file holds these gains
    run = closed_loop(experiment, lab)
    overshoot, settled = step_figures(run.t, run.y)
    assert run.y[0] == pytest.approx(23.0, abs=0.5) and overshoot <= 1.0 and settled <= 600.0, (overshoot, settled)


@pytest.mark.core
def test_pso_on_the_emulator_finds_gains_with_a_lower_iae_than_the_relay_ones_and_repeats_with_its_seed():
    experiment = load_experiment(EXPERIMENT)
    relay_run = closed_loop(experiment, experiment.tclab)
    settings = PSOSettings(swarm_size=6, iterations=4)
    gains, cost = pso_tune(experiment, experiment.tclab, (0.01, 1e-4, 0.0), (1.0, 0.02, 10.0), settings, seed=3)
    again, cost_again = pso_tune(experiment, experiment.tclab, (0.01, 1e-4, 0.0), (1.0, 0.02, 10.0), settings, seed=3)
    assert (gains, cost) == (again, cost_again)
    run = closed_loop(experiment, experiment.tclab, gains)
    assert cost == float(iae(run.t, run.ys, run.y)) < float(iae(relay_run.t, relay_run.ys, relay_run.y))


@pytest.mark.core
def test_the_emulator_loop_repeats_with_its_seed_and_heater_2_heats_t1():
    experiment = load_experiment(EXPERIMENT)
    first, second = closed_loop(experiment, experiment.tclab), closed_loop(experiment, experiment.tclab)
    assert np.array_equal(first.y, second.y) and np.array_equal(first.u, second.u)
    other_seed = closed_loop(experiment, LabSettings(seed=1))
    assert not np.array_equal(first.y, other_seed.y)
    heated = experiment.with_changes(disturbance=lambda t: np.full_like(t, 1.0),
                                     gains=Gains(kp=1e-9, ki=0.0), setpoint=lambda t: np.full_like(t, 23.0))
    cold = closed_loop(heated.with_changes(disturbance=lambda t: np.zeros_like(t)), experiment.tclab)
    warm = closed_loop(heated, experiment.tclab)
    assert warm.y[-1] > cold.y[-1] + 2.0          # heater 2 (d = 1) warms T1 through the board


@pytest.mark.core
@pytest.mark.parametrize("section, words", [
    ({"hardware": True}, "tclab.hardware=true: the real heater does not wait for the controller"),
    ({"speedup": 0.0}, "tclab.speedup: 0.0 out of range [0.001, 1000.0]"),
    ({"ambient": "warm"}, "tclab.ambient: expected a double, got 'warm'"),
    ({"port": 3}, "tclab.port: expected a string, got 3"),
    ({"fan": True}, "tclab.fan: unknown key; expected one of ['ambient', 'hardware', 'port', 'seed', 'speedup']"),
])
def test_a_bad_tclab_section_is_refused_in_one_line_naming_the_key(section, words):
    with pytest.raises(ExperimentError) as error:
        experiment_from_dict({"name": "lab", "h": 1.0, "duration": 10.0, "protocol": "thesis", "tclab": section},
                             "lab.yaml")
    assert words in str(error.value) and "\n" not in str(error.value)


@pytest.mark.core
def test_a_lab_experiment_starts_by_the_thesis_protocol_not_from_the_reactors_steady_input():
    with pytest.raises(ExperimentError) as error:
        experiment_from_dict({"name": "lab", "h": 1.0, "duration": 10.0, "tclab": {}}, "lab.yaml")
    assert str(error.value) == ("lab.yaml: protocol: expected thesis with a tclab section (a bumpless start holds "
                                "the reactor model's steady input; the lab starts from rest, the integral preset to "
                                "controller.initial_output), got 'bumpless'")


@pytest.mark.core
def test_lab_tune_relay_prints_the_gains_of_the_experiment_file_as_pure_json(tmp_path):
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "lab-tune", str(EXPERIMENT), "relay",
                          "--json", "--params-out", str(tmp_path / "lab.yaml")], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    experiment = load_experiment(EXPERIMENT)
    assert report["gains"] == {name: getattr(experiment.gains, name) for name in ("kp", "ki", "kd")}
    assert report["step"]["overshoot"] <= 1.0 and report["step"]["settling_time"] <= 600.0
    assert "kp: 0.148" in (tmp_path / "lab.yaml").read_text()


@pytest.mark.ros
def test_the_graph_with_the_tclab_node_gives_the_offline_loop_bit_for_bit_and_meets_the_step_bars(tmp_path):
    from tests.rosgraph import read_csv, ros_env

    csv = tmp_path / "lab.csv"
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(EXPERIMENT), "--json", "--csv",
                          str(csv), "--namespace", "lab_graph"], env=ros_env(DOMAIN_ID, REACTOR_SIM_PROGRESS=1),
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)          # stdout is the JSON alone; the progress is on stderr
    assert report["complete"] and report["source"] == "ROS graph, lockstep"
    assert "run tclab_step  901/901 samples" in out.stderr
    samples = read_csv(csv)
    experiment = load_experiment(EXPERIMENT)
    offline = closed_loop(experiment, experiment.tclab)
    assert np.array_equal(samples["T"], offline.y) and np.array_equal(samples["u"], offline.u)
    overshoot, settled = step_figures(samples["t"], samples["T"])
    assert overshoot <= 1.0 and settled <= 600.0
    assert report["metrics"]["ts"] == settled


@pytest.mark.ros
def test_the_tclab_node_without_a_board_stops_in_one_line_with_exit_2():
    from reactor_sim.tools.processes import find_executable
    from tests.rosgraph import ros_env

    executable = find_executable("tclab")
    out = subprocess.run([str(executable), "--ros-args", "-p", "hardware:=true", "-p", "lockstep:=false",
                          "-p", "port:=/dev/no_such_tclab"], env=ros_env(DOMAIN_ID + 1), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert "tclab: error: no TCLab board on /dev/no_such_tclab" in out.stderr.splitlines()[-1]
    lockstep = subprocess.run([str(executable), "--ros-args", "-p", "hardware:=true"], env=ros_env(DOMAIN_ID + 1),
                              capture_output=True, text=True, timeout=120)
    assert lockstep.returncode == 2 and "real time (lockstep:=false)" in lockstep.stderr


@pytest.mark.core
def test_the_hardware_experiment_is_real_time_and_simulate_refuses_a_lab_experiment():
    hardware = load_experiment(ROOT / "config" / "tclab_hardware.yaml")
    assert hardware.tclab.hardware and hardware.mode == "realtime"
    assert hardware.gains == load_experiment(EXPERIMENT).gains
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "simulate", str(EXPERIMENT)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip().endswith("the plant is the Temperature Control Lab (tclab section), not the reactor "
                                       "model: run it with `reactor-sim run` or tune on its emulator with "
                                       "`reactor-sim lab-tune`")


@pytest.mark.ros
def test_the_relay_autotuner_node_on_the_tclab_node_measures_what_the_offline_relay_test_measures():
    """
    The hardware's relay command (README "A real plant") on the lockstep emulator.

    The relay_autotuner node in the controller's place finds the Ku, Pu of the offline relay test cut at its handover,
    to the bit.
    """
    import re
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from reactor_control.laws.relay import START_UP_SWITCHES, measure_limit_cycle, upward_switches
    from reactor_sim.ros.qos import DIAGNOSTICS_QOS
    from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

    namespace, cycles = "lab_relay", 10
    remaps = ["-r", f"__ns:=/{namespace}", "-r", f"/clock:=/{namespace}/clock"]
    commands = [["tclab", "--ros-args", *remaps],
                ["setpoint", "--ros-args", *remaps, "-p", "h:=1.0", "-p", "profile:=constant", "-p", "value:=40.0"],
                ["disturbance", "--ros-args", *remaps, "-p", "h:=1.0"],
                ["relay_autotuner", "--ros-args", *remaps, "-p", "h:=1.0", "-p", f"bias:={RELAY['bias']}",
                 "-p", f"amplitude:={RELAY['amplitude']}", "-p", f"hysteresis:={RELAY['hysteresis']}",
                 "-p", f"cycles:={cycles}"]]
    messages = []
    env = ros_env(DOMAIN_ID + 2)
    with ros_context(DOMAIN_ID + 2) as context:
        node = rclpy.create_node("lab_relay_probe", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda msg: messages.extend(
            s.message for s in msg.status if s.name == f"/{namespace}/relay_autotuner"), DIAGNOSTICS_QOS)
        processes = [NodeProcess.start(command, env) for command in commands]
        try:
            tuned = wait_until(lambda: any(m.startswith("tuned:") for m in messages), 300.0,
                               spin=lambda seconds: executor.spin_once(timeout_sec=seconds))
            assert tuned, (messages[-3:], "\n".join(p.output()[-2000:] for p in processes))
            time.sleep(0.1)
        finally:
            for process in processes:
                process.kill_group()
            executor.shutdown()
            node.destroy_node()
    fields = dict(re.findall(r"(\w+)=([^\s;]+)", next(m for m in messages if m.startswith("tuned:"))))
    offline = relay_test(LabSettings(), 40.0, RELAY["amplitude"], RELAY["hysteresis"], RELAY["bias"], 1.0, 3600.0)
    handover = next(n for n in range(len(offline.u))
                    if len(upward_switches(offline.u[:n])) >= START_UP_SWITCHES + cycles + 1)
    ku, pu, a, _ = measure_limit_cycle(offline.t[:handover], offline.y[:handover], offline.u[:handover],
                                       RELAY["amplitude"])
    assert (float(fields["Ku"]), float(fields["Pu"]), float(fields["a"])) == (ku, pu, a)
    assert abs(ku - offline.ku) < 0.05 * offline.ku and abs(pu - offline.pu) < 0.05 * offline.pu


@pytest.mark.ros
def test_t1_above_the_safety_limit_turns_the_heaters_off_and_ends_the_run_with_the_alarm(tmp_path):
    from tests.rosgraph import ros_env

    hot = tmp_path / "hot.yaml"
    hot.write_text(EXPERIMENT.read_text().replace("graph: {mode: lockstep, namespace: tclab_step}",
                                                  "graph: {mode: lockstep, namespace: lab_hot, safety_limit: 30.0}"))
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(hot)], env=ros_env(DOMAIN_ID + 3),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 1, out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("reactor-sim run: error: alarm from /lab_hot/tclab: T1 = 30.") and last.endswith(
        "beyond safety_limit 30.0 °C: heaters off"), last


@pytest.mark.core
def test_a_model_fitted_to_a_recorded_run_finds_the_emulators_lags_and_pso_on_it_tunes_the_emulator(tmp_path):
    """
    The hardware's PSO path.

    Fit the two-lag model to a run (here the emulator's, as `run --csv` writes it), tune on the model, check the gains
    on the emulator.
    """
    experiment = load_experiment(EXPERIMENT)
    recorded = closed_loop(experiment, experiment.tclab)
    model, rms = fit_lag_model(recorded.t, recorded.u, recorded.y)
    assert rms < 0.2 and abs(model.tau_sensor - 140.0) < 7.0 and model.ambient == recorded.y[0]   # tclab's 140 s
    gains, cost = pso_tune(experiment, experiment.tclab, (0.01, 1e-4, 0.0), (1.0, 0.02, 10.0),
                           PSOSettings(swarm_size=8, iterations=6), seed=0, model=model)
    on_model = closed_loop(experiment, experiment.tclab, gains, model=model)
    assert cost == float(iae(on_model.t, on_model.ys, on_model.y))
    on_emulator = closed_loop(experiment, experiment.tclab, gains)
    overshoot, settled = step_figures(on_emulator.t, on_emulator.y)
    assert overshoot <= 1.0 and settled <= 600.0, (gains, overshoot, settled)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,value\n0,1\n")
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "lab-tune", str(EXPERIMENT), "pso", "--fit",
                          str(bad)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.startswith(f"reactor-sim lab-tune: error: --fit {bad}: not the CSV of a "
                                                         f"run (columns t, u, T)")
