"""
`reactor-sim lab-tune EXPERIMENT.yaml relay|pso`: tuning on the Temperature Control Lab's emulator.

The experiment names the lab (its `tclab:` section) and the loop; `relay` runs the relay test on the lockstep
emulator at the experiment's final setpoint (Ku, Pu) and gives PID gains by a Tyreus-Luyben rule; `pso`
minimises the experiment's IAE over [kp, ki, kd] (reactor_control.tuning.lab). Both print the gains' step
figures on the emulator (overshoot, settling within ±band of the final setpoint) and can write a controller
params file. On the hardware the relay test runs on the live loop (the relay_autotuner node in the controller's
place, README "A real plant"); PSO needs a model: the emulator, or (`--fit RUN.csv`) a two-lag model fitted to a
run recorded on the board (reactor_control.tuning.lab.fit_lag_model).
"""
from __future__ import annotations

import csv
import json
import sys

import numpy as np

from reactor_control.laws.controllers import Gains
from reactor_control.tuning.lab import closed_loop, fit_lag_model, pso_tune, relay_test
from reactor_control.tuning.pso import PSOSettings
from reactor_control.laws.relay import TYREUS_LUYBEN_RULES, RelayError, rule_description, tyreus_luyben
from reactor_sim.tools.params_file import check_params_path, write_params
from reactor_sim.plant import metrics
from reactor_control.loop.experiment import load_experiment
from reactor_sim.plant.tclab_plant import LabSettings
from reactor_sim.errors import UserError
from reactor_sim.tools.progress import Progress

#: the PSO box of [kp, ki, kd] (u per °C, per °C·s, per °C/s): around the relay-tuned gains, a decade each way
PSO_LOWER = (0.01, 1e-4, 0.0)
PSO_UPPER = (1.0, 0.02, 10.0)


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file with a tclab section (config/tclab_step.yaml)")
    parser.add_argument("method", choices=("relay", "pso"), help="relay test + Tyreus-Luyben, or PSO on the IAE")
    parser.add_argument("--bias", type=float, default=0.3, help="relay: heater 1 bias u_b (default 0.3)")
    parser.add_argument("--amplitude", type=float, default=0.3, help="relay: amplitude d (default 0.3)")
    parser.add_argument("--hysteresis", type=float, default=0.3,
                        help="relay: hysteresis, degC (default 0.3, about one quantum of the lab's reading)")
    parser.add_argument("--duration", type=float, default=3600.0, help="relay: test length, lab-s (default 3600)")
    parser.add_argument("--rule", choices=sorted(TYREUS_LUYBEN_RULES), default="thesis",
                        help="Tyreus-Luyben rule (default thesis: Ku/3.2, 2.2 Pu, Pu/6.3)")
    parser.add_argument("--swarm", type=int, default=20, help="pso: swarm size (default 20)")
    parser.add_argument("--iterations", type=int, default=15, help="pso: iterations (default 15)")
    parser.add_argument("--seed", type=int, default=0, help="pso: seed of the swarm (default 0)")
    parser.add_argument("--fit", metavar="RUN.csv", help="pso: tune on a model fitted to a recorded run (the CSV of "
                        "`reactor-sim run ... --csv`, e.g. on the board) instead of the emulator")
    parser.add_argument("--params-out", metavar="FILE.yaml", help="write a ROS params file for the controller node")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def recorded_run(path: str):
    """(t, u, T) of a `reactor-sim run --csv` file."""
    try:
        with open(path, newline="") as handle:
            rows = list(csv.DictReader(handle))
        return tuple(np.array([float(row[key]) for row in rows]) for key in ("t", "u", "T"))
    except (OSError, KeyError, ValueError, TypeError) as error:
        raise UserError(f"--fit {path}: not the CSV of a run (columns t, u, T): {error}") from None


def step_figures(experiment, lab: LabSettings, gains: Gains, model=None) -> dict:
    """
    Overshoot above the final setpoint (°C) and the settling time within ±band·|final| (s).

    On the emulator (or the fitted model).
    """
    run = closed_loop(experiment, lab, gains, model=model)
    final = float(run.ys[-1])
    width = experiment.band * abs(final)
    outside = np.flatnonzero(np.abs(run.y - final) > width)
    settled = None if outside.size and outside[-1] == len(run.t) - 1 else \
        float(run.t[outside[-1] + 1]) if outside.size else 0.0
    return {"overshoot": float(np.max(run.y) - final), "settling_time": settled, "band": width,
            "iae": float(metrics.iae(run.t, run.ys, run.y))}


