"""
The graph's interface as data: every node's parameters, topics and services, each written once.

Pure data (no ROS), in the spirit of control_toolbox's ``*_parameters.yaml``. What follows from it: the
nodes declare their parameters from it (reactor_sim.ros.parameters.declare: a ParameterDescriptor per
entry, each start value checked against the entry before it is declared; a run-time change is checked by
its entry before the node's callback, TableNode); the experiment file's ``graph`` section and the choices of its plant
and controller are checked against it (reactor_control.loop.experiment); the runner types its node arguments by it;
the recorder's, replay's, bag's and runner's topic lists and QoS follow from TOPICS; the README's interface
tables are generated from it (``python -m reactor_sim.tools.interface_doc``). Adding a parameter is one entry.

A range is what the node enforces, closed or open: ``low``/``high`` are the bounds (None: none), ``above``
says that ``low`` itself is refused, ``finite`` that an infinity is. A double's descriptor carries the closed
range [low, high] (rclpy checks it); an integer's carries an IntegerRange only when both bounds exist (ROS
has no open integer range); what the descriptor cannot say stands in its ``additional_constraints``, and the
table's own check (start and run time) enforces it. Start values follow reactor_control.loop.node_defaults.

The table is data and imports no numpy, numba or law: the laws' names, gains, gain ranges and settings come
from reactor_control.laws.settings, the model's constants from reactor_sim.plant.plant_constants (both plain
data), so a node or tool that reads the table pays for what it uses only (tests/test_startup.py).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields

from reactor_control.laws.settings import (ANTI_WINDUP_MODES, CONTROLLER_TYPES, DERIVATIVE_FILTERS, GAIN_LIMITS,
                                           IPOPT_MAX_ITERATIONS, TYREUS_LUYBEN_RULES, CascadeSettings, Gains,
                                           NMPCSettings)
from reactor_control.loop import node_defaults
from reactor_control.loop.node_defaults import H
from reactor_sim.plant.plant_constants import ARRHENIUS_UNITS, U_MAX, U_MIN, ReactorParameters
from reactor_sim.plant.profiles import DISTURBANCE_PROFILES, PAIR_FIELDS, SETPOINT_PROFILES

#: parameter types, named as rclpy's Parameter.Type members (lower case)
TYPES = ("bool", "integer", "double", "string", "bool_array", "integer_array", "double_array", "string_array")
#: a value of each type in words
TYPE_WORDS = {"bool": "a bool", "integer": "an integer", "double": "a double", "string": "a string",
              "bool_array": "a list of bools", "integer_array": "a list of integers",
              "double_array": "a list of doubles", "string_array": "a list of strings"}
#: rclpy's relative tolerance at a range's edges (rclpy.node.Node.PARAM_REL_TOL)
EDGE_REL_TOL = 1e-6
#: the most samples a setpoint/disturbance node publishes ahead of /clock (its `lookahead` range; the plant
#: holds inputs only this far ahead, reactor_sim.ros.stamps.in_lookahead_window)
MAX_LOOKAHEAD = 100
#: lockstep: the plant publishes /clock at every CLOCK_INTERVAL-th sample, and the setpoint and disturbance
#: nodes publish LOOKAHEAD samples ahead of each tick (at least CLOCK_INTERVAL - 1 keeps the loop from waiting
#: for them; twice the interval sends the next window while the loop still works in the current one)
CLOCK_INTERVAL = 20
LOOKAHEAD = 2 * CLOCK_INTERVAL
#: the open end of a finite double's descriptor range (rclpy refuses inf beyond it)
LARGEST_DOUBLE = sys.float_info.max
#: the one diagnostics topic of the ROS convention: absolute, shared by every loop (reactor_sim.ros.diagnostics)
DIAGNOSTICS_TOPIC = "/diagnostics"
#: the smallest sample time the nodes accept
MIN_SAMPLE_TIME_S = 1e-6
#: a ROS integer parameter is a 64-bit integer: every integer entry accepts nothing beyond (an open end included)
INTEGER_LOW, INTEGER_HIGH = -2 ** 63, 2 ** 63 - 1
#: the largest sensor noise σ and resolution, °C: a reading beyond the model's range is no temperature
MAX_SENSOR_ERROR = 1e3
#: the longest sensor delay, samples (the plant keeps the delayed readings: 800 kB)
MAX_SENSOR_DELAY = 100_000


def value_type(value) -> str | None:
    """Return the parameter type of a Python value, as rclpy infers it (None: no parameter type)."""
    scalar = {bool: "bool", int: "integer", float: "double", str: "string"}
    if type(value) in scalar:
        return scalar[type(value)]
    if isinstance(value, (list, tuple)) and value:
        kinds = {type(v) for v in value}
        if len(kinds) == 1 and next(iter(kinds)) in scalar:
            return scalar[next(iter(kinds))] + "_array"
    return None


def _bound(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


@dataclass(frozen=True)
class Parameter:
    """One node parameter: type, default (None: unset until given), description, what it accepts."""

    name: str
    type: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    above: bool = False
    finite: bool = False
    choices: tuple = ()
    read_only: bool = False

    def __post_init__(self):
        assert self.type in TYPES, self.type

    @property
    def numeric(self) -> bool:
        return self.type in ("integer", "double")

    @property
    def descriptor_range(self) -> tuple[float, float] | None:
        """
        Return the closed range the ParameterDescriptor carries (None: none).

        An open end is ±inf, or the largest double where infinities are refused, so that `ros2 param describe` shows the
        range enforced.
        """
        if self.type == "double" and (self.low is not None or self.high is not None):
            end = LARGEST_DOUBLE if self.finite else math.inf
            return (-end if self.low is None else float(self.low), end if self.high is None else float(self.high))
        if self.type == "integer" and self.low is not None and self.high is not None:
            return (int(self.low), int(self.high))
        return None

    def expectation(self) -> str:
        """Return what the parameter accepts, in words: 'a finite number > 0', "one of ['pid', ...]", ..."""
        if self.choices:
            return f"one of {list(self.choices)}"
        if not self.numeric:
            return TYPE_WORDS[self.type]
        bounded = self.low is not None and self.high is not None
        kind = ("an integer" if self.type == "integer"
                else "a finite number" if self.finite and not bounded else "a number")
        if bounded:
            return f"{kind} in [{_bound(self.low)}, {_bound(self.high)}]"
        if self.low is not None:
            return f"{kind} {'>' if self.above else '>='} {_bound(self.low)}"
        if self.high is not None:
            return f"{kind} <= {_bound(self.high)}"
        return kind

    @property
    def constraints(self) -> str:
        """Return the descriptor's additional_constraints: what its type and range do not say ('' if nothing)."""
        open_end = self.low is None or self.high is None
        if self.choices or self.above or (self.finite and open_end) or (
                self.numeric and self.descriptor_range is None and (self.low, self.high) != (None, None)):
            return self.expectation()
        return ""

    def type_problem(self, value) -> str | None:
        """Return 'expected a double, got 'fast'' for a value of another type (None: the type is right)."""
        if value_type(value) == self.type:
            return None
        return f"expected {TYPE_WORDS[self.type]}, got {value!r}"

    def range_problem(self, value) -> bool:
        """Whether the descriptor's closed range (rclpy's check, with its edge tolerance) refuses value."""
        bounds = self.descriptor_range
        if bounds is None:
            return False
        low, high = bounds
        if isinstance(value, float) and math.isnan(value):
            return True
        if self.type == "double" and any(math.isclose(value, edge, rel_tol=EDGE_REL_TOL) for edge in bounds):
            return False
        return not low <= value <= high

    def rule_problem(self, value) -> bool:
        """Whether the table's own rule, beyond the descriptor, refuses value (choices, open bounds, finiteness)."""
        if self.choices:
            return value not in self.choices
        if not self.numeric:
            return False
        if isinstance(value, float) and math.isnan(value):
            return self.low is not None or self.high is not None or self.finite
        if self.type == "integer" and not INTEGER_LOW <= value <= INTEGER_HIGH:
            return True
        if self.finite and math.isinf(value):
            return True
        if self.above and value <= self.low:
            return True
        if self.descriptor_range is not None:       # the closed bounds: rclpy's check, range_problem
            return False
        return (self.low is not None and value < self.low) or (self.high is not None and value > self.high)

    def problem(self, value) -> str | None:
        """Why a node refuses ``value`` ('<name>...: why'; None: accepted)."""
        wrong_type = self.type_problem(value)
        if wrong_type:
            return f"{self.name}: {wrong_type}"
        if self.rule_problem(value):
            return f"{self.name}={value!r}: expected {self.expectation()}"
        if self.range_problem(value):
            low, high = self.descriptor_range
            return f"{self.name}: {value} out of range [{low}, {high}]"
        return None


