"""
Issue 20, "every command says the truth" (round 2), without a ROS graph.

Each input of the issue that gave a wrong figure with exit 0, a traceback after the work, a hang or an unbounded
resource, fed as the issue gives it. A bad input is one line on stderr naming it and what is allowed, exit 2, before any
work (no node started: subprocess.Popen spied; no solve: the optimiser spied).
"""
from __future__ import annotations

import subprocess

import numpy as np

import pytest
import yaml

from conftest import CONFIG
from reactor_sim.tools import cli

pytestmark = pytest.mark.core

CASCADE = yaml.safe_load((CONFIG / "cascade_kelvin.yaml").read_text())
NMPC = yaml.safe_load((CONFIG / "nmpc_kelvin.yaml").read_text())
PID = yaml.safe_load((CONFIG / "pid_setpoint.yaml").read_text())
JACKET = "config/exponential_trajectory_kelvin.yaml"


def one_line_error(argv, capsys, monkeypatch) -> str:
    """`reactor-sim ARGV` in this process: exit 2, one line on stderr, nothing on stdout, no node, no solve."""
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("a node was started"))
    from reactor_sim.tools.commands import optimize
    monkeypatch.setattr(optimize, "optimal_jacket", lambda *a, **k: pytest.fail("a solve was started"))
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"reactor-sim {argv[0]}: error: "), err
    return err.strip()


def experiment_file(tmp_path, data, **changes) -> str:
    """Return the experiment ``data`` with sections changed: {"cascade": {"seed": 2**70}} merges into cascade."""
    data = yaml.safe_load(yaml.safe_dump(data))
    for section, values in changes.items():
        if isinstance(values, dict) and isinstance(data.get(section), dict):
            data[section].update(values)
        else:
            data[section] = values
    path = tmp_path / "experiment.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


# --- 15: every value the nodes would refuse is refused by the file check, before any node starts ---------------
@pytest.mark.parametrize("base, changes, expected", [
    (CASCADE, {"cascade": {"analyser_period": 1e-300}}, "cascade.analyser_period: expected at least one sample "
                                                        "h = 0.05, got 1e-300"),
    (CASCADE, {"cascade": {"seed": 2 ** 70}}, "cascade.seed: expected an integer in [-9223372036854775808, "
                                              "9223372036854775807], got "
                                              "1180591620717411303424"),
    (NMPC, {"nmpc": {"max_iterations": 10 ** 30}}, "nmpc.max_iterations: expected an integer in [1, 2147483647], "
                                                   "got 1000000000000000000000000000000"),
    (NMPC, {"nmpc": {"period": 1e-300}}, "nmpc.period: expected at least batch_end / 1000 = 3.6 s (at most 1000 "
                                         "moves up to the batch end), got 1e-300"),
    (PID, {"realism": {"seed": 2 ** 64}}, "realism.seed: expected an integer in [0, 9223372036854775807], "
                                          "got 18446744073709551616"),
])
@pytest.mark.parametrize("command", ["run", "simulate"])
def test_values_a_node_refuses_are_refused_in_the_file_before_any_node(tmp_path, capsys, monkeypatch, base, changes,
                                                                       expected, command):
    path = experiment_file(tmp_path, base, **changes)
    assert one_line_error([command, path], capsys, monkeypatch).endswith(f"{path}: {expected}")


@pytest.mark.parametrize("argv, expected", [
    (["--t-min", "125", "--t-max", "25"], "--t-min 125 --t-max 25: expected finite bounds with --t-min below --t-max"),
    (["--t-max", "nan"], "--t-min 24.85 --t-max nan: expected finite bounds with --t-min below --t-max"),
    (["--jacket-t-max", "20"], "--jacket-t-max 20: expected a limit above the initial temperature T(0) = 25 °C"),
    (["--rate-limit", "0"], "--rate-limit 0: expected a number > 0 (1/s)"),
    (["--csv", "/tmp"], "--csv /tmp: is a directory; give a file name"),
    (["--setpoint-out", "/no/such/dir/s.yaml"], "--setpoint-out /no/such/dir/s.yaml: no such directory /no/such/dir"),
])
def test_optimize_refuses_bad_options_before_the_first_solve(capsys, monkeypatch, argv, expected):
    assert (one_line_error(["optimize", JACKET, *argv], capsys, monkeypatch)
            == f"reactor-sim optimize: error: {expected}")


