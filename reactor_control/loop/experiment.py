"""
Experiment files: one YAML file drives the offline simulator and the ROS graph alike.

```yaml
name: pid_setpoint                 # required, a short identifier
description: free text
h: 0.05                            # sample time / RK4 step, s
protocol: bumpless                 # how the test starts (reactor_control.loop.protocol): bumpless | thesis
duration: 200.0                    # s; samples t = 0, h, ..., duration
plant:
  initial_state: [0.0, 0.0, 25.0]  # C_A, C_B, T (°C)
  arrhenius_unit: celsius          # or kelvin
  parameters: {}                   # overrides of ReactorParameters fields
controller:
  type: pid                        # pid | npid | tdof_npid
  gains: {kp: 1.7684, ki: 3.2153, kd: 0.0702, alpha: 0, beta: 0, n: 10, sigma: .inf}
  derivative_filter: coefficient   # or time_constant
  anti_windup: none                # or clamping
  initial_output: 0.0              # protocol thesis: preset of the integral action, or "steady" for u0(ys(0))
setpoint: {profile: step, initial: 25, final: 50, time: 0}
disturbance: {profile: constant, value: 0}
metrics: {kind: setpoint, band: 0.02, settling_base: final_value, w: 0.0}   # or disturbance | tracking
graph: {mode: lockstep, real_time_factor: 1.0, namespace: pid_setpoint}
reference: {Mp: 70.96, ts: 44.10, IAE: 293.73}  # figures to print beside ours (the thesis' rows)
cascade:                           # optional: outer loop on C_B trimming the setpoint (reactor_control.laws.cascade)
  product_reference: [[0, 0.0], [30, 0.02]]   # planned C_B*(t), [t, C_B] points (reactor-sim optimize --cascade-out)
  gain: 50.0                       # °C per unit of C_B deficit
  max_trim: 10.0                   # |ΔT| limit, °C
  analyser_period: 60.0            # s, a whole number of samples
  analyser_delay: 0.0              # s, a whole number of samples
  analyser_noise: 0.0              # std of the C_B reading
  seed: 0
realism: {seed: 0, sensor: {noise_std: 0.05}, actuator: {lag: 0.5}, uncertainty: {}}   # see realism.py
tclab: {hardware: false, speedup: 1.0, ambient: 23.0, seed: 0, port: ""}   # optional: the Temperature Control
                                   # Lab in the plant's place (reactor_sim.plant.tclab_plant; the tclab node)
nmpc:                              # optional: the yield NMPC in the controller's place (reactor_control.laws.nmpc)
  period: 60.0                     # s between solves, a whole number of samples
  t_max: .inf                      # path limit T <= t_max, °C
  rate_limit: .inf                 # path limit |du/dt|, 1/s
  max_iterations: 100              # IPOPT bounds of one solve
  max_solve_time: 10.0             # CPU s
  safe_u: 0.0                      # u when a solve fails and no earlier plan covers the sample
```
(``batch_end`` of the NMPC is the experiment's duration.)

Every error names the file, the key and what was expected (ExperimentError).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from reactor_control.laws.controllers import gain_errors
from reactor_control.laws.settings import CascadeSettings, Gains, NMPCSettings
from reactor_sim import bounded_yaml
from reactor_sim.checks import SettingError, as_float, fail, is_finite, mapping, number
from reactor_sim.plant import metrics
from reactor_control.loop.interface import GRAPH, MIN_SAMPLE_TIME_S, parameter
from reactor_sim.plant.model import ReactorParameters, singular_start_error, steady_input
from reactor_sim.plant.profiles import DISTURBANCE_PROFILES, SETPOINT_PROFILES, ProfileError, Step, profile_from_spec
from reactor_control.loop.protocol import (PROTOCOL_BUMPLESS, PROTOCOL_THESIS, PROTOCOLS, before_test,
                                           steady_start_output)
from reactor_sim.plant.realism import Realism, realism_from_spec
from reactor_control.loop.ros_names import namespace_error
from reactor_sim.plant.tclab_plant import LabSettings
from reactor_sim.sample_grid import is_whole_samples, sample_count, whole_samples

METRIC_KINDS = ("setpoint", "disturbance", "tracking")
TOP_KEYS = {"name", "description", "h", "duration", "plant", "controller", "setpoint", "disturbance", "metrics",
            "graph", "reference", "cascade", "realism", "nmpc", "protocol", "tclab"}
PLANT_KEYS = {"initial_state", "arrhenius_unit", "parameters"}
CONTROLLER_KEYS = {"type", "gains", "derivative_filter", "anti_windup", "initial_output"}
METRICS_KEYS = {"kind", "band", "settling_base", "w"}
#: the graph section (reactor_control.loop.interface.GRAPH): the runner's keys and the plant parameters it passes on,
#: checked here against the plant's table entries so that a value the plant would refuse stops `reactor-sim run`
#: with exit 2 before any node starts
GRAPH_KEYS = {entry.name for entry in GRAPH}
#: the most samples one run may have (the arrays of a run are allocated up front): 27.8 h at h = 0.05 s.
MAX_SAMPLES = 2_000_000


class ExperimentError(SettingError):
    """An experiment file that cannot be used; the message is the file, then the SettingError naming the key."""


@dataclass(frozen=True)
class Experiment:
    """A validated experiment (see the module docstring for the file format)."""

    name: str
    h: float
    duration: float
    reactor: ReactorParameters
    initial_state: tuple
    controller_type: str
    gains: Gains
    setpoint: object
    disturbance: object
    setpoint_spec: dict
    disturbance_spec: dict
    derivative_filter: str = "coefficient"
    anti_windup: str = "none"
    preset: float = 0.0                 # thesis: the integral preset (initial_output: steady: u0(ys(0)))
    metric_kind: str = "setpoint"
    band: float = 0.02
    settling_base: str = metrics.SETTLING_BASE_FINAL
    w: float = 0.0
    mode: str = "lockstep"
    real_time_factor: float = 1.0
    namespace: str = ""
    graph: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)
    description: str = ""
    source: str = ""
    cascade: CascadeSettings | None = None
    realism: Realism = field(default_factory=Realism)
    steady_start: bool = False          # initial_output: steady (u0 of the plant at ys(0))
    nmpc: NMPCSettings | None = None
    protocol: str = PROTOCOL_BUMPLESS
    tclab: LabSettings | None = None    # the Temperature Control Lab in the plant's place

    @property
    def bumpless(self) -> bool:
        return self.protocol == PROTOCOL_BUMPLESS

    @property
    def setpoint_before(self) -> float:
        """Return ys at the sample before the test (protocol.before_test): where a bumpless start holds the loop."""
        return before_test(self.setpoint, self.h)

    @property
    def initial_output(self) -> float:
        """
        Return u at the start of the nominal plant's loop.

        Bumpless: its steady input before the test (protocol.steady_start_output, computed where a loop starts);
        thesis: the preset.
        """
        if not self.bumpless:
            return self.preset
        return float(steady_start_output(self.reactor.row, self.setpoint_before,
                                         before_test(self.disturbance, self.h))[0])

    @property
    def plant_node(self) -> str:
        """Return the node in the plant's place: the Temperature Control Lab (tclab) or the reactor (plant)."""
        return "plant" if self.tclab is None else "tclab"

    @property
    def steps(self) -> int:
        return sample_count(self.duration, self.h)

    @property
    def controller_name(self) -> str:
        """
        Return what controls the temperature.

        'nmpc', 'cascade/<type>' (the outer loop over the controller) or the controller's type.
        """
        if self.nmpc is not None:
            return "nmpc"
        return f"cascade/{self.controller_type}" if self.cascade is not None else self.controller_type

    def with_changes(self, **changes) -> "Experiment":
        return replace(self, **changes)