@dataclass(frozen=True)
class Topic:
    """
    One topic of the graph.

    Relative name (or absolute: /clock, remapped into a loop's namespace; /diagnostics, shared by every loop), message
    type, QoS profile name, who talks on it.
    """

    name: str
    type: str
    qos: str
    stamped: bool
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    content: str

    @property
    def base(self) -> str:
        return self.name.lstrip("/")


@dataclass(frozen=True)
class Service:
    """One service of a node: its name relative to the node (``~/start``), type and what a call does."""

    node: str
    name: str
    type: str
    effect: str


def sample_time(default: float = H) -> Parameter:
    return Parameter("h", "double", default, "sample time and RK4 step, s", low=MIN_SAMPLE_TIME_S, finite=True,
                     read_only=True)


def lockstep(text: str) -> Parameter:
    return Parameter("lockstep", "bool", True, text, read_only=True)


PAIRED_LOCKSTEP = "answer each sample once both temperature and setpoint of its stamp are here"


def model_constants(text: str) -> tuple[Parameter, ...]:
    """Return the model's constants (reactor_sim.plant.model.ReactorParameters, thesis Table 5.1), read-only."""
    defaults = ReactorParameters()
    return (Parameter("arrhenius_unit", "string", defaults.arrhenius_unit, "temperature unit inside the Arrhenius "
                      "terms", choices=ARRHENIUS_UNITS, read_only=True),
            *(Parameter(name, "double", float(getattr(defaults, name)), f"model constant {name} ({text})",
                        read_only=True)
              for name in ReactorParameters.field_names() if name != "arrhenius_unit"))