# --- 11, 12: sensor settings bounded; a divergence names its own cause -------------------------------------------
@pytest.mark.parametrize("sensor, expected", [
    ({"noise_std": 1e200}, "realism.sensor.noise_std: expected a number in [0, 1000], got 1e+200"),
    ({"quantization": 1e200}, "realism.sensor.quantization: expected a number in [0, 1000], got 1e+200"),
    ({"quantization": 1e-320}, "realism.sensor.quantization: expected 0 (none) or a resolution of at least 1e-09 °C, "
                               "got 1e-320"),
    ({"delay": 1_000_000_000}, "realism.sensor.delay: expected an integer in [0, 100000], got 1000000000"),
])
@pytest.mark.parametrize("command", [["simulate"], ["run"], ["montecarlo", "--samples", "2"]])
def test_sensor_settings_beyond_their_range_are_one_line_in_every_command(tmp_path, capsys, monkeypatch, sensor,
                                                                          expected, command):
    path = experiment_file(tmp_path, PID, realism={"sensor": sensor})
    err = one_line_error([command[0], path, *command[1:]], capsys, monkeypatch)
    assert err.endswith(f"{path}: {expected}"), err


def test_sensor_settings_live_and_the_noise_floor_cannot_overflow():
    from reactor_control.loop.interface import parameter
    from reactor_sim.plant.realism import Realism, setting_error

    assert parameter("plant", "noise_std").problem(1e308) == "noise_std: 1e+308 out of range [0.0, 1000.0]"
    assert parameter("plant", "delay").problem(10 ** 9) == "delay: 1000000000 out of range [0, 100000]"
    assert setting_error("quantization", 1e-320) == "expected 0 (none) or a resolution of at least 1e-09 °C, got 1e-320"
    assert setting_error("quantization", 0.0) == setting_error("quantization", 1e-9) == ""
    assert Realism(noise_std=1e200).band_floor == 2e200 and Realism(quantization=1e300).band_floor > 0


