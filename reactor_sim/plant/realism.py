"""
Realism of an experiment: sensor noise, quantisation and delay; valve lag and rate limit; model uncertainty.

The `realism` section of an experiment file (every key optional; absent: the exact, noise-free model with an
instantaneous valve, as the thesis):

```yaml
realism:
  seed: 0                          # base seed of every draw below
  sensor:
    noise_std: 0.05                # °C, Gaussian measurement noise, one draw per sample
    quantization: 0.0              # °C, resolution of the reading (0: none): q·round(y/q)
    delay: 0                       # samples: the controller sees the reading taken `delay` samples ago
  actuator:
    lag: 0.5                       # s, first-order valve time constant τ (0: instantaneous)
    rate_limit: .inf               # 1/s, largest |dv/dt| of the valve position v
    deadband: 0.0                  # positioner deadband b (hysteresis, fraction of the valve's range; < 1)
  uncertainty:                     # per model constant (ReactorParameters fields) and initial-state entry
    a10: {distribution: uniform, fraction: 0.1}               # nominal·(1 ± 0.1), uniform
    gamma1: {distribution: normal, fraction: 0.05, truncation: 3}   # σ = 5 % of nominal, cut at ±3σ
    initial_state.T: {distribution: uniform, half_width: 1.0}       # absolute spread, °C
    disturbance.final: {distribution: uniform, half_width: 0.375}   # a step profile's final value drawn too
  groups:                          # named factors shared by model constants: c = nominal·(1 + δ), one δ a plant
    heat_transfer: {constants: [alpha1, alpha2], distribution: uniform, fraction: 0.1}   # UA: −α1/α2 fixed
    heating: {constants: [beta1, beta2], distribution: uniform, fraction: 0.1}
  correlations: [[heat_transfer, heating, 0.5]]   # between groups (a Gaussian copula), |ρ| < 1
```

A spread is relative (``fraction`` of the nominal value) or absolute (``half_width`` for uniform, ``std`` for
normal); a normal needs a finite ``truncation`` (in σ), so every distribution is bounded. A distribution whose
support reaches a value of the other sign than the nominal (or zero) would make a model constant non-physical
and is refused; concentrations must stay >= 0.

A group is what a process engineer makes uncertain: the jacket's heat-transfer coefficient UA scales α1 and α2
alike (the coolant temperature −α1/α2 is a design value, not uncertain), the steam supply scales β1 and β2, the
kinetics a10 and a20. The independent form (one uniform per constant) stays as a stress test: ±10 % on α1, α2
alone moves −α1/α2 over 32–48 °C and leaves a third of the plants unable to hold 50 °C against d = 1.

Draws depend only on (seed, sample index): plant i of a Monte Carlo study is the same plant whichever worker
draws it and however the study is split (``scenario_draws``). Sensor noise of plant i is the standard normal
stream ``noise_stream(seed, i)`` scaled by σ: stream 0 is the noise of a single run (`simulate`, the node
graph), so a lockstep graph run with noise equals the offline run bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from reactor_sim.checks import SettingError, fail, integer, mapping, number
from reactor_sim.plant.model import ReactorParameters

REALISM_KEYS = {"seed", "sensor", "actuator", "uncertainty", "groups", "correlations"}
SENSOR_KEYS = {"noise_std", "quantization", "delay"}
ACTUATOR_KEYS = {"lag", "rate_limit", "deadband"}
DISTRIBUTIONS = ("uniform", "normal")
DISTRIBUTION_KEYS = {"uniform": {"distribution", "fraction", "half_width"},
                     "normal": {"distribution", "fraction", "std", "truncation"}}
MODEL_CONSTANTS = tuple(name for name in ReactorParameters.field_names() if name != "arrhenius_unit")
STATE_NAMES = ("C_A", "C_B", "T")
STATE_KEYS = tuple(f"initial_state.{name}" for name in STATE_NAMES)
#: a step profile's final value (the setpoint step's size, the disturbance's magnitude), drawn per plant
PROFILE_KEYS = ("setpoint.final", "disturbance.final")
UNCERTAIN_KEYS = MODEL_CONSTANTS + STATE_KEYS + PROFILE_KEYS
GROUP_KEYS = {"constants", "distribution", "fraction", "truncation"}
PLANT_STREAM, NOISE_STREAM, GROUP_STREAM = 0, 1, 2
#: the finest resolution, °C, of a quantising sensor (q·round(y/q) overflows for a subnormal q: every reading inf)
MIN_QUANTIZATION = 1e-9
DELAY_EXPECTED = "a whole number of samples >= 0"
DEADBAND_EXPECTED = "a fraction of the valve's range below 1"


@dataclass(frozen=True)
class Distribution:
    """A bounded distribution of a deviation from the nominal value: uniform ±half_width or truncated normal."""

    kind: str
    spread: float          # half width (uniform) or σ (normal), absolute
    truncation: float = 3.0

    @property
    def bound(self) -> float:
        """Largest |deviation| the distribution can draw."""
        return self.spread if self.kind == "uniform" else self.spread * self.truncation

    def deviation(self, unit_uniform):
        """Return the deviation for a uniform draw in [0, 1) (inverse transform: the same draw, any distribution)."""
        unit_uniform = np.asarray(unit_uniform, dtype=float)
        if self.kind == "uniform":
            return self.spread * (2.0 * unit_uniform - 1.0)
        from scipy.special import ndtr, ndtri   # here: only normal draws need it (0.3 s CPU of every start-up)

        low = ndtr(-self.truncation)
        return self.spread * ndtri(low + unit_uniform * (1.0 - 2.0 * low))


@dataclass(frozen=True)
class Realism:
    """Validated realism settings (module docstring). The default is the exact model."""

    seed: int = 0
    noise_std: float = 0.0
    quantization: float = 0.0
    delay: int = 0
    lag: float = 0.0
    rate_limit: float = math.inf
    deadband: float = 0.0
    uncertainty: dict = field(default_factory=dict)   # key of UNCERTAIN_KEYS -> Distribution
    groups: dict = field(default_factory=dict)        # name -> (constants, Distribution of the relative δ)
    correlation: tuple = ()                           # the groups' correlation matrix (sorted names), rows
    profile_nominal: dict = field(default_factory=dict)   # drawn PROFILE_KEYS entry -> the file's final value

    @property
    def group_names(self) -> tuple:
        """Return the groups in the order of their draws (sorted by name)."""
        return tuple(sorted(self.groups))

    @property
    def has_sensor(self) -> bool:
        return self.noise_std > 0.0 or self.quantization > 0.0 or self.delay > 0

    @property
    def has_actuator(self) -> bool:
        return self.lag > 0.0 or math.isfinite(self.rate_limit) or self.deadband > 0.0

    @property
    def band_floor(self) -> float:
        """
        Return the narrowest settling/recovery band (°C) the sensor can verify.

        2σ of its reading error, the noise σ and the quantisation's q/√12 (metrics module docstring); 0 for an exact
        sensor (the thesis' band).
        """
        return 2.0 * math.hypot(self.noise_std, self.quantization / math.sqrt(12.0))

    def spec(self) -> dict:
        """Return the settings as an experiment file's `realism` mapping."""
        uncertainty = {}
        for key, dist in self.uncertainty.items():
            entry = {"distribution": dist.kind, "half_width" if dist.kind == "uniform" else "std": dist.spread}
            if dist.kind == "normal":
                entry["truncation"] = dist.truncation
            uncertainty[key] = entry
        groups = {name: {"constants": list(constants), "distribution": dist.kind, "fraction": dist.spread}
                  | ({"truncation": dist.truncation} if dist.kind == "normal" else {})
                  for name, (constants, dist) in self.groups.items()}
        names = self.group_names
        correlations = [[names[i], names[j], self.correlation[i][j]] for i in range(len(names))
                        for j in range(i + 1, len(names)) if self.correlation[i][j] != 0.0]
        return {"seed": self.seed, "sensor": {"noise_std": self.noise_std, "quantization": self.quantization,
                                              "delay": self.delay},
                "actuator": {"lag": self.lag, "rate_limit": self.rate_limit, "deadband": self.deadband},
                "uncertainty": uncertainty, "groups": groups, "correlations": correlations}


def _number(value, key, *, nonnegative=True, allow_inf=False) -> float:
    """Return a number (finite unless allow_inf), >= 0 when nonnegative, as a float."""
    kind = "number" if allow_inf else "finite number"
    given = number(value, key, f"a {'non-negative ' if nonnegative else ''}{kind}", allow_inf=allow_inf)
    if nonnegative and given < 0:
        fail(key, "a non-negative number", value)
    return given


def _quantization(value, key) -> float:
    """Return a sensor resolution: 0 (none) or at least MIN_QUANTIZATION."""
    value = _number(value, key)
    if 0.0 < value < MIN_QUANTIZATION:
        fail(key, f"0 (none) or a resolution of at least {MIN_QUANTIZATION:g} °C", value)
    return value


def _mapping(value, key, allowed) -> dict:
    """Return an optional mapping (None: empty) of the ``allowed`` keys."""
    return {} if value is None else mapping(value, key, allowed)


def _distribution(spec, name: str, nominal: float) -> Distribution:
    key = f"realism.uncertainty.{name}"
    if not isinstance(spec, dict) or "distribution" not in spec:
        fail(key, f"a mapping with 'distribution' (one of {list(DISTRIBUTIONS)})", spec)
    kind = spec["distribution"]
    if kind not in DISTRIBUTIONS:
        fail(f"{key}.distribution", f"one of {list(DISTRIBUTIONS)}", kind)
    _mapping(spec, key, DISTRIBUTION_KEYS[kind])
    absolute = "half_width" if kind == "uniform" else "std"
    given = [name for name in ("fraction", absolute) if name in spec]
    if len(given) != 1:
        fail(key, f"exactly one of 'fraction' (relative) or '{absolute}' (absolute)",
             sorted(k for k in spec if k != "distribution"))
    amount = _number(spec[given[0]], f"{key}.{given[0]}")
    spread = amount * abs(nominal) if given[0] == "fraction" else amount
    truncation = 3.0
    if kind == "normal":
        truncation = _number(spec.get("truncation", 3.0), f"{key}.truncation", allow_inf=True)
        if not (math.isfinite(truncation) and truncation > 0):
            fail(f"{key}.truncation", "a finite number of σ > 0 (an untruncated normal can draw any value, a "
                 "non-physical one among them)", truncation)
    dist = Distribution(kind, spread, truncation)
    low, high = nominal - dist.bound, nominal + dist.bound
    if name in STATE_KEYS[:2]:
        if low < 0:
            raise SettingError(f"{key}: can draw {low:g}, a negative concentration (nominal {nominal:g}, "
                               f"largest deviation {dist.bound:g})")
    elif name in MODEL_CONSTANTS and dist.bound >= abs(nominal):
        raise SettingError(f"{key}: can draw {low if nominal > 0 else high:g}, zero or the other sign of the "
                           f"nominal {nominal:g} (non-physical): the largest deviation {dist.bound:g} must stay "
                           f"below {abs(nominal):g}")
    return dist


def _distribution_of(spec, key: str) -> tuple[str, float, float]:
    """kind, fraction and truncation of a group's factor (relative only)."""
    kind = spec.get("distribution")
    if kind not in DISTRIBUTIONS:
        fail(f"{key}.distribution", f"one of {list(DISTRIBUTIONS)}", kind)
    if "fraction" not in spec:
        raise SettingError(f"{key}.fraction: expected the relative spread of the shared factor (required)")
    fraction = _number(spec["fraction"], f"{key}.fraction")
    truncation = _number(spec.get("truncation", 3.0), f"{key}.truncation", allow_inf=True)
    if kind == "uniform" and "truncation" in spec:
        raise SettingError(f"{key}.truncation: only a normal factor is truncated")
    if not (math.isfinite(truncation) and truncation > 0):
        fail(f"{key}.truncation", "a finite number of σ > 0", truncation)
    return kind, fraction, truncation


def _groups(spec, uncertainty: dict) -> dict:
    """Return the `groups` mapping: name -> (constants, Distribution of δ); every constant in one place only."""
    spec = _mapping(spec, "realism.groups", spec or ())
    groups, owner = {}, {}
    for name, entry in spec.items():
        key = f"realism.groups.{name}"
        entry = _mapping(entry, key, GROUP_KEYS)
        constants = entry.get("constants")
        if not (isinstance(constants, list) and constants and all(isinstance(c, str) for c in constants)):
            fail(f"{key}.constants", "a list of model constants", constants)
        for constant in constants:
            if constant not in MODEL_CONSTANTS:
                raise SettingError(f"{key}.constants: {constant!r} is not a model constant; expected some of "
                                   f"{list(MODEL_CONSTANTS)}")
            if constant in uncertainty or constant in owner:
                where = "realism.uncertainty" if constant in uncertainty else f"realism.groups.{owner[constant]}"
                raise SettingError(f"{key}.constants: {constant} is uncertain in {where} already")
            owner[constant] = name
        kind, fraction, truncation = _distribution_of(entry, key)
        dist = Distribution(kind, fraction, truncation)
        if dist.bound >= 1.0:
            raise SettingError(f"{key}: the factor 1 + δ can reach {1.0 - dist.bound:g}, zero or the other sign "
                               f"(non-physical): the largest |δ| {dist.bound:g} must stay below 1")
        groups[name] = (tuple(constants), dist)
    return groups


def _correlation(spec, groups: dict) -> tuple:
    """Return the correlation matrix of the groups (sorted by name) from [[group, group, ρ], ...]; positive definite."""
    names = sorted(groups)
    matrix = np.eye(len(names))
    if spec is None:
        return tuple(map(tuple, matrix))
    if not isinstance(spec, list):
        fail("realism.correlations", "a list of [group, group, rho]", spec)
    for entry in spec:
        if not (isinstance(entry, list) and len(entry) == 3 and entry[0] in groups and entry[1] in groups
                and entry[0] != entry[1]):
            fail("realism.correlations", f"[group, group, rho] of two groups of {names}", entry)
        rho = _number(entry[2], "realism.correlations", nonnegative=False)
        if not abs(rho) < 1.0:
            fail("realism.correlations", "|rho| < 1", entry)
        i, j = names.index(entry[0]), names.index(entry[1])
        matrix[i, j] = matrix[j, i] = rho
    if len(names) and np.min(np.linalg.eigvalsh(matrix)) <= 0.0:
        raise SettingError(f"realism.correlations: the groups' correlation matrix {matrix.tolist()} is not "
                           "positive definite")
    return tuple(map(tuple, matrix))


def realism_from_spec(spec, reactor: ReactorParameters, initial_state, profile_values=None) -> Realism:
    """
    Validate an experiment's `realism` mapping; a SettingError names the bad key (prefix "realism.").

    ``profile_values``: the nominal final value of each PROFILE_KEYS entry whose profile is a step (the others
    cannot be drawn).
    """
    spec = _mapping(spec, "realism", REALISM_KEYS)
    seed = integer(spec.get("seed", 0), "realism.seed", "an integer >= 0", low=0)
    sensor = _mapping(spec.get("sensor"), "realism.sensor", SENSOR_KEYS)
    noise_std = _number(sensor.get("noise_std", 0.0), "realism.sensor.noise_std")
    quantization = _quantization(sensor.get("quantization", 0.0), "realism.sensor.quantization")
    delay = integer(sensor.get("delay", 0), "realism.sensor.delay", DELAY_EXPECTED, low=0)
    actuator = _mapping(spec.get("actuator"), "realism.actuator", ACTUATOR_KEYS)
    lag = _number(actuator.get("lag", 0.0), "realism.actuator.lag")
    rate_limit = _number(actuator.get("rate_limit", math.inf), "realism.actuator.rate_limit", allow_inf=True)
    if not rate_limit > 0:
        fail("realism.actuator.rate_limit", "a number > 0 (.inf: none)", rate_limit)
    deadband = _number(actuator.get("deadband", 0.0), "realism.actuator.deadband")
    if not deadband < 1.0:
        fail("realism.actuator.deadband", DEADBAND_EXPECTED, deadband)
    uncertainty_spec = _mapping(spec.get("uncertainty"), "realism.uncertainty", UNCERTAIN_KEYS)
    nominal = reactor.as_dict() | dict(zip(STATE_KEYS, initial_state)) | dict(profile_values or {})
    for key in PROFILE_KEYS:
        if key in uncertainty_spec and key not in nominal:
            raise SettingError(f"realism.uncertainty.{key}: needs a step {key.split('.')[0]} profile (its final "
                               "value is what is drawn)")
    uncertainty = {key: _distribution(uncertainty_spec[key], key, float(nominal[key]))
                   for key in UNCERTAIN_KEYS if key in uncertainty_spec}
    groups = _groups(spec.get("groups"), uncertainty)
    correlation = _correlation(spec.get("correlations"), groups)
    return Realism(seed=seed, noise_std=noise_std, quantization=quantization, delay=delay, lag=lag,
                   rate_limit=rate_limit, deadband=deadband, uncertainty=uncertainty, groups=groups,
                   correlation=correlation,
                   profile_nominal={key: float(nominal[key]) for key in PROFILE_KEYS if key in uncertainty})


def setting_error(name: str, value) -> str:
    """Why a run-time change of a sensor/actuator setting (node parameter) is refused; "" when it is valid."""
    try:
        if name == "delay":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                return f"expected {DELAY_EXPECTED}"
        elif name == "rate_limit":
            if not _number(value, name, allow_inf=True) > 0:
                return "expected a number > 0 (inf: none)"
        elif name == "quantization":
            _quantization(value, name)
        elif name == "deadband":
            if not _number(value, name) < 1.0:
                return f"expected {DEADBAND_EXPECTED}"
        else:
            _number(value, name)
    except SettingError as error:
        return str(error).split(": ", 1)[1]
    return ""


@dataclass
class ScenarioBatch:
    """The sampled plants of some sample indices: per-lane model constants and initial states."""

    indices: np.ndarray
    plant: np.ndarray                   # (n, PLANT_COLUMNS) plant rows (reactor_sim.plant.model)
    initial_state: np.ndarray           # (n, 3)
    profile_finals: dict = field(default_factory=dict)   # drawn PROFILE_KEYS entry -> (n,) final values

    def constant(self, name: str) -> np.ndarray:
        """One model constant of every plant, shape (n,)."""
        return self.plant[:, MODEL_CONSTANTS.index(name)]

    def lanes(self, lanes: slice) -> ScenarioBatch:
        """Return the plants of a slice of the lanes."""
        return ScenarioBatch(indices=self.indices[lanes], plant=self.plant[lanes],
                             initial_state=self.initial_state[lanes],
                             profile_finals={key: values[lanes] for key, values in self.profile_finals.items()})


def _unit_draws(seed: int, index: int) -> np.ndarray:
    """One uniform per UNCERTAIN_KEYS entry for sample ``index``, from the generator of (seed, 0, index)."""
    return np.random.default_rng([seed, PLANT_STREAM, int(index)]).random(len(UNCERTAIN_KEYS))


def scenario_draws(realism: Realism, reactor: ReactorParameters, initial_state, indices) -> ScenarioBatch:
    """
    Return the plants of samples ``indices``.

    Each draws from (seed, index) alone, every key whether uncertain or not, so a plant does not change when the study
    is split differently or another constant becomes uncertain.
    """
    indices = np.asarray(indices, dtype=np.int64)
    units = np.array([_unit_draws(realism.seed, i) for i in indices]).reshape(len(indices), len(UNCERTAIN_KEYS))
    plant = np.tile(reactor.row, (len(indices), 1))
    for column, key in enumerate(MODEL_CONSTANTS):
        if key in realism.uncertainty:
            plant[:, column] = plant[:, column] + realism.uncertainty[key].deviation(units[:, column])
    state = np.tile(np.asarray(initial_state, dtype=float), (len(indices), 1))
    for j, key in enumerate(STATE_KEYS):
        if key in realism.uncertainty:
            state[:, j] = state[:, j] + realism.uncertainty[key].deviation(units[:, len(MODEL_CONSTANTS) + j])
    finals = {}
    for j, key in enumerate(PROFILE_KEYS):
        if key in realism.uncertainty:
            column = len(MODEL_CONSTANTS) + len(STATE_KEYS) + j
            finals[key] = realism.profile_nominal[key] + realism.uncertainty[key].deviation(units[:, column])
    if realism.groups:
        deviations = group_deviations(realism, indices)
        for g, name in enumerate(realism.group_names):
            for constant in realism.groups[name][0]:
                column = MODEL_CONSTANTS.index(constant)
                plant[:, column] = plant[:, column] * (1.0 + deviations[:, g])
    return ScenarioBatch(indices=indices, plant=plant, initial_state=state, profile_finals=finals)


def group_deviations(realism: Realism, indices) -> np.ndarray:
    """
    δ of every group (columns in sorted-name order) for the plants ``indices``.

    Correlated standard normals from the generator of (seed, 2, index), Φ to uniforms, each group's inverse CDF (a
    Gaussian copula).
    """
    from scipy.special import ndtr   # here: only grouped draws need it (0.3 s CPU of every start-up)

    names = realism.group_names
    normals = np.array([np.random.default_rng([realism.seed, GROUP_STREAM, int(i)]).standard_normal(len(names))
                        for i in indices]).reshape(len(indices), len(names))
    correlated = normals @ np.linalg.cholesky(np.array(realism.correlation)).T
    return np.column_stack([realism.groups[name][1].deviation(ndtr(correlated[:, g]))
                            for g, name in enumerate(names)]) if names else np.empty((len(indices), 0))


def noise_stream(seed: int, index: int, samples: int, out=None) -> np.ndarray:
    """
    Return the first ``samples`` standard normal draws of plant ``index``'s sensor noise (stream (seed, 1, index)).

    A numpy Generator draws the same sequence however the calls are split, so a node drawing sample by
    sample gets the numbers an offline run draws at once. ``out``: an array of ``samples`` to draw into.
    """
    generator = np.random.default_rng([seed, NOISE_STREAM, int(index)])
    return generator.standard_normal(samples) if out is None else generator.standard_normal(out=out)


def noise_matrix(seed: int, indices, samples: int) -> np.ndarray:
    """Noise streams of ``indices`` as an array (n, samples): a lane's row for the closed loop over lanes."""
    indices = np.asarray(indices)
    matrix = np.empty((len(indices), samples))
    for row, index in zip(matrix, indices):
        noise_stream(seed, index, samples, out=row)
    return matrix
