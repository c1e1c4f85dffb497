"""Realism of an experiment: sensor noise, quantisation and delay; valve lag and rate limit; model uncertainty.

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
  uncertainty:                     # per model constant (ReactorParameters fields) and initial-state entry
    a10: {distribution: uniform, fraction: 0.1}               # nominal·(1 ± 0.1), uniform
    gamma1: {distribution: normal, fraction: 0.05, truncation: 3}   # σ = 5 % of nominal, cut at ±3σ
    initial_state.T: {distribution: uniform, half_width: 1.0}       # absolute spread, °C
```

A spread is relative (``fraction`` of the nominal value) or absolute (``half_width`` for uniform, ``std`` for
normal); a normal needs a finite ``truncation`` (in σ), so every distribution is bounded. A distribution whose
support reaches a value of the other sign than the nominal (or zero) would make a model constant non-physical
and is refused; concentrations must stay >= 0.

Draws depend only on (seed, sample index): plant i of a Monte Carlo study is the same plant whichever worker
draws it and however the study is split (``scenario_draws``). Sensor noise of plant i is the standard normal
stream ``noise_stream(seed, i)`` scaled by σ: stream 0 is the noise of a single run (`simulate`, the node
graph), so a lockstep graph run with noise equals the offline run bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from reactor_sim.core.model import ReactorParameters

REALISM_KEYS = {"seed", "sensor", "actuator", "uncertainty"}
SENSOR_KEYS = {"noise_std", "quantization", "delay"}
ACTUATOR_KEYS = {"lag", "rate_limit"}
DISTRIBUTIONS = ("uniform", "normal")
DISTRIBUTION_KEYS = {"uniform": {"distribution", "fraction", "half_width"},
                     "normal": {"distribution", "fraction", "std", "truncation"}}
MODEL_CONSTANTS = tuple(name for name in ReactorParameters.field_names() if name != "arrhenius_unit")
STATE_NAMES = ("C_A", "C_B", "T")
STATE_KEYS = tuple(f"initial_state.{name}" for name in STATE_NAMES)
UNCERTAIN_KEYS = MODEL_CONSTANTS + STATE_KEYS
PLANT_STREAM, NOISE_STREAM = 0, 1
#: the finest resolution, °C, of a quantising sensor (q·round(y/q) overflows for a subnormal q: every reading inf)
MIN_QUANTIZATION = 1e-9


class RealismError(ValueError):
    """A realism setting that cannot be used; the message names the key (experiment.py adds the file)."""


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
        """The deviation for a uniform draw in [0, 1) (inverse transform: the same draw, any distribution)."""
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
    uncertainty: dict = field(default_factory=dict)   # key of UNCERTAIN_KEYS -> Distribution

    @property
    def has_sensor(self) -> bool:
        return self.noise_std > 0.0 or self.quantization > 0.0 or self.delay > 0

    @property
    def has_actuator(self) -> bool:
        return self.lag > 0.0 or math.isfinite(self.rate_limit)

    @property
    def band_floor(self) -> float:
        """The narrowest settling/recovery band (°C) the sensor can verify: 2σ of its reading error, the noise
        σ and the quantisation's q/√12 (metrics module docstring); 0 for an exact sensor (the thesis' band)."""
        return 2.0 * math.hypot(self.noise_std, self.quantization / math.sqrt(12.0))

    def spec(self) -> dict:
        """The settings as an experiment file's `realism` mapping."""
        uncertainty = {}
        for key, dist in self.uncertainty.items():
            entry = {"distribution": dist.kind, "half_width" if dist.kind == "uniform" else "std": dist.spread}
            if dist.kind == "normal":
                entry["truncation"] = dist.truncation
            uncertainty[key] = entry
        return {"seed": self.seed, "sensor": {"noise_std": self.noise_std, "quantization": self.quantization,
                                              "delay": self.delay},
                "actuator": {"lag": self.lag, "rate_limit": self.rate_limit}, "uncertainty": uncertainty}


def _number(value, key, *, nonnegative=True, allow_inf=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) or (
            math.isinf(value) and not allow_inf):
        raise RealismError(f"{key}: expected a {'non-negative ' if nonnegative else ''}"
                           f"{'number' if allow_inf else 'finite number'}, got {value!r}")
    if nonnegative and value < 0:
        raise RealismError(f"{key}: expected a non-negative number, got {value!r}")
    return float(value)


def _quantization(value, key) -> float:
    """A sensor resolution: 0 (none) or at least MIN_QUANTIZATION."""
    value = _number(value, key)
    if 0.0 < value < MIN_QUANTIZATION:
        raise RealismError(f"{key}: expected 0 (none) or a resolution of at least {MIN_QUANTIZATION:g} °C, "
                           f"got {value!r}")
    return value


def _mapping(value, key, allowed) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise RealismError(f"{key}: expected a mapping, got {value!r}")
    unknown = sorted(set(value) - set(allowed), key=str)
    if unknown:
        raise RealismError(f"{key}.{unknown[0]}: unknown key; expected one of {sorted(allowed)}")
    return value


