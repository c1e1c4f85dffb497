"""
`reactor-sim autotune`: offline relay test on the model → Ku, Pu → PID gains by a Tyreus-Luyben rule.

Prints Ku, Pu, the rule with its factor and the gains, and the gains' metrics on the thesis' PID tests;
``--params-out`` writes a controller-node params file. The relay test runs on the model (offline);
relay.py documents why Ku and Pu measure the relay settings on this delay-free plant.
"""
from __future__ import annotations

import json

from reactor_control.laws.controllers import Gains
from reactor_control.tuning.objective import assess
from reactor_control.laws.relay import TYREUS_LUYBEN_RULES, RelayError, rule_description, tyreus_luyben
from reactor_control.tuning.relay import RelaySettings, relay_test
from reactor_sim.tools.params_file import check_params_path, write_params
from reactor_control.loop.experiment import load_experiment
from reactor_sim.errors import UserError
from reactor_sim.tools.report import format_value
from reactor_sim.tools.thesis import TESTS, thesis_experiment_paths


def add_arguments(parser) -> None:
    defaults = RelaySettings()
    parser.add_argument("--setpoint", type=float, default=defaults.setpoint,
                        help=f"operating point of the test, degC (default {defaults.setpoint})")
    parser.add_argument("--amplitude", type=float, default=defaults.amplitude,
                        help=f"relay amplitude d around the bias u0(setpoint) (default {defaults.amplitude})")
    parser.add_argument("--hysteresis", type=float, default=defaults.hysteresis,
                        help=f"relay hysteresis ε, degC (default {defaults.hysteresis}; 0: ideal relay)")
    parser.add_argument("--duration", type=float, default=defaults.duration,
                        help=f"length of the test, s (default {defaults.duration})")
    parser.add_argument("--rule", choices=sorted(TYREUS_LUYBEN_RULES), default="thesis",
                        help="Tyreus-Luyben rule: pi (Ku/3.2, 2.2 Pu), pid (Ku/2.2, 2.2 Pu, Pu/6.3), "
                             "thesis (Ku/3.2, 2.2 Pu, Pu/6.3; eq. 5.3) (default thesis)")
    parser.add_argument("--params-out", metavar="FILE.yaml", help="write a ROS params file for the controller node")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def main(args) -> int:
    if args.params_out:
        check_params_path(args.params_out)
    settings = RelaySettings(setpoint=args.setpoint, amplitude=args.amplitude, hysteresis=args.hysteresis,
                             duration=args.duration)
    try:
        result = relay_test(settings=settings, initial_state=(0.0, 0.0, args.setpoint))
    except RelayError as error:
        raise UserError(str(error)) from None
    pid = tyreus_luyben(result.ku, result.pu, args.rule)
    gains = Gains(**pid)
    evaluation = {}
    for path in thesis_experiment_paths("pid"):
        experiment = load_experiment(path)
        evaluation[experiment.metric_kind] = {"experiment": str(path), "thesis": experiment.reference,
                                              "ours": assess(experiment, gains, "pid")}
    report = {"ku": result.ku, "pu": result.pu, "output_amplitude": result.output_amplitude,
              "relay_amplitude": result.relay_amplitude, "hysteresis": result.hysteresis, "bias": result.bias,
              "cycles": result.cycles, "rule": args.rule, "rule_formula": rule_description(args.rule),
              "gains": pid, "evaluation": evaluation}
    full_gains = gains.as_dict()
    if args.params_out:
        write_params(args.params_out, "pid", full_gains,
                     f"PID gains from a relay test (d = {result.relay_amplitude}, ε = {result.hysteresis} degC, "
                     f"Ku = {result.ku:.5g}, Pu = {result.pu:.5g} s) and the Tyreus-Luyben rule "
                     f"'{args.rule}': {rule_description(args.rule)}")
        report["params_file"] = args.params_out
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"relay test at {args.setpoint} degC: d = {result.relay_amplitude}, ε = {result.hysteresis} degC, "
          f"bias u0 = {result.bias:.4f}, {result.cycles} cycles")
    print(f"  output amplitude a = {result.output_amplitude:.5g} degC, Ku = 4d/(πa) = {result.ku:.5g}, "
          f"Pu = {result.pu:.5g} s")
    if result.pu <= 2.0 * settings.h + 1e-12:
        print("  note: Pu = 2h, the sampling limit: the loop oscillates at the sample rate, not at a plant mode")
    print(f"Tyreus-Luyben rule '{args.rule}': {rule_description(args.rule)}")
    print("  " + "  ".join(f"{k} = {v:.5g}" for k, v in pid.items()))
    for test, spec in TESTS.items():
        keys = spec.metrics
        entry = evaluation[test]
        print(f"{test} test ({entry['experiment']}): "
              + "  ".join(f"{k} {format_value(entry['ours'][k]) if entry['ours'][k] is not None else 'undefined'}"
                          f" (thesis {format_value(entry['thesis'].get(k))})" for k in keys)
              + f"  chatter {entry['ours']['chatter']}")
    if args.params_out:
        print(f"written: {args.params_out}")
    return 0