def load_experiment(path) -> Experiment:
    """Read and validate an experiment file; raises ExperimentError naming the file and key."""
    path = Path(path)
    return experiment_from_dict(read_experiment_text(path)[1], source=str(path))


def read_experiment_text(path) -> tuple[str, object]:
    """
    Return (text, parsed YAML) of an experiment file, or raise ExperimentError naming the file.

    The file is read by reactor_sim.bounded_yaml (size, file type, UTF-8, aliases, depth, duplicate keys).
    """
    try:
        text = bounded_yaml.read_text(path)
        return text, bounded_yaml.loads(text, str(path))
    except bounded_yaml.BoundedYAMLError as error:
        raise ExperimentError(str(error)) from None


def experiment_from_text(text: str, source: str) -> Experiment:
    """Return an experiment from YAML text stored elsewhere (a bag's custom_data), read under the same bounds."""
    try:
        data = bounded_yaml.loads(text, source)
    except bounded_yaml.BoundedYAMLError as error:
        raise ExperimentError(str(error)) from None
    return experiment_from_dict(data, source=source)


def experiment_from_dict(data, source: str = "<experiment>") -> Experiment:
    """Validate a parsed experiment mapping (see load_experiment)."""
    try:
        return _experiment(data, source)
    except SettingError as error:
        raise ExperimentError(f"{source}: {error}") from None