def _distribution(spec, name: str, nominal: float) -> Distribution:
    key = f"realism.uncertainty.{name}"
    if not isinstance(spec, dict) or "distribution" not in spec:
        raise RealismError(f"{key}: expected a mapping with 'distribution' (one of {list(DISTRIBUTIONS)}), "
                           f"got {spec!r}")
    kind = spec["distribution"]
    if kind not in DISTRIBUTIONS:
        raise RealismError(f"{key}.distribution: expected one of {list(DISTRIBUTIONS)}, got {kind!r}")
    _mapping(spec, key, DISTRIBUTION_KEYS[kind])
    absolute = "half_width" if kind == "uniform" else "std"
    given = [name for name in ("fraction", absolute) if name in spec]
    if len(given) != 1:
        raise RealismError(f"{key}: expected exactly one of 'fraction' (relative) or '{absolute}' (absolute), "
                           f"got {sorted(k for k in spec if k != 'distribution')}")
    amount = _number(spec[given[0]], f"{key}.{given[0]}")
    spread = amount * abs(nominal) if given[0] == "fraction" else amount
    truncation = 3.0
    if kind == "normal":
        truncation = _number(spec.get("truncation", 3.0), f"{key}.truncation", allow_inf=True)
        if not (math.isfinite(truncation) and truncation > 0):
            raise RealismError(f"{key}.truncation: expected a finite number of σ > 0 (an untruncated normal can "
                               f"draw any value, a non-physical one among them), got {truncation!r}")
    dist = Distribution(kind, spread, truncation)
    low, high = nominal - dist.bound, nominal + dist.bound
    if name in STATE_KEYS[:2]:
        if low < 0:
            raise RealismError(f"{key}: can draw {low:g}, a negative concentration (nominal {nominal:g}, "
                               f"largest deviation {dist.bound:g})")
    elif name in MODEL_CONSTANTS and dist.bound >= abs(nominal):
        raise RealismError(f"{key}: can draw {low if nominal > 0 else high:g}, zero or the other sign of the "
                           f"nominal {nominal:g} (non-physical): the largest deviation {dist.bound:g} must stay "
                           f"below {abs(nominal):g}")
    return dist


def realism_from_spec(spec, reactor: ReactorParameters, initial_state) -> Realism:
    """Validate an experiment's `realism` mapping; a RealismError names the bad key (prefix "realism.")."""
    spec = _mapping(spec, "realism", REALISM_KEYS)
    seed = spec.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RealismError(f"realism.seed: expected an integer >= 0, got {seed!r}")
    sensor = _mapping(spec.get("sensor"), "realism.sensor", SENSOR_KEYS)
    noise_std = _number(sensor.get("noise_std", 0.0), "realism.sensor.noise_std")
    quantization = _quantization(sensor.get("quantization", 0.0), "realism.sensor.quantization")
    delay = sensor.get("delay", 0)
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise RealismError(f"realism.sensor.delay: expected a whole number of samples >= 0, got {delay!r}")
    actuator = _mapping(spec.get("actuator"), "realism.actuator", ACTUATOR_KEYS)
    lag = _number(actuator.get("lag", 0.0), "realism.actuator.lag")
    rate_limit = _number(actuator.get("rate_limit", math.inf), "realism.actuator.rate_limit", allow_inf=True)
    if not rate_limit > 0:
        raise RealismError(f"realism.actuator.rate_limit: expected a number > 0 (.inf: none), got {rate_limit!r}")
    uncertainty_spec = _mapping(spec.get("uncertainty"), "realism.uncertainty", UNCERTAIN_KEYS)
    nominal = reactor.as_dict() | dict(zip(STATE_KEYS, initial_state))
    uncertainty = {key: _distribution(uncertainty_spec[key], key, float(nominal[key]))
                   for key in UNCERTAIN_KEYS if key in uncertainty_spec}
    return Realism(seed=seed, noise_std=noise_std, quantization=quantization, delay=delay, lag=lag,
                   rate_limit=rate_limit, uncertainty=uncertainty)


def setting_error(name: str, value) -> str:
    """Why a run-time change of a sensor/actuator setting (node parameter) is refused; "" when it is valid."""
    try:
        if name == "delay":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                return "expected a whole number of samples >= 0"
        elif name == "rate_limit":
            if not _number(value, name, allow_inf=True) > 0:
                return "expected a number > 0 (inf: none)"
        elif name == "quantization":
            _quantization(value, name)
        else:
            _number(value, name)
    except RealismError as error:
        return str(error).split(": ", 1)[1]
    return ""


@dataclass
class ScenarioBatch:
    """The sampled plants of some sample indices: per-lane model constants and initial states."""

    indices: np.ndarray
    plant: np.ndarray                   # (n, PLANT_COLUMNS) plant rows (reactor_sim.core.model)
    initial_state: np.ndarray           # (n, 3)

    def constant(self, name: str) -> np.ndarray:
        """One model constant of every plant, shape (n,)."""
        return self.plant[:, MODEL_CONSTANTS.index(name)]


def _unit_draws(seed: int, index: int) -> np.ndarray:
    """One uniform per UNCERTAIN_KEYS entry for sample ``index``, from the generator of (seed, 0, index)."""
    return np.random.default_rng([seed, PLANT_STREAM, int(index)]).random(len(UNCERTAIN_KEYS))


def scenario_draws(realism: Realism, reactor: ReactorParameters, initial_state, indices) -> ScenarioBatch:
    """The plants of samples ``indices``: each draws from (seed, index) alone, every key whether uncertain or
    not, so a plant does not change when the study is split differently or another constant becomes uncertain."""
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
    return ScenarioBatch(indices=indices, plant=plant, initial_state=state)


def noise_stream(seed: int, index: int, samples: int) -> np.ndarray:
    """The first ``samples`` standard normal draws of plant ``index``'s sensor noise (stream (seed, 1, index)).

    A numpy Generator draws the same sequence however the calls are split, so a node drawing sample by
    sample gets the numbers an offline run draws at once.
    """
    return np.random.default_rng([seed, NOISE_STREAM, int(index)]).standard_normal(samples)


def noise_matrix(seed: int, indices, samples: int) -> np.ndarray:
    """Noise streams of ``indices`` as an array (n, samples): a lane's row for the closed loop over lanes."""
    indices = np.asarray(indices)
    return np.stack([noise_stream(seed, i, samples) for i in indices]) if len(indices) else np.empty((0, samples))
