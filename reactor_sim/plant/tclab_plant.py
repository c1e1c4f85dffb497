"""
The BYU Temperature Control Lab as a plant: the hardware or its emulator, through the `tclab` package (1.0).

The lab has two heaters and two thermistors on one board. Our loop measures T1 and drives heater 1 with
Q1 = 100·u (% of its power, u ∈ [0, 1] as the controller's output); heater 2, Q2 = 100·d, is the disturbance
(it heats T1 through the board, the lab's classic disturbance test). Three ways to run it:

- hardware (``hardware=True``): ``tclab.TCLab`` on a serial port (the Arduino sketch of the lab); real time only;
- emulator in real time: ``tclab.setup(connected=False, speedup=S)`` (``TCLabModel``, the package's lab clock
  runs S times wall time), the node reads T1 every h/S wall seconds;
- emulator in lockstep: ``TCLabModel(synced=False)`` advanced by ``update(t)`` to each sample time exactly,
  so a run is as fast as the loop allows and the same for the same seed.

The emulator's model is the package's (two heater states and two sensor states, Euler steps of at most 0.2 s,
readings quantised to 0.3223 °C with Gaussian noise σ = 0.043 °C from Python's ``random``, seeded here so that
a run repeats). Its ambient temperature is 21 °C in the package; ``ambient`` sets it and the starting
temperatures (the board at rest in a room at that temperature).

The package prints its version (and the board's port) on stdout when a lab opens and closes: the hardware's
lines go to stderr here, the emulator's nowhere, so a command's stdout (``--json``) stays its own. ``tclab`` is
imported only when a lab opens: nothing else needs it.
"""
from __future__ import annotations

import contextlib
import io
import random
import sys
from dataclasses import dataclass

#: heater power in % per unit of u (and of d for heater 2)
HEATER_PERCENT = 100.0


class LabError(ValueError):
    """A lab that cannot be opened (no tclab package, no board on the port, settings that do not fit)."""


@dataclass(frozen=True)
class LabSettings:
    """
    How to reach the lab.

    The hardware on ``port`` ('' = the first board found) or the emulator (``speedup``: lab seconds per wall second in
    real time; ``ambient``: °C; ``seed``: of the emulator's sensor noise).
    """

    hardware: bool = False
    port: str = ""
    speedup: float = 1.0
    ambient: float = 23.0
    seed: int = 0

    def problem(self, lockstep: bool) -> str | None:
        """Why these settings cannot run (None: they can)."""
        if self.hardware and lockstep:
            return "hardware=true: the real heater does not wait for the controller; run it in real time " \
                   "(lockstep:=false)"
        if self.hardware and self.speedup != 1.0:
            return f"speedup={self.speedup!r}: the real lab runs in real time (speedup 1)"
        if not self.speedup > 0:
            return f"speedup={self.speedup!r}: expected a number > 0"
        return None


class Lab:
    """One open lab: read T1, set the heaters, advance the emulator to a time (lockstep), close."""

    def __init__(self, settings: LabSettings, lockstep: bool):
        problem = settings.problem(lockstep)
        if problem:
            raise LabError(problem)
        try:
            import tclab
        except ImportError:
            raise LabError("the tclab package is not installed (pip install tclab)") from None
        self.settings = settings
        self.lockstep = lockstep
        with contextlib.redirect_stdout(sys.stderr if settings.hardware else io.StringIO()):
            if settings.hardware:
                try:
                    self.device = tclab.setup(connected=True)(port=settings.port)
                except (RuntimeError, OSError) as error:
                    raise LabError(f"no TCLab board{' on ' + settings.port if settings.port else ''}: "
                                   f"{error}") from None
            else:
                model = tclab.TCLabModel if lockstep else tclab.setup(connected=False, speedup=settings.speedup)
                self.device = model(synced=not lockstep)
                if lockstep:               # lab time is the sample time: from 0, not from the package's clock
                    self.device.tstart = self.device.tlast = 0.0
                self.device.Ta = settings.ambient
                # the board at rest in the room: heaters and sensors at the ambient temperature
                self.device._H1 = self.device._H2 = self.device._T1 = self.device._T2 = settings.ambient
                random.seed(settings.seed)
        self.heat(0.0, 0.0)

    def temperature(self) -> float:
        """T1 as the lab reads it, °C (the emulator: quantised, with its noise; one draw per call)."""
        return float(self.device.T1)

    def heat(self, u: float, d: float) -> None:
        """Heater 1 at 100·u %, heater 2 at 100·d % (each clipped to [0, 100] by the lab)."""
        self.device.Q1(HEATER_PERCENT * u)
        self.device.Q2(HEATER_PERCENT * d)

    def advance_to(self, t: float) -> None:
        """Lockstep emulator: integrate the lab's model to lab time t (s) with the heaters as set."""
        self.device.update(t)

    def close(self) -> None:
        """Both heaters off, the port closed."""
        with contextlib.redirect_stdout(sys.stderr if self.settings.hardware else io.StringIO()):
            self.device.close()