def _experiment(data, source: str) -> Experiment:
    """Build the Experiment of a parsed mapping; a SettingError names the first bad key (reactor_sim.checks)."""
    mapping(data, "", TOP_KEYS, required={"name", "h", "duration"})
    name = _string(data, "name")
    h = _number(data, "h", positive=True)
    if h < MIN_SAMPLE_TIME_S:
        fail("h", f"a sample time of at least {MIN_SAMPLE_TIME_S:g} s", data["h"])
    duration = _number(data, "duration", positive=True)
    if duration / h > MAX_SAMPLES:
        fail("duration", f"at most {MAX_SAMPLES} samples of h = {h} ({MAX_SAMPLES * h:g} s)", data["duration"])
    if not is_whole_samples(duration, h):
        fail("duration", f"a whole number of samples h = {h}", duration)

    plant = data.get("plant", {}) or {}
    mapping(plant, "plant", PLANT_KEYS)
    overrides = plant.get("parameters", {}) or {}
    mapping(overrides, "plant.parameters", set(ReactorParameters.field_names()) - {"arrhenius_unit"})
    for key in overrides:
        _number(overrides, key, prefix="plant.parameters.")
    unit = _choice(plant, "plant.arrhenius_unit", parameter("plant", "arrhenius_unit"))
    reactor = ReactorParameters(**{k: float(v) for k, v in overrides.items()}, arrhenius_unit=unit)
    state = plant.get("initial_state", [0.0, 0.0, 25.0])
    if not (isinstance(state, list) and len(state) == 3 and all(is_finite(v) for v in state)):
        fail("plant.initial_state", "a list of three finite numbers [C_A, C_B, T]", state)
    if (problem := singular_start_error(float(state[2]), reactor)) is not None:
        raise SettingError(f"plant.initial_state: {problem}")

    control = data.get("controller", {}) or {}
    mapping(control, "controller", CONTROLLER_KEYS)
    controller_type = _choice(control, "controller.type", parameter("controller", "controller_type"),
                              default="pid")
    gains_data = control.get("gains", {}) or {}
    mapping(gains_data, "controller.gains", set(Gains.field_names()))
    for key in gains_data:
        _number(gains_data, key, prefix="controller.gains.", allow_inf=key == "sigma")
    gains = Gains(**{k: float(v) for k, v in gains_data.items()})
    errors = gain_errors(gains)
    if errors:
        raise SettingError(f"controller.gains: {'; '.join(errors)}")
    derivative_filter = _choice(control, "controller.derivative_filter", parameter("controller",
                                                                                   "derivative_filter"))
    anti_windup = _choice(control, "controller.anti_windup", parameter("controller", "anti_windup"))

    try:
        setpoint_spec = dict(data.get("setpoint", {"profile": "constant", "value": float(state[2])}) or {})
        setpoint = profile_from_spec(setpoint_spec, SETPOINT_PROFILES, "setpoint")
        disturbance_spec = dict(data.get("disturbance", {"profile": "constant", "value": 0.0}) or {})
        disturbance = profile_from_spec(disturbance_spec, DISTURBANCE_PROFILES, "disturbance")
    except ProfileError as error:
        raise SettingError(str(error)) from None

    protocol = data.get("protocol", PROTOCOL_BUMPLESS)
    if protocol not in PROTOCOLS:
        fail("protocol", f"one of {list(PROTOCOLS)}", protocol)
    if "tclab" in data and protocol != PROTOCOL_THESIS:
        fail("protocol", "thesis with a tclab section (a bumpless start holds the reactor model's steady input; "
             "the lab starts from rest, the integral preset to controller.initial_output)", protocol)
    initial_output = control.get("initial_output", 0.0)
    if protocol == PROTOCOL_BUMPLESS:
        if "initial_output" in control and initial_output != "steady":
            fail("controller.initial_output", "no preset with protocol: bumpless (the start is the plant's "
                 "steady input; a preset is the thesis' start, protocol: thesis)", initial_output)
        initial_output = 0.0        # no preset: Experiment.initial_output is the plant's steady input
    elif initial_output == "steady":
        initial_output = float(steady_input(setpoint(0.0), reactor))
    elif not is_finite(initial_output):
        fail("controller.initial_output", "a finite number or 'steady'", initial_output)

    metric = data.get("metrics", {}) or {}
    mapping(metric, "metrics", METRICS_KEYS)
    kind = metric.get("kind", "setpoint")
    if kind not in METRIC_KINDS:
        fail("metrics.kind", f"one of {list(METRIC_KINDS)}", kind)
    base = metric.get("settling_base", metrics.SETTLING_BASE_FINAL)
    if base not in metrics.SETTLING_BASES:
        fail("metrics.settling_base", f"one of {list(metrics.SETTLING_BASES)}", base)
    band = _number(metric, "band", positive=True, default=0.02, prefix="metrics.")
    w = _number(metric, "w", default=0.0, prefix="metrics.", nonnegative=True)

    graph = data.get("graph", {}) or {}
    mapping(graph, "graph", GRAPH_KEYS)
    entries = {entry.name: entry for entry in GRAPH}
    mode = _choice(graph, "graph.mode", entries["mode"])
    real_time_factor = _number(graph, "real_time_factor", positive=True, default=1.0, prefix="graph.")
    if entries["real_time_factor"].problem(float(real_time_factor)):
        fail("graph.real_time_factor", entries["real_time_factor"].expectation(), graph["real_time_factor"])
    if "controller_timeout" in graph:
        timeout = _number(graph, "controller_timeout", positive=True, prefix="graph.")
        if entries["controller_timeout"].problem(float(timeout)):
            fail("graph.controller_timeout", f"a finite number of seconds >= {entries['controller_timeout'].low:g}",
                 graph["controller_timeout"])
    if "safety_limit" in graph:
        _number(graph, "safety_limit", positive=True, prefix="graph.", allow_inf=True)
    if not isinstance(graph.get("respawn", False), bool):
        fail("graph.respawn", "true or false", graph["respawn"])
    namespace = graph.get("namespace", name)
    if not isinstance(namespace, str):
        fail("graph.namespace", "a ROS namespace", namespace)
    for key, value in (("name", name), ("graph.namespace", namespace)):
        why = namespace_error(value)
        if why:
            fail(key, f"a ROS name (ASCII letters, digits, _ and /; {why})", value)
    reference = data.get("reference", {}) or {}
    mapping(reference, "reference", None)
    description = data.get("description", "")
    cascade = _cascade(data.get("cascade"), h)
    steps = {f"{which}.final": profile.final for which, profile in (("setpoint", setpoint),
                                                                    ("disturbance", disturbance))
             if isinstance(profile, Step)}
    realism = realism_from_spec(data.get("realism", {}), reactor, state, steps)
    _node_values("plant", "realism", {"sensor.noise_std": ("noise_std", realism.noise_std),
                                      "sensor.quantization": ("quantization", realism.quantization),
                                      "sensor.delay": ("delay", realism.delay),
                                      "seed": ("noise_seed", realism.seed), "actuator.lag": ("lag", realism.lag),
                                      "actuator.rate_limit": ("rate_limit", realism.rate_limit)})
    nmpc = _nmpc(data.get("nmpc"), h, duration, float(state[2]))
    if cascade is not None and nmpc is not None:
        fail("nmpc", "no cascade section beside it (the NMPC replaces the controller, the cascade its setpoint)",
             data.get("nmpc"))

    return Experiment(name=name, h=h, duration=duration, reactor=reactor, initial_state=tuple(float(v) for v in state),
                      controller_type=controller_type, gains=gains, setpoint=setpoint, disturbance=disturbance,
                      setpoint_spec=setpoint_spec, disturbance_spec=disturbance_spec,
                      derivative_filter=derivative_filter, anti_windup=anti_windup,
                      preset=float(initial_output), metric_kind=kind, band=band, settling_base=base, w=w,
                      mode=mode, real_time_factor=real_time_factor, namespace=namespace.strip("/"),
                      graph=dict(graph), reference=dict(reference), description=str(description), source=source,
                      cascade=cascade, realism=realism, nmpc=nmpc,
                      steady_start=protocol == PROTOCOL_THESIS and control.get("initial_output") == "steady",
                      protocol=protocol,
                      tclab=_tclab(data.get("tclab"), cascade is not None or nmpc is not None, mode))