PLANT = (
    sample_time(node_defaults.PLANT["h"]),
    Parameter("initial_state", "double_array", node_defaults.PLANT["initial_state"],
              "initial [C_A, C_B, T] (mol/l, mol/l, °C), three finite numbers", read_only=True),
    *model_constants("thesis Table 5.1"),
    lockstep("step only when the controller answered the sample (else: real time)"),
    Parameter("real_time_factor", "double", 1.0, "sim seconds per wall second (real time)", low=1e-3, high=1e3),
    Parameter("end_time", "double", node_defaults.PLANT["end_time"], "sim time of the last sample, s (inf: none)",
              low=0.0),
    Parameter("running", "bool", True, "integrating; the runner starts with false and sets true once the graph "
              "is connected; false -> true after an alarm re-arms the plant"),
    Parameter("safety_limit", "double", 1e7, "|T| above this (°C) raises an alarm and stops the integration "
              "(inf: none)", low=0.0, above=True),
    Parameter("controller_timeout", "double", 2.0, "s without control_input before fail-safe (real time); "
              "lockstep: s an input may lack a matched publisher before stop (a slow node is waited for)",
              low=1e-3, finite=True),
    Parameter("failsafe_u", "double", 0.0, "u applied while the controller is silent (0: full cooling)",
              low=U_MIN, high=U_MAX),
    Parameter("retry_interval", "double", 0.2, "lockstep: re-publish the sample after this many s without an "
              "answer", low=1e-3, finite=True),
    Parameter("clock_interval", "integer", CLOCK_INTERVAL, "lockstep: /clock at every clock_interval-th sample, "
              "at a re-published one and at end_time (real time: every sample); keep it at most the profile "
              "nodes' lookahead + 1", low=1, high=MAX_LOOKAHEAD + 1, read_only=True),
    Parameter("noise_std", "double", 0.0, "sensor noise σ, °C (Gaussian, seeded)", low=0.0,
              high=MAX_SENSOR_ERROR),
    Parameter("quantization", "double", 0.0, "sensor resolution, °C (0: none; else at least realism."
              "MIN_QUANTIZATION)", low=0.0, high=MAX_SENSOR_ERROR),
    Parameter("delay", "integer", 0, "sensor delay, samples", low=0, high=MAX_SENSOR_DELAY, read_only=True),
    Parameter("noise_seed", "integer", 0, "seed of the sensor noise (realism.seed)", low=0, high=INTEGER_HIGH,
              read_only=True),
    Parameter("noise_stream", "integer", 0, "noise stream: 0 = the offline run's, i = sampled plant i", low=0,
              read_only=True),
    Parameter("lag", "double", 0.0, "valve time constant τ, s (0: instantaneous)", low=0.0, finite=True),
    Parameter("rate_limit", "double", math.inf, "valve rate limit, 1/s (inf: none)", low=0.0, above=True),
    Parameter("deadband", "double", 0.0, "valve positioner deadband (hysteresis), fraction of the range (0: none)",
              low=0.0, high=1.0, finite=True),
    Parameter("initial_valve", "double", 0.0, "valve position before the first sample", low=U_MIN, high=U_MAX,
              read_only=True),
)

