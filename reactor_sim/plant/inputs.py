"""
The check of a plant's one-value inputs (control_input [u], disturbance [d]) before they reach the model.

A pure function of what a JointState carries (its names and positions): the plant node and the tclab node
take its verdict, count it on their diagnostics and decide what a refused value means for them (the plant
holds its last value, the lab ignores the message).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

TAKEN, MISNAMED, NON_FINITE, CLAMPED = "", "misnamed", "nonfinite", "clamped"


@dataclass(frozen=True)
class InputVerdict:
    """
    What an input is worth.

    ``value`` is the value to take (clamped into the bounds), None when the input is refused; ``kind`` is
    TAKEN, MISNAMED, NON_FINITE or CLAMPED; ``problem`` says what was wrong, in one line ('' when taken).
    """

    value: float | None
    kind: str = TAKEN
    problem: str = ""

    def counter(self, topic: str) -> str:
        """Return the diagnostics counter of a refused or clamped input of ``topic`` ('' for one taken as sent)."""
        if self.kind == CLAMPED:
            return f"clamped_{topic}"
        return f"rejected_{topic}_{self.kind}" if self.kind else ""


def check_input(topic: str, name: str, names: Sequence[str], positions: Sequence[float],
                bounds: tuple[float, float] | None = None) -> InputVerdict:
    """
    Return the verdict on one input of ``topic`` meant to be named [``name``].

    Refused: a JointState named otherwise (an unnamed one is taken as it is), or one whose positions are not
    one finite value. Outside ``bounds`` (low, high): clamped into them.
    """
    if names and list(names) != [name]:
        return InputVerdict(None, MISNAMED, f"{topic} named {list(names)}, expected [{name!r}]: ignored")
    value = positions[0] if len(positions) == 1 else math.nan
    if not math.isfinite(value):
        return InputVerdict(None, NON_FINITE, f"{topic} {list(positions)} is not one finite value")
    if bounds is not None and not bounds[0] <= value <= bounds[1]:
        low, high = bounds
        return InputVerdict(min(max(value, low), high), CLAMPED,
                            f"{topic} {name} = {value} outside [{low}, {high}]: clamped")
    return InputVerdict(value)