def evaluate(experiment: Experiment, t, ys, y, u, concentrations=None) -> dict:
    """
    Return the experiment's metrics (its metrics.kind) of one run's samples; the same for simulate, run, analyze.

    Settling and recovery bands are at least the sensor's noise floor (realism.band_floor; 0 without noise).

    ``concentrations`` (samples × [C_A, C_B]), when given, adds the final C_A, C_B and the yield
    C_B(end)/C_A(0) of the batch to a tracking run's metrics.
    """
    u0 = float(steady_input(ys[-1], experiment.reactor))
    if experiment.metric_kind == "setpoint":
        return metrics.setpoint_metrics(t, ys, y, u, u0, experiment.w, experiment.band, experiment.settling_base,
                                        experiment.realism.band_floor)
    if experiment.metric_kind == "disturbance":
        return metrics.disturbance_metrics(t, ys, y, u, u0, experiment.w, experiment.band,
                                           experiment.realism.band_floor)
    result = metrics.tracking_metrics(t, ys, y, u, u0, experiment.w)
    if concentrations is not None:
        undefined = result.pop("undefined")
        c_a0 = experiment.initial_state[0]
        result.update({"C_A_final": float(concentrations[-1][0]), "C_B_final": float(concentrations[-1][1]),
                       "yield_B": float(concentrations[-1][1]) / c_a0 if c_a0 > 0 else None})
        if c_a0 <= 0:
            undefined["yield_B"] = "no reactant A at the start"
        result["undefined"] = undefined
    return result