#: the controller node's gains: what each is (its range is the law's, settings.GAIN_LIMITS)
GAIN_DESCRIPTIONS = {
    "kp": "proportional gain Kp (eq. 4.10)",
    "ki": "integral gain Ki (eq. 4.4)",
    "kd": "derivative gain Kd (eq. 4.1b)",
    "alpha": "TDOF setpoint weight α of the proportional path (eq. 4.10)",
    "beta": "TDOF setpoint weight β of the derivative path (eq. 4.10)",
    "n": "derivative filter N",
    "sigma": "NPID width σ of k(e) = exp(-e²/(2σ²)) (eq. 4.6; inf: linear)",
    "tf": "time constant of the first-order measurement filter on y, s (0: off)",
    "gap": "gap g of the gap path, °C: it acts on the error beyond ±g only",
    "gap_filter": "time constant Tg of the gap path's own filter on y, s (0: the reading)",
    "gap_kp": "proportional gain Kg of the gap path (0 with gap_ki 0: no gap path)",
    "gap_ki": "integral gain Kgi of the gap path",
    "trip": "level b of the trip, °C: the valve shut once y_t − ys > b (0: no trip)",
    "trip_filter": "time constant Tt of the trip's own filter on y, s (0: the reading)",
    "trip_ki": "rate Kt the integral is lowered at while the trip holds, 1/s",
    "trip_exit": "exit level c of the trip, °C: it holds until y_t − ys < c",
}