def main(args) -> int:
    if args.params_out:
        check_params_path(args.params_out)
    experiment = load_experiment(args.experiment)
    if experiment.tclab is None:
        raise UserError(f"{args.experiment}: no tclab section: lab-tune tunes on the Temperature Control Lab")
    lab = LabSettings(**dict(vars(experiment.tclab), hardware=False, speedup=1.0))
    model = None
    if args.fit:
        if args.method != "pso":
            raise UserError("--fit: only for pso (the relay test runs on the emulator or, live, on the board)")
        try:
            model, rms = fit_lag_model(*recorded_run(args.fit))
        except ValueError as error:
            raise UserError(f"--fit {args.fit}: {error}") from None
    elif experiment.tclab.hardware:
        print("reactor-sim lab-tune: note: the experiment names the hardware; tuning runs on the emulator "
              "(the relay test on the board: the relay_autotuner node, README \"A real plant\")", file=sys.stderr)
    if args.method == "relay":
        setpoint = float(experiment.setpoint(experiment.duration))
        try:
            result = relay_test(lab, setpoint, args.amplitude, args.hysteresis, args.bias, experiment.h,
                                args.duration)
        except RelayError as error:
            raise UserError(str(error)) from None
        gains = Gains(**dict(experiment.gains.as_dict(), **tyreus_luyben(result.ku, result.pu, args.rule)))
        report = {"method": "relay", "setpoint": setpoint, "ku": result.ku, "pu": result.pu,
                  "output_amplitude": result.output_amplitude, "cycles": result.cycles, "rule": args.rule,
                  "rule_formula": rule_description(args.rule)}
        header = (f"PID gains from a relay test on the TCLab emulator at {setpoint:g} degC (u_b = {args.bias}, "
                  f"d = {args.amplitude}, hysteresis {args.hysteresis} degC: Ku = {result.ku:.5g}, Pu = "
                  f"{result.pu:.5g} s) and the Tyreus-Luyben rule '{args.rule}': {rule_description(args.rule)}")
    else:
        with Progress("lab-tune pso", args.iterations, "iterations") as iterations:
            gains, cost = pso_tune(experiment, lab, PSO_LOWER, PSO_UPPER,
                                   PSOSettings(swarm_size=args.swarm, iterations=args.iterations), seed=args.seed,
                                   progress=lambda iteration, cost, position: iterations.update(iteration),
                                   model=model)
        report = {"method": "pso", "iae": cost, "swarm": args.swarm, "iterations": args.iterations,
                  "bounds": {"lower": PSO_LOWER, "upper": PSO_UPPER}, "plant": "emulator" if model is None else
                  {"fitted_to": args.fit, **vars(model), "rms_residual": rms}}
        on = "the TCLab emulator" if model is None else f"a model fitted to {args.fit}"
        header = (f"PID gains by PSO on {on}: IAE {cost:.5g} degC·s of {args.experiment} "
                  f"(swarm {args.swarm}, {args.iterations} iterations, seed {args.seed})")
    report["gains"] = {name: getattr(gains, name) for name in ("kp", "ki", "kd")}
    report["step"] = step_figures(experiment, lab, gains, model)
    if args.params_out:
        write_params(args.params_out, experiment.controller_type, gains.as_dict(), header)
        report["params_file"] = args.params_out
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    if args.method == "relay":
        print(f"relay test at {report['setpoint']:g} degC: Ku = {report['ku']:.5g}, Pu = {report['pu']:.5g} s "
              f"({report['cycles']} cycles, a = {report['output_amplitude']:.4g} degC); rule '{args.rule}'")
    elif model is not None:
        print(f"fitted to {args.fit}: K = {model.gain:.4g} degC, tau_h = {model.tau_heater:.4g} s, tau_s = "
              f"{model.tau_sensor:.4g} s, T_a = {model.ambient:.4g} degC (RMS residual {rms:.3g} degC)")
        print(f"PSO on the fitted model: IAE {report['iae']:.5g} degC·s")
    else:
        print(f"PSO: IAE {report['iae']:.5g} degC·s")
    print("  " + "  ".join(f"{k} = {v:.5g}" for k, v in report["gains"].items()))
    step = report["step"]
    settled = ("not settled" if step["settling_time"] is None
               else f"settles (±{step['band']:.3g} degC) at {step['settling_time']:g} s")
    plant = "the emulator" if model is None else "the fitted model"
    print(f"step of {args.experiment} on {plant}: overshoot {step['overshoot']:.3f} degC, {settled}, "
          f"IAE {step['iae']:.5g} degC·s")
    if args.params_out:
        print(f"written: {args.params_out}")
    return 0
