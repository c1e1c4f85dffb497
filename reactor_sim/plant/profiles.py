"""
Setpoint and disturbance profiles: pure functions of time (scalar t or an array of t).

Each profile is a frozen dataclass built from a spec dict ``{"profile": NAME, field: value, ...}``, the
form used in experiment files and, flattened, as the setpoint/disturbance nodes' ROS parameters. numpy is
imported where a profile is built or evaluated, so the interface table reads the profiles' fields without it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields


class ProfileError(ValueError):
    """A profile spec that cannot be built: unknown profile or key, wrong type or value."""


@dataclass(frozen=True)
class Constant:
    value: float = 0.0

    def __call__(self, t):
        import numpy as np
        return np.full(np.shape(t), float(self.value)) if np.ndim(t) else float(self.value)


@dataclass(frozen=True)
class Step:
    """initial before ``time``, final from ``time`` on (the thesis' 25 → 50 °C step at t = 0)."""

    initial: float = 0.0
    final: float = 1.0
    time: float = 0.0

    def __call__(self, t):
        import numpy as np
        return _scalar_or_array(np.where(np.asarray(t) >= self.time, self.final, self.initial), t)


@dataclass(frozen=True)
class Schedule:
    """Piecewise constant: ``initial`` until the first [time, value] pair, then each value from its time."""

    steps: tuple = ()
    initial: float = 0.0

    def __post_init__(self):
        import numpy as np
        steps = tuple((float(time), float(value)) for time, value in self.steps)
        if any(b[0] <= a[0] for a, b in zip(steps, steps[1:])):
            raise ProfileError("schedule times must increase strictly")
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "_arrays", (np.array([s[0] for s in steps]),        # built once
                                             np.array([self.initial] + [s[1] for s in steps], dtype=float)))

    def __call__(self, t):
        import numpy as np
        times, values = self._arrays
        return _scalar_or_array(values[np.searchsorted(times, np.asarray(t), side="right")], t)


@dataclass(frozen=True)
class Exponential:
    """T_d(t) = offset + amplitude·exp(−rate·t), the optimal yield trajectory of eq. 3.20 by default."""

    offset: float = 54.0
    amplitude: float = 71.0
    rate: float = 25e-3

    def __call__(self, t):
        import numpy as np
        return self.offset + self.amplitude * np.exp(-self.rate * np.asarray(t, dtype=float)) \
            if np.ndim(t) else self.offset + self.amplitude * math.exp(-self.rate * t)


@dataclass(frozen=True)
class Table:
    """
    Piecewise linear through [time, value] ``points``, held constant before the first and after the last.

    The times are strictly increasing; e.g. the optimal temperature of ``reactor-sim optimize``.
    """

    points: tuple = ((0.0, 0.0),)

    def __post_init__(self):
        import numpy as np
        points = tuple((float(time), float(value)) for time, value in self.points)
        if not points:
            raise ProfileError("table needs at least one [time, value] point")
        if any(b[0] <= a[0] for a, b in zip(points, points[1:])):
            raise ProfileError("table times must increase strictly")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "_arrays", np.array(points).T)   # built once, not at every sample

    def __call__(self, t):
        import numpy as np
        times, values = self._arrays
        return _scalar_or_array(np.interp(np.asarray(t, dtype=float), times, values), t)


@dataclass(frozen=True)
class Pulse:
    """base, plus amplitude during [start, start + width)."""

    amplitude: float = 1.0
    start: float = 0.0
    width: float = 1.0
    base: float = 0.0

    def __call__(self, t):
        import numpy as np
        t = np.asarray(t)
        inside = (t >= self.start) & (t < self.start + self.width)
        return _scalar_or_array(np.where(inside, self.base + self.amplitude, self.base), t)


@dataclass(frozen=True)
class Ramp:
    """initial until start, then rising by slope per second, held once it reaches ``final`` (if set)."""

    slope: float = 0.01
    start: float = 0.0
    initial: float = 0.0
    final: float = math.inf

    def __call__(self, t):
        import numpy as np
        rise = self.slope * np.maximum(np.asarray(t, dtype=float) - self.start, 0.0)
        value = self.initial + rise
        bound = np.minimum if self.slope >= 0 else np.maximum
        return _scalar_or_array(bound(value, self.final) if math.isfinite(self.final) else value, t)


@dataclass(frozen=True)
class Sine:
    """offset + amplitude·sin(2π(t − start)/period + phase) from ``start`` on, offset before."""

    amplitude: float = 1.0
    period: float = 10.0
    phase: float = 0.0
    offset: float = 0.0
    start: float = 0.0

    def __post_init__(self):
        if not self.period > 0:
            raise ProfileError(f"sine period must be > 0, got {self.period}")

    def __call__(self, t):
        import numpy as np
        t = np.asarray(t, dtype=float)
        wave = self.offset + self.amplitude * np.sin(2.0 * np.pi * (t - self.start) / self.period + self.phase)
        return _scalar_or_array(np.where(t >= self.start, wave, self.offset), t)