CONTROLLER = (
    Parameter("controller_type", "string", node_defaults.CONTROLLER["controller_type"],
              "control law (a change is bumpless)", choices=CONTROLLER_TYPES),
    *(Parameter(name, "double", float(node_defaults.CONTROLLER.get(name, getattr(Gains(), name))), text, low=0.0,
                high=GAIN_LIMITS[name].high, above=GAIN_LIMITS[name].above, finite=GAIN_LIMITS[name].finite)
      for name, text in GAIN_DESCRIPTIONS.items()),
    sample_time(node_defaults.CONTROLLER["h"]),
    Parameter("derivative_filter", "string", DERIVATIVE_FILTERS[0],
              "filter time 1/N (coefficient) or Kd/(Kp·N) (time_constant)", choices=DERIVATIVE_FILTERS,
              read_only=True),
    Parameter("anti_windup", "string", ANTI_WINDUP_MODES[0], "integrator anti-windup", choices=ANTI_WINDUP_MODES,
              read_only=True),
    Parameter("initial_output", "double", node_defaults.CONTROLLER["initial_output"],
              "preset of the integral action at the first sample (bumpless start from this u); a change applies "
              "at the next start: ~/reset or a jump back of the sample stamps", finite=True),
    Parameter("track_output", "bool", False, "start from u = initial_output at the first sample's (ys, y) "
              "(Controller.track: a restarted node picks up without a bump) instead of presetting the integral to "
              "it", read_only=True),
    Parameter("initial_setpoint", "double", math.nan, "with track_output: the setpoint the loop held before the "
              "first sample (a bumpless start before a setpoint step, reactor_control.loop.protocol; nan: the first "
              "sample's)", read_only=True),
    Parameter("min_readers", "integer_array", [0, 0], "[control_input, controller_state]: answer no sample before "
              "the publishers have matched this many readers (a restarted node: so that the runner's monitor and "
              "the recorder miss none)", read_only=True),
    Parameter("hold_output", "bool", False, "while true, answer no sample (the runner starts a restarted node held "
              "and releases it once its own readers have matched the new publishers: a volatile reader drops what "
              "comes before its match)"),
    lockstep(PAIRED_LOCKSTEP),
)

#: the tclab node: the Temperature Control Lab in the plant's place (reactor_sim.plant.tclab_plant); T1 on
#: temperature, heater 1 = 100·u from control_input, heater 2 = 100·d from disturbance
TCLAB = (
    sample_time(1.0),
    Parameter("hardware", "bool", False, "the lab board on a serial port (real time only); false: the tclab "
              "package's emulator", read_only=True),
    Parameter("port", "string", "", "serial port of the board ('': the first one found)", read_only=True),
    Parameter("speedup", "double", 1.0, "emulator in real time: lab seconds per wall second (tclab.setup's "
              "speedup; the hardware: 1)", low=1e-3, high=1e3, read_only=True),
    Parameter("ambient", "double", 23.0, "emulator: room temperature, where heaters and sensors start, °C",
              low=-20.0, high=60.0, read_only=True),
    Parameter("seed", "integer", 0, "emulator: seed of its sensor noise", low=0, read_only=True),
    lockstep("emulator: run to the next sample only when the controller answered it (else: real time)"),
    Parameter("end_time", "double", math.inf, "lab time of the last sample, s (inf: none)", low=0.0),
    Parameter("running", "bool", True, "sampling and heating; false: both heaters off; false -> true re-arms "
              "after an alarm"),
    Parameter("safety_limit", "double", 80.0, "T1 above this (°C) turns both heaters off and raises an alarm",
              low=0.0, above=True, finite=True),
    Parameter("controller_timeout", "double", 2.0, "s without control_input before fail-safe (real time); "
              "lockstep: s an input may lack a matched publisher before stop (a slow node is waited for)",
              low=1e-3, finite=True),
    Parameter("failsafe_u", "double", 0.0, "heater 1 (u) while the controller is silent (0: off)", low=U_MIN,
              high=U_MAX),
    Parameter("retry_interval", "double", 0.2, "lockstep: re-publish the sample after this many s without an "
              "answer", low=1e-3, finite=True),
    Parameter("clock_interval", "integer", CLOCK_INTERVAL, "lockstep: /clock at every clock_interval-th sample, "
              "at a re-published one and at end_time (real time: every sample)", low=1, high=MAX_LOOKAHEAD + 1,
              read_only=True),
)

RELAY_AUTOTUNER = (
    sample_time(),
    lockstep(PAIRED_LOCKSTEP),
    Parameter("amplitude", "double", 0.2, "relay amplitude d", low=0.0, high=1.0, read_only=True),
    Parameter("hysteresis", "double", 0.05, "relay hysteresis ε, degC", low=0.0, read_only=True),
    Parameter("bias", "double", math.nan, "relay bias u_b (nan: the model's steady input u0 at the first "
              "setpoint, eq. 3.27)", read_only=True),
    Parameter("cycles", "integer", 10, "limit cycles to measure after the start-up switches", low=1, read_only=True),
    Parameter("rule", "string", "thesis", "Tyreus-Luyben rule", choices=tuple(sorted(TYREUS_LUYBEN_RULES)),
              read_only=True),
)


