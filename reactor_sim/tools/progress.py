"""
Progress of a long command on stderr.

Done/total, rate and ETA, e.g. ``run pid_setpoint  1840/4001 samples  412/s  ETA 5.2 s``.

On when stderr is a terminal (one line redrawn in place, at most every REDRAW_S), off otherwise unless asked:
REACTOR_SIM_PROGRESS=1 turns it on anywhere (then a line at the start and one per tenth of the work),
REACTOR_SIM_PROGRESS=0 off.
Never on stdout, so the --json of a command stays pure JSON. Used by `run` (lockstep), `tune`, `montecarlo`,
`optimize`, `lab-tune` and the benches.
"""
from __future__ import annotations

import os
import sys
import time

#: the environment variable that asks for progress (1) or refuses it (0) whatever stderr is
SWITCH = "REACTOR_SIM_PROGRESS"
#: the shortest time between two redraws on a terminal, s
REDRAW_S = 0.2
#: back to the start of the terminal's line and clear it
CLEAR_LINE = "\r\x1b[K"


def wanted(stream=None) -> bool:
    """Whether progress is shown on ``stream`` (default stderr): REACTOR_SIM_PROGRESS, else a terminal."""
    switch = os.environ.get(SWITCH, "").strip()
    if switch in ("0", "1"):
        return switch == "1"
    stream = stream or sys.stderr
    return hasattr(stream, "isatty") and stream.isatty()


def duration_text(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f"{minutes} min {seconds:02d} s" if minutes < 60 else f"{minutes // 60} h {minutes % 60:02d} min"


class Progress:
    """
    done/total of a unit of work with its rate and the ETA at that rate.

    update() with the count done so far, finish() at the end (also on leaving a ``with`` block).
    """

    def __init__(self, label: str, total: float, unit: str, stream=None, enabled: bool | None = None):
        self.label, self.total, self.unit = label, total, unit
        self.stream = stream or sys.stderr
        self.enabled = wanted(self.stream) if enabled is None else enabled
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.started = time.perf_counter()
        self.drawn_at = -REDRAW_S
        self.tenth = -1
        self.done = 0
        self.written = None       # the count of the last line written
        self.open = False

    def rate_and_eta(self) -> str:
        """'412/s  ETA 5.2 s  (4.4 s)': the rate so far, the time left at it, the time since the start."""
        elapsed = time.perf_counter() - self.started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 and self.total else None
        eta = "" if left is None or self.done >= self.total else f"  ETA {duration_text(left)}"
        return f"{rate:.3g}/s{eta}  ({duration_text(elapsed)})"

    def line(self) -> str:
        return f"{self.label}  {self.done:g}/{self.total:g} {self.unit}  {self.rate_and_eta()}"

    def update(self, done: float) -> None:
        self.done = done
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            if now - self.drawn_at >= REDRAW_S or done >= self.total:
                self.drawn_at = now
                self.stream.write(CLEAR_LINE + self.line())
                self.stream.flush()
                self.open, self.written = True, done
            return
        tenth = int(10 * done / self.total) if self.total else 10
        if tenth != self.tenth:
            self.tenth, self.written = tenth, done
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def finish(self) -> None:
        """
        Write the last state (unless written already) and close the line on a terminal.

        What follows starts on a line of its own.
        """
        if self.enabled and (self.open or (not self.tty and self.written not in (None, self.done))):
            self.stream.write((CLEAR_LINE if self.tty else "") + self.line() + "\n")
            self.stream.flush()
            self.open, self.written = False, self.done

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.finish()