@dataclass(frozen=True)
class Noise:
    """Seeded Gaussian noise held over intervals of ``interval`` s: value(t) depends on (seed, t) only."""

    std: float = 0.1
    mean: float = 0.0
    seed: int = 0
    interval: float = 0.05

    def __post_init__(self):
        if not self.interval > 0:
            raise ProfileError(f"noise interval must be > 0, got {self.interval}")
        if not self.std >= 0:
            raise ProfileError(f"noise std must be >= 0, got {self.std}")
        if not 0 <= self.seed < 2**63:
            raise ProfileError(f"noise seed must be in [0, 2**63 - 1] (a ROS integer parameter), got {self.seed}")

    def __call__(self, t):
        import numpy as np
        index = np.floor(np.asarray(t, dtype=float) / self.interval + 1e-9).astype(np.int64)
        draws = np.array([np.random.default_rng([int(self.seed), int(k) & 0xFFFFFFFF]).standard_normal()
                          for k in np.ravel(index)]).reshape(np.shape(index))
        return _scalar_or_array(self.mean + self.std * draws, t)


SETPOINT_PROFILES = {"constant": Constant, "step": Step, "schedule": Schedule, "exponential": Exponential,
                     "table": Table}
DISTURBANCE_PROFILES = {"constant": Constant, "step": Step, "schedule": Schedule, "table": Table, "pulse": Pulse,
                        "ramp": Ramp, "sine": Sine, "noise": Noise}
#: the fields that hold [time, value] pairs (flattened to [t0, v0, t1, v1, ...] as ROS parameters)
PAIR_FIELDS = ("steps", "points")
#: the most pairs a schedule or table holds (a profile node evaluates it for every sample it sends; 1 M pairs
#: sent 6 of 60 samples in 3 s); optimize writes at most 1001
MAX_PAIRS = 10_000


def _scalar_or_array(values, t):
    import numpy as np
    return values if np.ndim(t) else float(values)


def profile_from_spec(spec: dict, kinds: dict, what: str = "profile"):
    """Build a profile from ``{"profile": name, **fields}``; a ProfileError names the bad key."""
    if not isinstance(spec, dict):
        raise ProfileError(f"{what}: expected a mapping with a 'profile' key, got {type(spec).__name__}")
    name = spec.get("profile", "constant")
    if name not in kinds:
        raise ProfileError(f"{what}.profile: unknown profile {name!r}; expected one of {sorted(kinds)}")
    cls = kinds[name]
    allowed = {f.name: f for f in fields(cls)}
    values = {}
    for key, value in spec.items():
        if key == "profile":
            continue
        if key not in allowed:
            raise ProfileError(f"{what}.{key}: unknown key for profile {name!r}; expected one of {sorted(allowed)}")
        values[key] = _coerce(value, allowed[key], f"{what}.{key}")
    try:
        return cls(**values)
    except ProfileError as error:
        raise ProfileError(f"{what}: {error}") from None


def _float(value) -> float:
    """Return a number as a float; NaN for an integer beyond the float range (refused as not finite)."""
    try:
        return float(value)
    except OverflowError:
        return math.nan


def _coerce(value, spec_field, where):
    default = spec_field.default
    if spec_field.name in PAIR_FIELDS:
        if isinstance(value, (list, tuple)) and len(value) > MAX_PAIRS:
            raise ProfileError(f"{where}: expected at most {MAX_PAIRS} [time, value] pairs, got {len(value)}")
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(s, (list, tuple)) and len(s) == 2 and all(_is_number(v) for v in s) for s in value):
            raise ProfileError(f"{where}: expected a list of [time, value] pairs, got {value!r}")
        if not all(math.isfinite(_float(v)) for s in value for v in s):
            raise ProfileError(f"{where}: times and values must be finite, got {value!r}")
        return tuple(tuple(s) for s in value)
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProfileError(f"{where}: expected an integer, got {value!r}")
        return value
    if not _is_number(value):
        raise ProfileError(f"{where}: expected a number, got {value!r}")
    value = _float(value)
    if math.isnan(value) or (math.isinf(value) and not (isinstance(default, float) and math.isinf(default))):
        raise ProfileError(f"{where}: expected a finite number, got {value!r}")
    return value


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def spec_of(profile) -> dict:
    """Return the spec dict a profile was built from (inverse of profile_from_spec)."""
    kinds = {cls: name for name, cls in {**SETPOINT_PROFILES, **DISTURBANCE_PROFILES}.items()}
    spec = {"profile": kinds[type(profile)]}
    for f in fields(profile):
        value = getattr(profile, f.name)
        spec[f.name] = [list(s) for s in value] if f.name in PAIR_FIELDS else value
    return spec


__all__ = ["Constant", "Step", "Schedule", "Exponential", "Table", "Pulse", "Ramp", "Sine", "Noise", "ProfileError",
           "SETPOINT_PROFILES", "DISTURBANCE_PROFILES", "PAIR_FIELDS", "profile_from_spec", "spec_of"]