def profile_parameters(topic: str, kinds: dict, values: dict, start_profile: str) -> tuple[Parameter, ...]:
    """
    Return the setpoint or disturbance node's parameters.

    ``profile`` and every field of its profiles, each with its start value (``values``:
    reactor_control.loop.node_defaults; steps and points flattened to [t0, v0, ...]).
    """
    users = {name: sorted(kind for kind, cls in kinds.items() if name in {f.name for f in fields(cls)})
             for name in values}
    return (
        Parameter("profile", "string", start_profile, f"{topic} profile", choices=tuple(sorted(kinds))),
        *(Parameter(name, value_type(value), value, f"field {name} of the profiles {users[name]}"
                    + (" as [t0, v0, t1, v1, ...]" if name in PAIR_FIELDS else ""))
          for name, value in sorted(values.items())),
        sample_time(),
        lockstep("publish on each /clock tick (else every h s)"),
        Parameter("lookahead", "integer", LOOKAHEAD, "lockstep: on /clock t_k publish up to t_(k+lookahead), so "
                  "that the values are there before the plant's samples until its next tick (the plant's "
                  "clock_interval; a run-time change applies from the first sample not yet sent)", low=0,
                  high=MAX_LOOKAHEAD, read_only=True),
    )


SETPOINT = profile_parameters("setpoint", SETPOINT_PROFILES, node_defaults.SETPOINT_FIELDS,
                              node_defaults.SETPOINT["profile"])
DISTURBANCE = profile_parameters("disturbance", DISTURBANCE_PROFILES, node_defaults.DISTURBANCE_FIELDS,
                                 node_defaults.DISTURBANCE["profile"])

CASCADE_DEFAULTS = {f.name: f.default for f in fields(CascadeSettings)}
#: the cascade node: the setpoint node's parameters and the outer loop's (reactor_control.laws.cascade)
CASCADE = (
    *SETPOINT,
    Parameter("gain", "double", float(CASCADE_DEFAULTS["gain"]), "°C of setpoint per unit of C_B deficit (K_c)",
              low=0.0, finite=True),
    Parameter("max_trim", "double", float(CASCADE_DEFAULTS["max_trim"]), "limit of the trim |ΔT|, °C", low=0.0,
              finite=True),
    Parameter("analyser_noise", "double", float(CASCADE_DEFAULTS["analyser_noise"]),
              "std of the analyser's C_B reading", low=0.0, finite=True),
    Parameter("analyser_period", "double", float(CASCADE_DEFAULTS["analyser_period"]),
              "s between analyser samples (a whole number of samples h)", low=0.0, above=True, finite=True,
              read_only=True),
    Parameter("analyser_delay", "double", float(CASCADE_DEFAULTS["analyser_delay"]),
              "s from an analyser sample to its reading (a whole number of samples h)", low=0.0, finite=True,
              read_only=True),
    Parameter("seed", "integer", CASCADE_DEFAULTS["seed"], "seed of the analyser noise", low=INTEGER_LOW,
              high=INTEGER_HIGH, read_only=True),
    Parameter("product_reference", "double_array", None, "planned C_B*(t) as [t0, C_B0, t1, C_B1, ...] "
              "(required)", read_only=True),
)