def _cascade(spec, h: float) -> CascadeSettings | None:
    """Return the optional cascade section as CascadeSettings; errors name cascade.<key>."""
    if spec is None:
        return None
    mapping(spec, "cascade", set(CascadeSettings.field_names()))
    if "product_reference" not in spec:
        fail("cascade.product_reference", "a list of [time, C_B] pairs (required key missing)", None)
    try:
        settings = CascadeSettings(**spec)
        for name in ("analyser_period", "analyser_delay"):
            whole_samples(getattr(settings, name), h, name)
    except ValueError as error:
        raise SettingError(f"cascade.{error}") from None
    if whole_samples(settings.analyser_period, h, "analyser_period") < 1:
        fail("cascade.analyser_period", f"at least one sample h = {h}", spec["analyser_period"])
    _node_values("cascade", "cascade", {name: (name, getattr(settings, name)) for name in spec
                                        if name != "product_reference"})
    return settings


def _nmpc(spec, h: float, duration: float, initial_temperature: float) -> NMPCSettings | None:
    """Return the optional nmpc section as NMPCSettings (batch_end = the duration); errors name nmpc.<key>."""
    if spec is None:
        return None
    mapping(spec, "nmpc", set(NMPCSettings.__dataclass_fields__) - {"batch_end"})
    try:
        settings = NMPCSettings(**spec, batch_end=duration)
        whole_samples(settings.period, h, "period")
    except (TypeError, ValueError) as error:
        raise SettingError(f"nmpc.{error}") from None
    if not settings.t_max > initial_temperature:
        fail("nmpc.t_max", f"a limit above the initial temperature T(0) = {initial_temperature:g} °C (below it "
             f"every solve is infeasible)", spec["t_max"])
    _node_values("nmpc", "nmpc", {name: (name, getattr(settings, name)) for name in spec})
    return settings


