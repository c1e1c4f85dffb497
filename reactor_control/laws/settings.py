"""
What the control laws accept, as plain data: names, gains and their ranges, the cascade's and the NMPC's settings.

Nothing here imports numpy or numba, so the interface table (reactor_control.loop.interface) declares the nodes'
parameters from these without the compiled laws. Each gain's range is written once, in GAIN_LIMITS:
reactor_control.laws.controllers.gain_errors checks a Gains against it and the interface table gives the
controller node's gain parameters the same range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

from reactor_sim.checks import SettingError, fail, integer, is_finite, number
from reactor_sim.plant.plant_constants import MAX_INTERVALS

CONTROLLER_TYPES = ("pid", "npid", "tdof_npid")
FILTER_COEFFICIENT = "coefficient"
FILTER_TIME_CONSTANT = "time_constant"
DERIVATIVE_FILTERS = (FILTER_COEFFICIENT, FILTER_TIME_CONSTANT)
ANTI_WINDUP_NONE = "none"
ANTI_WINDUP_CLAMPING = "clamping"
ANTI_WINDUP_MODES = (ANTI_WINDUP_NONE, ANTI_WINDUP_CLAMPING)


@dataclass(frozen=True)
class Gains:
    """Controller gains (thesis Table 5.3). Each field is a float or an array of shape (n,)."""

    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    n: float = 10.0
    sigma: float = math.inf
    tf: float = 0.0
    gap: float = 0.0
    gap_filter: float = 0.0
    gap_kp: float = 0.0
    gap_ki: float = 0.0
    trip: float = 0.0
    trip_filter: float = 0.0
    trip_ki: float = 0.0
    trip_exit: float = 0.0

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.field_names()}


class GainLimit(NamedTuple):
    """
    The values a gain takes: from 0 (``above``: 0 itself refused) to ``high`` (None: no bound).

    ``finite``: an infinity is refused (σ = inf is the linear integral).
    """

    high: float | None = None
    above: bool = False
    finite: bool = True

    def expectation(self) -> str:
        """Return the range in words: 'finite and >= 0', 'in [0, 1]', '> 0' ..."""
        if self.high is not None:
            return f"in [0, {self.high:g}]"
        return ("finite and " if self.finite else "") + ("> 0" if self.above else ">= 0")


#: every gain's range (the setpoint weights α and β at most 1; the filter N and the NPID width σ above 0)
GAIN_LIMITS = {"kp": GainLimit(), "ki": GainLimit(), "kd": GainLimit(), "alpha": GainLimit(high=1.0),
               "beta": GainLimit(high=1.0), "n": GainLimit(above=True), "sigma": GainLimit(above=True, finite=False),
               "tf": GainLimit(), "gap": GainLimit(), "gap_filter": GainLimit(), "gap_kp": GainLimit(),
               "gap_ki": GainLimit(), "trip": GainLimit(), "trip_filter": GainLimit(), "trip_ki": GainLimit(),
               "trip_exit": GainLimit()}


#: Tyreus-Luyben rules of the relay autotuner (reactor_control.laws.relay.tyreus_luyben)
TYREUS_LUYBEN_RULES = {
    # rule: (Kp = Ku / factor, Ti = ti_factor·Pu, Td = Pu / td_divisor or no derivative)
    "pi": (3.2, 2.2, None),
    "pid": (2.2, 2.2, 6.3),
    "thesis": (3.2, 2.2, 6.3),
}


@dataclass(frozen=True)
class CascadeSettings:
    """The outer loop: the planned product C_B*(t) as [t, C_B] points, gain, limits and the analyser."""

    product_reference: tuple
    gain: float = 50.0
    max_trim: float = 10.0
    analyser_period: float = 60.0
    analyser_delay: float = 0.0
    analyser_noise: float = 0.0
    seed: int = 0

    def __post_init__(self):
        check_cascade_settings(self)
        object.__setattr__(self, "product_reference", tuple((float(t), float(c)) for t, c in self.product_reference))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def check_cascade_settings(settings: CascadeSettings) -> None:
    """Refuse unusable settings: a SettingError naming the field (reactor_sim.checks)."""
    points = settings.product_reference
    if not (isinstance(points, (list, tuple)) and points and all(
            isinstance(p, (list, tuple)) and len(p) == 2 and all(is_finite(v) for v in p) for p in points)):
        fail("product_reference", "a non-empty list of finite [time, C_B] pairs", points)
    if any(b[0] <= a[0] for a, b in zip(points, points[1:])):
        raise SettingError("product_reference: times must increase strictly")
    for name in ("gain", "max_trim", "analyser_delay", "analyser_noise"):
        number(getattr(settings, name), name, "a finite number >= 0", low=0.0)
    number(settings.analyser_period, "analyser_period", "a finite number > 0", low=0.0, above=True)
    integer(settings.seed, "seed", "an integer")


#: IPOPT counts its iterations in a C int
IPOPT_MAX_ITERATIONS = 2 ** 31 - 1


@dataclass(frozen=True)
class NMPCSettings:
    """The yield NMPC's settings (reactor_control.laws.nmpc): solve period, batch end, path limits, IPOPT's."""

    period: float = 60.0
    batch_end: float = 3600.0
    t_max: float = math.inf
    rate_limit: float = math.inf
    max_iterations: int = 100
    max_solve_time: float = 10.0
    safe_u: float = 0.0

    def __post_init__(self):
        check_nmpc_settings(self)


def check_nmpc_settings(settings: NMPCSettings) -> None:
    """Refuse unusable settings: a SettingError naming the field (reactor_sim.checks)."""
    for name in ("period", "batch_end", "max_solve_time"):
        number(getattr(settings, name), name, "a finite number > 0", low=0.0, above=True)
    if settings.batch_end / settings.period > MAX_INTERVALS:
        shortest = settings.batch_end / MAX_INTERVALS
        fail("period", f"at least batch_end / {MAX_INTERVALS} = {shortest:g} s (at most {MAX_INTERVALS} moves up to "
             "the batch end)", settings.period)
    for name in ("t_max", "rate_limit"):
        number(getattr(settings, name), name, "a number > 0 (inf: no limit)", low=0.0, above=True, allow_inf=True)
    integer(settings.max_iterations, "max_iterations", f"an integer in [1, {IPOPT_MAX_ITERATIONS}]", low=1,
            high=IPOPT_MAX_ITERATIONS)
    number(settings.safe_u, "safe_u", "a number in [0, 1]", low=0.0)
    if settings.safe_u > 1.0:
        fail("safe_u", "a number in [0, 1]", settings.safe_u)