NMPC_DEFAULTS = NMPCSettings()
#: the nmpc node: the yield NMPC (reactor_control.laws.nmpc) in the controller's place; the limits of
#: NMPCSettings (check_nmpc_settings), the model's constants as the plant's
NMPC = (
    Parameter("period", "double", NMPC_DEFAULTS.period, "s of sim time between solves (a whole number of samples "
              "h)", low=0.0, above=True, finite=True, read_only=True),
    Parameter("batch_end", "double", NMPC_DEFAULTS.batch_end, "end of the batch, s: the horizon shrinks to it",
              low=0.0, above=True, finite=True, read_only=True),
    Parameter("t_max", "double", NMPC_DEFAULTS.t_max, "path limit T <= t_max, °C (inf: none)", low=0.0,
              above=True, read_only=True),
    Parameter("rate_limit", "double", NMPC_DEFAULTS.rate_limit, "path limit |du/dt| <= rate_limit on the moves, "
              "1/s (inf: none)", low=0.0, above=True, read_only=True),
    Parameter("max_solve_time", "double", NMPC_DEFAULTS.max_solve_time, "IPOPT CPU-time limit of one solve, s",
              low=0.0, above=True, finite=True, read_only=True),
    Parameter("max_iterations", "integer", NMPC_DEFAULTS.max_iterations, "IPOPT iteration limit of one solve",
              low=1, high=IPOPT_MAX_ITERATIONS, read_only=True),
    Parameter("safe_u", "double", NMPC_DEFAULTS.safe_u, "u applied when a solve fails and no earlier plan covers "
              "the sample", low=U_MIN, high=U_MAX),
    Parameter("initial_output", "double", 0.0, "u before the first solve (the first move's rate limit is against "
              "it)", low=U_MIN, high=U_MAX, read_only=True),
    sample_time(),
    lockstep("answer each sample once temperature and concentrations of its stamp are here"),
    *model_constants("as the plant's"),
)

TOPICS = (
    Topic("temperature", "sensor_msgs/msg/Temperature", "sample", True, ("plant", "tclab"),
          ("controller", "relay_autotuner", "nmpc"), "y in °C, `header.stamp` = sim time t_k = k·h"),
    Topic("true_temperature", "sensor_msgs/msg/Temperature", "sample", True, ("plant", "tclab"), (),
          "the true T in °C (`temperature` is what the sensor stage reads; tclab: T1 as read, the lab has no other); "
          "the runner and analyze measure on it; "
          "lockstep: the samples since the last /clock tick are sent with it"),
    Topic("concentrations", "sensor_msgs/msg/JointState", "sample", True, ("plant",), ("cascade", "nmpc"),
          "name [C_A, C_B], position = values (built only when it has a reader)"),
    Topic("setpoint", "sensor_msgs/msg/Temperature", "sample", True, ("setpoint", "cascade"),
          ("controller", "relay_autotuner"), "ys in °C for the stamp"),
    Topic("disturbance", "sensor_msgs/msg/JointState", "sample", True, ("disturbance",), ("plant", "tclab"),
          "name [d], added to dT/dt (°C/s); tclab: heater 2 = 100·d %"),
    Topic("control_input", "sensor_msgs/msg/JointState", "sample", True, ("controller", "relay_autotuner", "nmpc"),
          ("plant", "tclab"), "name [u], saturated u ∈ [0, 1], stamp of the sample it answers (tclab: heater 1 = "
          "100·u %)"),
    Topic("controller_state", "sensor_msgs/msg/JointState", "sample", True, ("controller", "nmpc"), (),
          "name [e, p, i, d, u_raw, u] (nmpc: [solve_time, iterations, fallbacks, u]); controller: built only "
          "when it has a reader"),
    Topic("/clock", "rosgraph_msgs/msg/Clock", "clock", True, ("plant", "tclab"),
          ("setpoint", "disturbance", "cascade"),
          "sim time: real time every sample, lockstep every clock_interval-th (the plant's parameter, 20); every "
          "node with use_sim_time reads it"),
    Topic(DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", "diagnostics", False,
          ("plant", "controller", "setpoint", "disturbance", "relay_autotuner", "cascade", "nmpc", "recorder",
           "tclab", "foxglove"), (),
          "one status per node (name: its fully qualified name /NS/NODE, hardware_id: reactor_sim:/NS): rejected "
          "inputs and parameter changes (counted), fail-safe, alarms (ERROR), matched readers"),
)
#: the foxglove node (the live view) reads every topic
TOPICS = tuple(Topic(topic.name, topic.type, topic.qos, topic.stamped, topic.publishers,
                     (*topic.subscribers, "foxglove"), topic.content) for topic in TOPICS)