def _node_values(node: str, section: str, values: dict) -> None:
    """
    Check the values the runner passes to a node against the node's entries of the interface table.

    The values are {key: (parameter, value)}; so `run` refuses before any node starts what the node would refuse at its
    start.
    """
    for key, (name, value) in values.items():
        entry = parameter(node, name)
        given = as_float(value) if entry.type == "double" else value
        if entry.problem(given):
            fail(f"{section}.{key}", entry.expectation(), value)


def _tclab(spec, yield_loop: bool, mode: str) -> LabSettings | None:
    """Return the optional tclab section as LabSettings, each key checked by the tclab node's table entry."""
    if spec is None:
        return None
    names = set(LabSettings.__dataclass_fields__)
    mapping(spec, "tclab", names)
    spec = {name: float(value) if parameter("tclab", name).type == "double" and type(value) is int else value
            for name, value in spec.items()}
    for name in sorted(spec):
        problem = parameter("tclab", name).problem(spec[name])
        if problem:
            raise SettingError(f"tclab.{problem}")
    if yield_loop:
        fail("tclab", "no cascade or nmpc section beside it (the lab has no concentrations)", spec)
    settings = LabSettings(**spec)
    problem = settings.problem(mode == "lockstep")
    if problem:
        raise SettingError(f"tclab.{problem} (graph.mode: {mode})")
    return settings


def _number(data, key, positive=False, nonnegative=False, default=None, prefix="", allow_inf=False) -> float:
    """Return data[key] (or ``default``) as a float: a number, finite unless allow_inf, > 0 or >= 0 if asked."""
    what = "a positive number" if positive else "a non-negative number" if nonnegative else "a finite number"
    return number(data.get(key, default), prefix + key, what, low=0.0 if positive or nonnegative else -math.inf,
                  above=positive, allow_inf=allow_inf)


def _choice(data, key: str, entry, default=None):
    """Return data's value of the last part of ``key`` (default: the entry's), one of the table entry's choices."""
    value = data.get(key.rsplit(".", 1)[-1], entry.default if default is None else default)
    if value not in entry.choices:
        fail(key, entry.expectation(), value)
    return value


def _string(data, key):
    """Return data[key], a non-empty string."""
    value = data.get(key)
    if not isinstance(value, str) or not value:
        fail(key, "a non-empty string", value)
    return value