@pytest.mark.parametrize("disturbance, cause", [
    (1.7e308, "the step from T = 25 °C with u = 1, d = 1.7e+308 °C/s gave a non-finite state: dx/dt beyond the "
              "float range"),
    (-10.0, "the step from T = 0.08312 °C gave a non-finite state: it reached T = -0.02174 °C, where the celsius "
            "Arrhenius law exp(-E/(R·T)) overflows (T in -7.083…0 °C)"),
])
def test_a_divergence_is_blamed_on_the_arrhenius_band_only_when_the_step_reaches_it(tmp_path, capsys, disturbance,
                                                                                    cause):
    import json

    path = experiment_file(tmp_path, PID, disturbance={"profile": "constant", "value": disturbance})
    code = cli.main(["simulate", path, "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 1 and report["diverged"]["cause"] == cause


# --- 3: an NMPC whose path limit the batch starts beyond ---------------------------------------------------------
@pytest.mark.parametrize("command", ["run", "simulate"])
@pytest.mark.parametrize("t_max", [20.0, 25.0])
def test_nmpc_t_max_not_above_the_initial_temperature_is_refused(tmp_path, capsys, monkeypatch, command, t_max):
    path = experiment_file(tmp_path, NMPC, nmpc={"t_max": t_max})
    assert one_line_error([command, path], capsys, monkeypatch).endswith(
        f"{path}: nmpc.t_max: expected a limit above the initial temperature T(0) = 25 °C (below it every solve is "
        f"infeasible), got {t_max}")


# --- 1: simulate runs the loop the file describes ------------------------------------------------------------------
def simulate_json(argv, capsys) -> tuple[int, dict]:
    import json

    code = cli.main(["simulate", *map(str, argv), "--json"])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("base, loop", [(CASCADE, "cascade"), (NMPC, "nmpc")])
def test_simulate_runs_the_cascade_or_the_nmpc_of_the_file(tmp_path, capsys, base, loop):
    from reactor_control.loop.cascade_simulation import run_cascade
    from reactor_control.loop.experiment import evaluate, load_experiment
    from reactor_control.loop.nmpc_simulation import run_nmpc
    from reactor_control.loop.simulate import run_experiment

    path = experiment_file(tmp_path, base, duration=600.0)
    experiment = load_experiment(path)
    code, report = simulate_json([path], capsys)
    expected = run_cascade(experiment) if loop == "cascade" else run_nmpc(experiment)[0]
    figures = evaluate(experiment, expected.t, expected.ys, expected.y, expected.u, expected.x[:, :2])
    plain = run_experiment(experiment)
    plain_figures = evaluate(experiment, plain.t, plain.ys, plain.y, plain.u, plain.x[:, :2])
    assert code == 0 and report["complete"] and report["faults"] == []
    assert report["controller"] == ("cascade/tdof_npid" if loop == "cascade" else "nmpc")
    assert report["metrics"]["IAE"] == figures["IAE"] and report["metrics"]["C_B_final"] == figures["C_B_final"]
    assert abs(report["metrics"]["IAE"] - plain_figures["IAE"]) > 1.0     # not the plain loop's figure


def test_simulate_of_an_nmpc_whose_solves_fail_names_the_fallbacks_and_exits_5(tmp_path, capsys):
    path = experiment_file(tmp_path, NMPC, duration=120.0, nmpc={"max_iterations": 1})
    code, report = simulate_json([path], capsys)
    assert code == 5 and not report["complete"]
    assert report["faults"] == ["the NMPC fell back 2 time(s) (a solve failed: the last plan's move or safe_u "
                                "applied): not the NMPC's optimum"]


# --- 18: every problem size bounded -------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["run", "simulate"])
def test_an_nmpc_period_of_h_is_refused_before_the_problem_is_built(tmp_path, capsys, monkeypatch, command):
    path = experiment_file(tmp_path, NMPC, nmpc={"period": 0.05})
    assert one_line_error([command, path], capsys, monkeypatch).endswith(
        f"{path}: nmpc.period: expected at least batch_end / 1000 = 3.6 s (at most 1000 moves up to the batch end), "
        f"got 0.05")


@pytest.mark.parametrize("intervals", [0, 1001, 1_000_000])
def test_optimize_intervals_are_bounded(capsys, monkeypatch, intervals):
    assert one_line_error(["optimize", JACKET, "--intervals", intervals], capsys, monkeypatch) == (
        f"reactor-sim optimize: error: --intervals {intervals}: expected an integer in [1, 1000]")


# --- 14: output paths checked before any work, written all or nothing; a directory is no experiment ---------------
@pytest.mark.parametrize("command", ["simulate", "run", "optimize", "montecarlo"])
def test_a_directory_as_the_experiment_is_one_line(tmp_path, capsys, monkeypatch, command):
    assert one_line_error([command, tmp_path], capsys, monkeypatch).endswith(
        f"{tmp_path}: the experiment file is a directory, not a regular file")


@pytest.mark.parametrize("argv, expected", [
    (["montecarlo", "{pid}", "--samples", "2", "--runs", "{dir}"], "--runs {dir}: is a directory; give a file name"),
    (["montecarlo", "{pid}", "--samples", "2", "--plot-dir", "{dir}/none"], "--plot-dir {dir}/none: no such "
                                                                            "directory"),
    (["optimize", JACKET, "--experiment-out", "{dir}"], "--experiment-out {dir}: is a directory; give a file name"),
    (["optimize", JACKET, "--plot", "{dir}"], "--plot {dir}: is a directory; give a file name ending in .png"),
    (["optimize", JACKET, "--plot", "name"], "--plot name: expected a file name ending in one of .png, .pdf, .svg, "
                                             ".jpg, .jpeg, .eps, .ps, .tif, .tiff, .webp"),
    (["simulate", "{pid}", "--csv", "{dir}"], "--csv {dir}: is a directory; give a file name"),
])
def test_bad_output_paths_are_refused_before_any_work(tmp_path, capsys, monkeypatch, argv, expected):
    """{dir} is a directory named runs.csv (the issue's `--runs DIR.csv`)."""
    directory = tmp_path / "runs.csv"
    directory.mkdir()
    names = {"{pid}": str(CONFIG / "pid_setpoint.yaml"), "{dir}": str(directory)}
    for key, value in names.items():
        argv = [str(a).replace(key, value) for a in argv]
        expected = expected.replace(key, value)
    err = one_line_error(argv, capsys, monkeypatch)
    assert err == f"reactor-sim {argv[0]}: error: {expected}"
    assert not list(tmp_path.glob("*.png")) and not list(directory.iterdir())


def test_an_output_in_a_read_only_directory_is_refused_before_the_run(tmp_path):
    """A read-only bind mount in a mount namespace of the test's own (the check is the kernel's: access(2))."""
    import shutil
    import sys

    if not shutil.which("unshare"):
        pytest.skip("unshare(1) missing")
    script = (f"mount --bind -o ro {tmp_path} {tmp_path} && exec {sys.executable} -m reactor_sim.tools.cli simulate "
              f"{CONFIG / 'pid_setpoint.yaml'} --csv {tmp_path / 'x.csv'}")
    done = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == "", done
    assert done.stderr == (f"reactor-sim simulate: error: --csv {tmp_path / 'x.csv'}: cannot write in {tmp_path} "
                           f"(read-only or no permission)\n")


def test_a_full_disk_while_writing_leaves_the_old_file_and_is_one_line(tmp_path, capsys, monkeypatch):
    import errno

    from reactor_sim.tools.commands import simulate

    target = tmp_path / "run.csv"
    target.write_text("the previous run\n")

    def full_disk(path, result):
        with open(path, "w") as handle:
            handle.write("t,C_A\n")
            handle.flush()
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(simulate, "write_csv", full_disk)
    assert cli.main(["simulate", str(CONFIG / "pid_setpoint.yaml"), "--csv", str(target)]) == 2
    out, err = capsys.readouterr()
    assert err.splitlines()[-1] == (f"reactor-sim simulate: error: --csv {target}: cannot write (No space left on "
                                    f"device); nothing written")
    assert target.read_text() == "the previous run\n" and sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


def test_outputs_are_written_whole_with_the_usual_mode(tmp_path, capsys):
    import os
    import stat

    csv_path, plot_path = tmp_path / "run.csv", tmp_path / "run.png"
    assert cli.main(["simulate", str(CONFIG / "pid_setpoint.yaml"), "--csv", str(csv_path), "--plot",
                     str(plot_path)]) == 0
    assert len(csv_path.read_text().splitlines()) == 4002 and plot_path.read_bytes()[:4] == b"\x89PNG"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(csv_path.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.png"]


# --- 7: optimize's figures are the optimum's and the plant's -----------------------------------------------------
def optimize_json(argv, capsys) -> tuple[int, dict, str]:
    import json

    code = cli.main(["optimize", *map(str, argv), "--json"])
    out, err = capsys.readouterr()
    return code, json.loads(out), err


def test_optimize_with_the_celsius_law_moves_from_its_guess_to_the_optimum(capsys):
    """
    The celsius law's rates are tiny (C_B ~ 1e-11 at the guess T = 74.85 °C): unscaled, IPOPT returned the guess.

    The optimum heats as far as allowed: T = t_max, u = 1.
    """
    code, report, _ = optimize_json(["config/exponential_trajectory_celsius.yaml", "--intervals", "40"], capsys)
    free, jacket = report["results"]
    assert code == 0
    assert free["max_T"] == pytest.approx(124.85, abs=1e-3) and free["C_B_final"] > 5e-6      # was 1.0e-11
    assert jacket["C_B_final"] > 3e-8 and jacket["C_B_final_plant_rk4"] == pytest.approx(jacket["C_B_final"],
                                                                                         rel=2e-2)  # was 1.2e-12


def test_optimize_prints_the_plants_max_temperature_and_warns_when_it_exceeds_the_limit(capsys):
    from reactor_control.loop.experiment import load_experiment
    from reactor_sim.plant.optimal_control import optimal_jacket, simulate_input

    code, report, err = optimize_json([JACKET, "--intervals", "120", "--jacket-t-max", "90"], capsys)
    jacket = report["results"][1]
    experiment = load_experiment(JACKET)
    operation = optimal_jacket(experiment.reactor, experiment.duration, experiment.initial_state, 120, 90.0)
    peak = simulate_input(experiment.reactor, experiment.initial_state, operation.t, operation.control,
                          experiment.h)[:, 2].max()
    assert code == 0 and jacket["max_T"] <= 90.0 + 1e-6 and jacket["max_T_plant_rk4"] == peak > 90.0
    assert report["warnings"] == [f"the plant's RK4 under the optimal u reaches T = {peak:.6g} °C, above "
                                  f"--jacket-t-max 90 °C by {peak - 90:.3g} °C (the limit holds at the 120 intervals' "
                                  f"collocation points; more --intervals or a lower limit keep it)"]
    assert err == f"reactor-sim optimize: warning: {report['warnings'][0]}\n"


# --- 10: a bad value cannot poison the law's state -------------------------------------------------------------
@pytest.mark.parametrize("name", ["pid_setpoint", "npid_setpoint", "tdof_npid_setpoint"])
@pytest.mark.parametrize("bad", [[(50.0, float("inf"))], [(50.0, float("nan"))], [(50.0, 1e308), (50.0, -1e308)],
                                 [(float("inf"), 30.0)], [(1e308, 30.0), (-1e308, 30.0)], [(50.0, 1.0000001e7)]])
def test_bad_samples_leave_the_law_as_if_they_never_came(name, bad):
    """
    One update(50, inf) left u NaN for ever, a ±1e308 pair stuck u at 1.

    Now each such sample answers the previous u and the state stays, so the following samples equal a run without them,
    bit for bit.
    """
    from reactor_control.laws.controllers import Controller
    from reactor_control.loop.experiment import load_experiment

    experiment = load_experiment(CONFIG / f"{name}.yaml")
    clean, poisoned = (Controller(experiment.controller_type, experiment.gains, experiment.h,
                                  derivative_filter=experiment.derivative_filter,
                                  anti_windup=experiment.anti_windup) for _ in range(2))
    readings = [(50.0, 25.0 + 0.3 * k) for k in range(40)]
    for controller in (clean, poisoned):
        controller.reset(50.0, 25.0)
    before = [clean.update(*r) for r in readings[:20]]
    assert [poisoned.update(*r) for r in readings[:20]] == before
    held = [poisoned.update(*sample) for sample in bad]
    assert all(out.u == before[-1].u and out.u_raw == before[-1].u_raw and out.integral == before[-1].integral
               for out in held)
    assert [poisoned.update(*r) for r in readings[20:]] == [clean.update(*r) for r in readings[20:]]


def test_the_offline_loop_holds_the_law_over_a_schedule_to_1e308(tmp_path):
    from reactor_control.loop.experiment import load_experiment
    from reactor_control.loop.simulate import run_experiment

    data = dict(PID, duration=60.0, setpoint={"profile": "schedule", "initial": 50.0,
                                              "steps": [[20.0, 1e308], [20.05, 50.0]]})
    path = experiment_file(tmp_path, data)
    spiked = run_experiment(load_experiment(path))
    k = int(round(20.0 / 0.05))
    assert spiked.u[k] == spiked.u[k - 1]
    assert np.all(np.isfinite(spiked.u)) and np.all((0 <= spiked.u) & (spiked.u <= 1))
    assert not bool(spiked.diverged) and np.all(np.isfinite(spiked.x))


# --- 4: a profile's table is bounded ------------------------------------------------------------------------------
def test_a_table_or_schedule_beyond_10000_pairs_is_refused_in_one_line():
    from reactor_sim.plant.profiles import SETPOINT_PROFILES, ProfileError, profile_from_spec

    pairs = [[float(k), 25.0] for k in range(10_001)]
    for profile, key in (("table", "points"), ("schedule", "steps")):
        with pytest.raises(ProfileError) as refused:
            profile_from_spec({"profile": profile, key: pairs}, SETPOINT_PROFILES, "setpoint")
        assert str(refused.value) == f"setpoint.{key}: expected at most 10000 [time, value] pairs, got 10001"
    table = profile_from_spec({"profile": "table", "points": pairs[:10_000]}, SETPOINT_PROFILES, "setpoint")
    assert table(np.array([0.5, 9998.5, 1e9])).tolist() == [25.0, 25.0, 25.0]


# --- 9: a mode the graph has not ---------------------------------------------------------------------------------
def test_an_unknown_mode_is_refused_where_the_runner_and_the_launch_file_build_the_nodes_parameters():
    """`ros2 launch reactor_sim experiment.launch.py mode:=fast` ran real time (launch/experiment.launch.py)."""
    from reactor_control.loop.experiment import load_experiment
    from reactor_sim.tools.node_arguments import node_parameters

    experiment = load_experiment(CONFIG / "pid_setpoint.yaml")
    with pytest.raises(ValueError) as refused:
        node_parameters(experiment, "fast")
    assert str(refused.value) == "mode 'fast': expected one of ['lockstep', 'realtime']"
    assert node_parameters(experiment, "realtime")["plant"]["lockstep"] is False
    assert node_parameters(experiment, "lockstep")["plant"]["lockstep"] is True