#: the message type of each topic by its last name component
TOPIC_TYPES = {topic.base: topic.type for topic in TOPICS}
#: topics whose stamp is the sim time of their sample (header.stamp, Clock.clock)
SAMPLE_TOPICS = tuple(topic.base for topic in TOPICS if topic.stamped)
#: what the recorder records by default: every topic of the graph (true_temperature too: analyze measures a
#: noisy run on the truth, as the runner does)
RECORDED_TOPICS = tuple(topic.name for topic in TOPICS)

TRIGGER = "std_srvs/srv/Trigger"
SERVICES = (
    Service("plant", "~/start", TRIGGER, "running := true; after an alarm: re-armed, the integration resumes from "
            "the last state within the limit"),
    Service("plant", "~/stop", TRIGGER, "running := false"),
    Service("plant", "~/reset", TRIGGER, "back to initial_state at t = 0 (the other nodes follow the jump back of "
            "/clock)"),
    Service("controller", "~/reset", TRIGGER, "forget the controller's state: the next sample starts it afresh "
            "from initial_output"),
)

RECORDER = (
    Parameter("bag_dir", "string", "", "the new bag directory (required; never overwritten)", read_only=True),
    Parameter("topics", "string_array", list(RECORDED_TOPICS), "topics to record, relative to the namespace",
              read_only=True),
    Parameter("experiment_file", "string", "", "experiment file stored in the bag's metadata (custom_data)",
              read_only=True),
    Parameter("flush_period", "double", 1.0, "wall s between flushes of the pending MCAP chunk to disk", low=0.0,
              above=True, read_only=True),
)

#: the foxglove node (reactor_sim.tools.live_view): the loop's topics and its nodes' parameters on a Foxglove
#: WebSocket server (foxglove-sdk)
FOXGLOVE = (
    Parameter("host", "string", "127.0.0.1", "address the WebSocket server listens on", read_only=True),
    Parameter("port", "integer", 8765, "its TCP port (0: any free one, logged)", low=0, high=65535, read_only=True),
    Parameter("topics", "string_array", list(RECORDED_TOPICS), "topics streamed, relative to the namespace",
              read_only=True),
    Parameter("nodes", "string_array", ["plant", "controller", "setpoint", "disturbance"], "nodes whose "
              "parameters a client gets and sets (as /NS/NODE.NAME), relative to the namespace", read_only=True),
)

NODES = {"plant": PLANT, "controller": CONTROLLER, "setpoint": SETPOINT, "disturbance": DISTURBANCE,
         "relay_autotuner": RELAY_AUTOTUNER, "cascade": CASCADE, "nmpc": NMPC, "recorder": RECORDER, "tclab": TCLAB,
         "foxglove": FOXGLOVE}

MODES = ("lockstep", "realtime")
#: the experiment file's graph section: the runner's own keys and the plant parameters it passes on
GRAPH = (
    Parameter("mode", "string", "lockstep", "lockstep (deterministic) or realtime (1/h Hz of wall clock)",
              choices=MODES),
    Parameter("namespace", "string", "", "ROS namespace of the graph (default: the experiment's name)"),
    Parameter("respawn", "bool", False, "restart a controller, setpoint or disturbance node that dies"),
    *(p for p in PLANT if p.name in ("real_time_factor", "controller_timeout", "safety_limit")),
)


def parameter(node: str, name: str) -> Parameter:
    """Return the table's entry of one parameter of a node (KeyError naming the node's parameters if it has none)."""
    for entry in NODES[node]:
        if entry.name == name:
            return entry
    raise KeyError(f"{name}: no parameter of node {node}; expected one of {sorted(p.name for p in NODES[node])}")
