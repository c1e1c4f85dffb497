"""
`reactor-sim tune`: PSO tuning of NPID / TDOF-NPID on the model (thesis 4.4, Table 5.2).

The swarm is simulated as one batch per iteration and experiment with the core's Controller. Progress:
one line per iteration on stderr. Result: the gains, their metrics on both thesis experiments beside the
thesis' rows and the bang-bang bound, a ROS params file for the controller node (``--params-out``), and
optionally the gains set on a running controller node (``--apply NODE``, through rcl_interfaces
SetParametersAtomically: all of them or none).

Robust tuning (``--scenarios N``): the cost is a risk measure (``--risk`` mean | p95 | cvar) of J over N sampled
plants with the experiments' realism (noise, valve, model uncertainty; default experiments
config/realistic_tdof_npid_{setpoint,disturbance}.yaml), with the valve travel in J and the measurement filter
tf tuned with the gains (and with ``--gap-path`` the law's gap path, with ``--trip`` its trip), reversals held to
``--reversal-limit`` per 200 s at p50 (reactor_control.tuning.robust); the swarm's simulations run as tasks on an
engine (in process by default, ``--workers N`` or ``--scheduler`` for a Dask cluster). The swarm tunes on the plants of
``--scenario-seed`` (default: the files' realism.seed + 1) and the result is judged on ``--holdout-samples``
plants of ``--holdout-seed`` (default: the files' realism.seed, what `reactor-sim montecarlo` studies): p50 and
p95 with their bootstrap standard errors, the tuned gains beside the files' own. The two seeds must differ (exit
2): figures on the plants a swarm was tuned on say how well it fitted them, not how it does on a plant.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from reactor_control.laws.controllers import Gains
from reactor_control.tuning.objective import (CHATTER_LIMIT, DEFAULT_SIGMA_BOUNDS, TUNED_PARAMETERS, Objective,
                                              Penalties, assess, bang_bang_bound, default_bounds)
from reactor_control.tuning.pso import PSOSettings, minimize
from reactor_sim.tools.params_file import PARAMETER_ORDER, check_params_path, write_params
from reactor_control.tuning.robust import (DEFAULT_FILTER_BOUNDS, DEFAULT_GAP_BOUNDS as GAP_BOUNDS,
                                           DEFAULT_TRIP_BOUNDS as TRIP_BOUNDS, RISKS, ScenarioObjective)
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment
from reactor_sim.tools import arguments, dask_engine
from reactor_sim.errors import UserError, one_line
from reactor_sim.tools.progress import Progress
from reactor_sim.tools.study import initial_temperature_error, run_study, temperature_limit_of
from reactor_sim.tools.report import format_value, plot_runs
from reactor_sim.tools.thesis import (CONTROLLER_LABELS, CONTROLLERS, TESTS, config_dir, thesis_experiment_path,
                                      thesis_experiment_paths)


def realistic_experiment_paths(controller_type: str) -> list[Path]:
    """config/realistic_<controller>_<test>.yaml: the thesis tests with noise, valve lag and model uncertainty."""
    return [config_dir() / f"realistic_{controller_type}_{test}.yaml" for test in TESTS]


#: The defaults are the settings that beat the thesis' gains on both of its tests (README, "Tuning"): σ tuned
#: (a linear integral winds up at full heat), Ki up to 20 (Table 5.2's Ki <= 2 cannot reach the thesis'
#: disturbance IAE: IAE >= 0.246/Ki), seed 1 (the shipped tuned_tdof_npid files). `--table-5-2` is the
#: thesis' own setup: Table 5.2's bounds and a linear integral (σ = inf, not tuned).
DEFAULT_UPPER = {"npid": (5.0, 20.0, 2.0), "tdof_npid": (5.0, 20.0, 2.0, 1.0, 1.0)}
DEFAULT_SEED = 1


def add_arguments(parser) -> None:
    parser.add_argument("--controller", choices=sorted(TUNED_PARAMETERS), default="tdof_npid",
                        help="controller to tune (default: tdof_npid)")
    parser.add_argument("--experiments", nargs="+", metavar="FILE.yaml",
                        help="experiment files to tune on, all at once (default: the thesis' setpoint and "
                             "disturbance tests of the controller)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help=f"random seed of the swarm (default {DEFAULT_SEED})")
    parser.add_argument("--table-5-2", action="store_true",
                        help="the thesis' setup: Table 5.2 bounds (3 3 3 for NPID, 5 2 2 1 1 for TDOF-NPID) and a "
                             "linear integral (σ = inf, not tuned), instead of the defaults that beat the thesis")
    parser.add_argument("--swarm", type=int, default=40, help="swarm size (default 40, Table 5.2)")
    parser.add_argument("--iterations", type=int, default=30, help="swarm evaluations (default 30, Table 5.2)")
    parser.add_argument("--w", type=float, default=0.0, help="IAEU weight w of eq. 4.18 (default 0: IAE)")
    parser.add_argument("--overshoot-limit", type=float, metavar="PERCENT",
                        help="penalise setpoint overshoot above this many %%")
    parser.add_argument("--overshoot-weight", type=float, default=1.0,
                        help="cost per %% of overshoot above the limit (default 1)")
    parser.add_argument("--effort-weight", type=float,
                        help="cost per unit of actuator travel Σ|Δu| (default 0; 0.01 with --scenarios)")
    parser.add_argument("--chatter-weight", type=float, default=0.0,
                        help="cost per reversal of significant Δu, the chatter measure (default 0)")
    parser.add_argument("--tune-sigma", action="store_true",
                        help="tune σ of the nonlinear integral too (the default, unless --sigma or --table-5-2)")
    parser.add_argument("--sigma", type=float,
                        help="keep σ fixed at this value instead of tuning it (inf: linear integral)")
    parser.add_argument("--sigma-bounds", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        default=DEFAULT_SIGMA_BOUNDS, help=f"search range of σ (default {DEFAULT_SIGMA_BOUNDS})")
    parser.add_argument("--lower", type=float, nargs="+", help="lower bounds of kp ki kd [alpha beta] "
                        "(default Table 5.2: zeros)")
    parser.add_argument("--upper", type=float, nargs="+", help="upper bounds of kp ki kd [alpha beta] "
                        "(default 5 20 2 for NPID, 5 20 2 1 1 for TDOF-NPID; Table 5.2's with --table-5-2)")
    parser.add_argument("--params-out", metavar="FILE.yaml", help="write a ROS params file for the controller node")
    parser.add_argument("--apply", metavar="NODE", help="set the gains on this running controller node "
                        "(fully qualified name, e.g. /tdof_npid_setpoint/controller)")
    parser.add_argument("--apply-timeout", type=float, default=10.0, metavar="S",
                        help="seconds to wait for the node's parameter service (default 10)")
    parser.add_argument("--plot-dir", metavar="DIR", help="write tuned_setpoint.png and tuned_disturbance.png: "
                        "y and u of the thesis' three controllers and the tuned one")
    parser.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    robust = parser.add_argument_group("robust tuning over sampled plants (realism section of the experiments)")
    robust.add_argument("--scenarios", type=int, metavar="N", help="tune on N sampled plants with noise")
    robust.add_argument("--risk", choices=RISKS, default="cvar",
                        help="risk measure of J over the plants (default cvar: mean of the worst 10 %%)")
    robust.add_argument("--scenario-seed", type=int, metavar="S",
                        help="seed of the plants tuned on (default: the experiments' realism.seed + 1)")
    robust.add_argument("--peak-weight", type=float, default=0.0,
                        help="weight of Mp / M_peak relative to the file's controller on the same plant (default 0)")
    robust.add_argument("--no-filter", action="store_true", help="do not tune the measurement filter tf")
    robust.add_argument("--filter-bounds", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        default=DEFAULT_FILTER_BOUNDS, help=f"search range of tf, s (default {DEFAULT_FILTER_BOUNDS})")
    robust.add_argument("--gap-path", action="store_true",
                        help="tune the law's gap path too (derivative filter N, gap, gap filter, Kg, Kgi)")
    robust.add_argument("--trip", action="store_true",
                        help="tune the law's trip too (level, filter, integral rate, exit level): the valve "
                             "shut while the lightly filtered reading is above the setpoint by more than the level")
    robust.add_argument("--reversal-limit", type=float, default=CHATTER_LIMIT, metavar="N",
                        help=f"reversals of u per 200 s allowed at p50 in each test "
                             f"(default {CHATTER_LIMIT}; inf: none)")
    robust.add_argument("--holdout-seed", type=int, metavar="S",
                        help="seed of the held-out plants the result is judged on (default: the files' realism.seed; "
                             "must differ from the tuning seed)")
    robust.add_argument("--holdout-samples", type=int, default=1000, metavar="N",
                        help="held-out plants per test (default 1000; 0: no held-out evaluation)")
    dask_engine.add_arguments(robust)


def resolve_defaults(args) -> None:
    """σ tuned unless --sigma or --table-5-2 fixes it; the linear integral with --table-5-2."""
    if args.tune_sigma and (args.sigma is not None or args.table_5_2):
        raise UserError("--tune-sigma: cannot be combined with --sigma or --table-5-2 (they fix σ)")
    if args.table_5_2 and args.sigma is not None and args.sigma != float("inf"):
        raise UserError("--table-5-2 uses a linear integral (σ = inf); drop --sigma")
    args.tune_sigma = args.sigma is None and not args.table_5_2
    if args.sigma is None:
        args.sigma = float("inf")


def _bounds(args):
    lower, upper = default_bounds(args.controller, args.tune_sigma, tuple(args.sigma_bounds))
    count = len(TUNED_PARAMETERS[args.controller])
    if not args.table_5_2:
        upper[:count] = DEFAULT_UPPER[args.controller]
    names = " ".join(TUNED_PARAMETERS[args.controller])
    for given, target, which in ((args.lower, lower, "lower"), (args.upper, upper, "upper")):
        if given is not None:
            if len(given) != count:
                raise UserError(f"--{which} needs {count} values ({names}), got {len(given)}")
            target[:count] = given
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise UserError(f"bounds must be finite with lower < upper, got {lower.tolist()} and {upper.tolist()}")
    if np.any(lower < 0):
        raise UserError(f"gains cannot be negative: lower bounds {lower.tolist()}")
    if args.tune_sigma and lower[-1] <= 0:
        raise UserError(f"σ must stay > 0: --sigma-bounds {args.sigma_bounds}")
    if args.controller == "tdof_npid" and np.any(upper[3:5] > 1.0):
        raise UserError(f"α and β are setpoint weights in [0, 1]: upper bounds {upper[3:5].tolist()}")
    return lower, upper


def tune(args, log=None) -> dict:
    """Run the PSO of ``args`` (the subcommand's options, after resolve_defaults); the report as a dict."""
    if args.scenarios is not None:
        if args.scenarios < 1:
            raise UserError(f"--scenarios must be >= 1, got {args.scenarios}")
        if args.scenario_seed is not None and not 0 <= args.scenario_seed < 2 ** 63:
            raise UserError(f"--scenario-seed must be in [0, 2**63), got {args.scenario_seed}")
        connection = dask_engine.connection_of(args)
        for path in args.experiments or realistic_experiment_paths(args.controller):
            experiment = load_experiment(path)
            error = initial_temperature_error(experiment, temperature_limit_of(experiment))
            if error:
                raise UserError(error)
        check_seeds(args)
        with dask_engine.engine(connection) as engine:
            report = _tune(args, log, mapper=lambda function, arguments: dask_engine.map_tasks(engine, function,
                                                                                               arguments))
            if args.holdout_samples:
                report["holdout"] = holdout_evaluation(engine, args, report)
            return report
    if args.scheduler or args.workers or args.tls_ca_file or args.tls_cert or args.tls_key:
        raise UserError("--scheduler, --workers and --tls-* are for robust tuning (--scenarios N)")
    return _tune(args, log)


def check_seeds(args) -> None:
    """
    Resolve the tuning and held-out seeds and refuse them equal, before any work.

    Defaults: the files' realism.seed + 1 and realism.seed.
    """
    for option, value in (("--scenario-seed", args.scenario_seed), ("--holdout-seed", args.holdout_seed)):
        if value is not None and value < 0:
            raise UserError(f"{option} must be >= 0, got {value}")
    if args.holdout_samples < 0:
        raise UserError(f"--holdout-samples must be >= 0, got {args.holdout_samples}")
    if not args.reversal_limit >= 0:
        raise UserError(f"--reversal-limit must be >= 0 (inf: none), got {args.reversal_limit}")
    paths = args.experiments or realistic_experiment_paths(args.controller)
    seed = load_experiment(paths[0]).realism.seed
    args.scenario_seed = seed + 1 if args.scenario_seed is None else args.scenario_seed
    args.holdout_seed = seed if args.holdout_seed is None else args.holdout_seed
    if args.holdout_seed == args.scenario_seed:
        raise UserError(f"--holdout-seed {args.holdout_seed} is the tuning seed (--scenario-seed "
                        f"{args.scenario_seed}): held-out figures need plants the swarm was not tuned on")


def holdout_evaluation(engine, args, report: dict) -> dict:
    """
    Return the tuned gains and each file's own on ``--holdout-samples`` plants of ``--holdout-seed``.

    Per test, every metric's percentile summary (p50, p95 and their bootstrap SE).
    """
    from reactor_control.loop.montecarlo import summarize

    evaluation = {}
    for path in report["experiments"]:
        experiment = load_experiment(path)
        experiment = experiment.with_changes(realism=replace(experiment.realism, seed=args.holdout_seed))
        limit = temperature_limit_of(experiment)
        entry = {}
        for label, controller_type, gains in (("file", experiment.controller_type, experiment.gains),
                                              ("tuned", report["controller_type"], Gains(**report["gains"]))):
            study = run_study(engine, experiment, gains, controller_type, args.holdout_samples, temperature_limit=limit)
            entry[label] = summarize(experiment, study)["metrics"]
        evaluation[experiment.name] = entry
    return {"seed": args.holdout_seed, "samples": args.holdout_samples, "tests": evaluation}


def _tune(args, log, mapper=None) -> dict:
    lower, upper = _bounds(args)
    settings = PSOSettings(swarm_size=args.swarm, iterations=args.iterations)
    robust = mapper is not None
    default_paths = realistic_experiment_paths if robust else thesis_experiment_paths
    paths = [Path(p) for p in (args.experiments or default_paths(args.controller))]
    experiments = [load_experiment(p) for p in paths]
    effort_weight = args.effort_weight if args.effort_weight is not None else (0.01 if robust else 0.0)
    if robust:
        if args.scenario_seed is not None:
            experiments = [e.with_changes(realism=replace(e.realism, seed=args.scenario_seed)) for e in experiments]
        objective = ScenarioObjective(experiments, args.controller, scenarios=args.scenarios, risk_measure=args.risk,
                                      effort_weight=effort_weight, tune_sigma=args.tune_sigma, sigma=args.sigma,
                                      tune_filter=not args.no_filter, mapper=mapper, peak_weight=args.peak_weight,
                                      tune_gap=args.gap_path, reversal_limit=args.reversal_limit,
                                      tune_trip=args.trip)
        if not args.no_filter:
            lower, upper = np.append(lower, args.filter_bounds[0]), np.append(upper, args.filter_bounds[1])
            if not (0.0 <= lower[-1] < upper[-1] and np.isfinite(upper[-1])):
                raise UserError(f"--filter-bounds must be finite with 0 <= LOW < HIGH, got {args.filter_bounds}")
        if args.gap_path:
            lower, upper = np.append(lower, GAP_BOUNDS[0]), np.append(upper, GAP_BOUNDS[1])
        if args.trip:
            lower, upper = np.append(lower, TRIP_BOUNDS[0]), np.append(upper, TRIP_BOUNDS[1])
    else:
        penalties = Penalties(overshoot_limit=args.overshoot_limit, overshoot_weight=args.overshoot_weight,
                              effort_weight=effort_weight, chatter_weight=args.chatter_weight)
        objective = Objective(experiments, args.controller, w=args.w, tune_sigma=args.tune_sigma, sigma=args.sigma,
                              penalties=penalties)
    started = time.perf_counter()
    iterations = Progress("tune", settings.iterations, "iterations", enabled=False)   # the lines' rate and ETA

    def progress(iteration, best_cost, best_position):
        iterations.update(iteration)
        if log:
            gains = " ".join(f"{n}={v:.4g}" for n, v in zip(objective.names, best_position))
            log(f"iteration {iteration:3d}/{settings.iterations}  best J = {best_cost:.6g}  {gains}  "
                f"{iterations.rate_and_eta()}")

    result = minimize(objective, lower, upper, settings, seed=args.seed, progress=progress)
    if not np.isfinite(result.best_cost):
        raise TuningFailed(f"no gain set of the {settings.swarm_size} × {settings.iterations} evaluated gave a finite "
                           f"cost (J = {result.best_cost}): every one diverged or never settled on some "
                           f"{'sampled plant' if robust else 'experiment'}; no gains are reported")
    gains = objective.gains_dict(result.best_position)
    return {"controller_type": args.controller, "gains": gains, "cost": result.best_cost,
            "cost_history": result.best_cost_history, "seed": args.seed, "swarm": args.swarm,
            "iterations": args.iterations, "w": args.w, "tuned": list(objective.names),
            "bounds": {"lower": lower.tolist(), "upper": upper.tolist()},
            "experiments": [str(p) for p in paths], "wall_time_s": time.perf_counter() - started,
            "evaluation": thesis_comparison(args.controller, gains)} | (
        {"scenarios": args.scenarios, "risk": args.risk, "effort_weight": effort_weight,
         "scenario_seed": experiments[0].realism.seed} if robust else {})


def thesis_comparison(controller_type: str, gains: dict) -> dict:
    """Return the gains' metrics on the thesis' two tests, the thesis' row and the bang-bang bound."""
    report = {}
    for path in thesis_experiment_paths(controller_type):
        experiment = load_experiment(path)
        entry = {"experiment": str(path), "ours": assess(experiment, Gains(**gains), controller_type),
                 "thesis": experiment.reference}
        if experiment.metric_kind == "setpoint":
            entry["bang_bang_bound"] = bang_bang_bound(experiment)
        report[experiment.metric_kind] = entry
    return report


def plot_comparison(directory, controller_type: str, gains: dict) -> list[str]:
    """Per thesis test, y and u of PID, NPID, TDOF-NPID (Table 5.3 gains) and the tuned controller."""
    written = []
    for test in TESTS:
        runs = []
        for controller in CONTROLLERS[::-1]:
            experiment = load_experiment(thesis_experiment_path(controller, test))
            result = run_experiment(experiment)
            runs.append((f"{CONTROLLER_LABELS[controller]} (thesis gains)", result.t, result.ys, result.y, result.u))
        experiment = load_experiment(thesis_experiment_path(controller_type, test))
        result = run_experiment(experiment, gains=Gains(**gains), controller_type=controller_type)
        runs.append((f"{CONTROLLER_LABELS[controller_type]} tuned", result.t, result.ys, result.y, result.u))
        path = Path(directory) / f"tuned_{test}.png"
        with arguments.written(path, "--plot-dir") as target:
            plot_runs(target, runs,
                      f"{test} test: thesis gains and PSO-tuned {CONTROLLER_LABELS[controller_type]}")
        written.append(str(path))
    return written


def format_report(report: dict) -> str:
    gains = report["gains"]
    lines = [f"tuned {report['controller_type']} (seed {report['seed']}, swarm {report['swarm']} × "
             f"{report['iterations']} iterations, J = {report['cost']:.6g}, {report['wall_time_s']:.1f} s):",
             "  " + "  ".join(f"{k} = {gains[k]:.6g}" for k in PARAMETER_ORDER[1:])]
    for test, spec in TESTS.items():
        keys = spec.metrics
        entry = report["evaluation"][test]
        ours, thesis = entry["ours"], entry["thesis"]
        lines.append(f"{test} test ({entry['experiment']}):")
        lines.append(f"  {'':<16}" + "".join(f"{k:>12}" for k in keys) + f"{'chatter':>10}")
        lines.append(f"  {'thesis':<16}" + "".join(f"{format_value(thesis.get(k)):>12}" for k in keys))
        lines.append(f"  {'tuned':<16}" + "".join(f"{format_value(ours[k]) if ours[k] is not None else 'undefined':>12}"
                                                  for k in keys) + f"{ours['chatter']:>10}")
        if "bang_bang_bound" in entry:
            bound = entry["bang_bang_bound"]
            lines.append(f"  {'bang-bang bound':<16}" + "".join(f"{format_value(bound[k]):>12}" for k in keys)
                         + f"    (tuned IAE {100.0 * (ours['IAE'] / bound['IAE'] - 1.0):+.2f} % of the bound)")
    lines.append(f"chatter: reversals of significant Δu (|Δu| > 0.001); no chattering means ≤ {CHATTER_LIMIT}")
    if "holdout" in report:
        holdout = report["holdout"]
        lines.append(f"held out: {holdout['samples']} plants of seed {holdout['seed']} per test (tuned on seed "
                     f"{report['scenario_seed']}), p50 / p95 ± bootstrap SE:")
        for name, entry in holdout["tests"].items():
            lines.append(f"  {name}:")
            for label, metrics in entry.items():
                cells = [f"{key} {_cell(v, 'p50')} / {_cell(v, 'p95')}" for key, v in metrics.items()]
                lines.append(f"    {'file gains' if label == 'file' else 'tuned':<11}" + "   ".join(cells))
    return "\n".join(lines)


def _cell(values: dict, q: str) -> str:
    """p50 or p95 with its standard error, 'undefined' where more than that share never settle."""
    value, error = values.get(q), values.get(f"{q}_se")
    if value is None:
        return "undefined"
    return f"{value:.4g}" + ("" if error is None else f" ± {error:.2g}")


def command_line(args, report: dict) -> str:
    """Return the `reactor-sim tune` command that reproduces this run (every option that shapes the result)."""
    words = ["reactor-sim", "tune", "--controller", args.controller, *(["--table-5-2"] if args.table_5_2 else []),
             "--seed", str(args.seed), "--swarm",
             str(args.swarm), "--iterations", str(args.iterations), "--w", f"{args.w:g}"]
    if args.experiments:
        words += ["--experiments", *args.experiments]
    count = len(TUNED_PARAMETERS[args.controller])
    words += ["--lower", *(f"{v:g}" for v in report["bounds"]["lower"][:count])]
    words += ["--upper", *(f"{v:g}" for v in report["bounds"]["upper"][:count])]
    if args.tune_sigma:
        words += ["--sigma-bounds", *(f"{v:g}" for v in args.sigma_bounds)]
    elif not args.table_5_2:
        words += ["--sigma", f"{args.sigma:g}"]
    if args.overshoot_limit is not None:
        words += ["--overshoot-limit", f"{args.overshoot_limit:g}", "--overshoot-weight", f"{args.overshoot_weight:g}"]
    for option, value in (("--effort-weight", args.effort_weight), ("--chatter-weight", args.chatter_weight)):
        if value:
            words += [option, f"{value:g}"]
    if args.scenarios is not None:
        words += ["--scenarios", str(args.scenarios), "--risk", args.risk, "--scenario-seed",
                  str(report["scenario_seed"]), "--peak-weight", f"{args.peak_weight:g}"]
        words += ["--no-filter"] if args.no_filter else ["--filter-bounds", *(f"{v:g}" for v in args.filter_bounds)]
        words += (["--gap-path"] if args.gap_path else []) + (["--trip"] if args.trip else []) \
            + ["--reversal-limit", f"{args.reversal_limit:g}", "--holdout-seed", str(args.holdout_seed)]
        if args.effort_weight is None:
            words += ["--effort-weight", f"{report['effort_weight']:g}"]
    return " ".join(words + ["--params-out", str(args.params_out)])


class TuningFailed(RuntimeError):
    """A tuning run that found nothing to report (one line, exit status 1)."""


def main(args) -> int:
    try:
        return _main(args)
    except (TuningFailed, dask_engine.EngineError) as error:
        print(f"reactor-sim tune: error: {one_line(error)}", file=sys.stderr)
        return 1


def _main(args) -> int:
    resolve_defaults(args)
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    if args.params_out:
        check_params_path(args.params_out)
    if args.apply:
        from reactor_sim.tools.apply import check_node_name
        check_node_name(args.apply)
    if args.plot_dir:
        arguments.output_directory(args.plot_dir, "--plot-dir")
    report = tune(args, log)
    if args.plot_dir:
        report["plots"] = plot_comparison(args.plot_dir, report["controller_type"], report["gains"])
    if args.params_out:
        command = command_line(args, report)
        write_params(args.params_out, report["controller_type"], report["gains"],
                     f"controller node parameters from PSO tuning (J = {report['cost']:.6g}, seed {args.seed})\n"
                     f"regenerate: {command}")
        report["params_file"] = args.params_out
    if args.apply:
        from reactor_sim.tools.apply import apply_gains
        report["applied"] = apply_gains(args.apply, report["controller_type"], report["gains"], args.apply_timeout)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
        for path in ([args.params_out] if args.params_out else []) + report.get("plots", []):
            print(f"written: {path}")
        if args.apply:
            print(f"applied to {args.apply}: {report['applied']}")
    return 0
