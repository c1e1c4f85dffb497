"""
The plant's constants as plain data: the reactor's (thesis Table 5.1), the valve's range, the yield problem's size.

Nothing here imports numpy or numba, so the interface table (reactor_control.loop.interface) and the laws' settings
read them without the compiled model (reactor_sim.plant.model, which uses them). numpy is imported by the first
``ReactorParameters.row``, the plant row the compiled model reads.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from functools import cached_property

CELSIUS = "celsius"
KELVIN = "kelvin"
ARRHENIUS_UNITS = (CELSIUS, KELVIN)
#: the valve's range: u = 0 is full cooling, u = 1 full steam heating (the actuator saturates onto it).
U_MIN, U_MAX = 0.0, 1.0
#: the most collocation intervals of one NLP (optimize --intervals, the NMPC's moves up to the batch end): one
#: of 1000 builds in about 10 s on a loaded 2-core machine and stays under 100 MB; 72 000 (an NMPC period of h)
#: built for minutes, growing without bound
MAX_INTERVALS = 1000


@dataclass(frozen=True)
class ReactorParameters:
    """
    Model constants (thesis Table 5.1 and appendix A ``BatchReactor``).

    ``gamma2`` is 83.6 as in the appendix code (Table 5.1 prints 86.6). ``arrhenius_unit`` selects the
    temperature inside exp(-E/(R·T)): "celsius" as the thesis code does (reactions practically frozen),
    or "kelvin", the physically consistent form.
    """

    a10: float = 1.1
    a20: float = 172.2
    e1: float = 20900.0
    e2: float = 41800.0
    r: float = 8.3143
    gamma1: float = 41.8
    gamma2: float = 83.6
    alpha1: float = 4.3145
    alpha2: float = -0.1099
    beta1: float = 1.4962
    beta2: float = 0.0515
    arrhenius_unit: str = CELSIUS

    def __post_init__(self):
        if self.arrhenius_unit not in ARRHENIUS_UNITS:
            raise ValueError(f"arrhenius_unit must be one of {ARRHENIUS_UNITS}, got {self.arrhenius_unit!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != "arrhenius_unit" and not math.isfinite(value):
                raise ValueError(f"reactor parameter {f.name} must be finite, got {value!r}")

    def as_dict(self) -> dict:
        return asdict(self)

    @cached_property
    def row(self):
        """Return the constants as the plant's row, columns PLANT_* of reactor_sim.plant.model (the compiled model)."""
        import numpy as np

        constants = [getattr(self, name) for name in self.field_names() if name != "arrhenius_unit"]
        return np.array(constants + [1.0 if self.arrhenius_unit == KELVIN else 0.0], dtype=np.float64)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))
