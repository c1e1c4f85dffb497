"""
Check a setting's value: one error type and one message form.

The settings are an experiment file's and its sections' (realism, cascade, NMPC). Every refusal is a
SettingError whose message is ``<key>: expected <what>, got <value>`` (``problem``), the key dotted from the
section down (``realism.sensor.noise_std``), the value as given (its repr, cut beyond 80 characters). An
experiment file's errors add the file in front (reactor_control.loop.experiment.ExperimentError). A YAML
number is an int or a float, never a bool; an int beyond the float range is no number.
"""
from __future__ import annotations

import math

#: a value's repr beyond this many characters is cut in a message
SHOWN_CHARACTERS = 80


class SettingError(ValueError):
    """A setting that cannot be used; the message is ``<key>: expected <what>, got <value>`` (module docstring)."""


def shown(value) -> str:
    """Quote a value as a message does: its repr, cut beyond SHOWN_CHARACTERS."""
    text = repr(value)
    return text if len(text) <= SHOWN_CHARACTERS else f"{text[:60]}... ({len(text)} characters)"


def problem(key: str, expected: str, got) -> str:
    """Write the one message form: ``<key>: expected <expected>, got <value>``."""
    return f"{key}: expected {expected}, got {shown(got)}"


def fail(key: str, expected: str, got):
    """Refuse ``got`` for ``key``: raise SettingError(problem(key, expected, got))."""
    raise SettingError(problem(key, expected, got))


def is_number(value) -> bool:
    """Tell whether the value is an int or a float, not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def as_float(value) -> float:
    """Return a number as a float; NaN for anything else, or for an int beyond the float range."""
    if not is_number(value):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def is_finite(value) -> bool:
    """Tell whether the value is a finite number."""
    return math.isfinite(as_float(value))


def number(value, key: str, expected: str, *, low: float = -math.inf, above: bool = False,
           allow_inf: bool = False) -> float:
    """Return the value as a float: a number, finite unless ``allow_inf``, >= low (> low if ``above``)."""
    given = as_float(value)
    if math.isnan(given) or (math.isinf(given) and not allow_inf) or given < low or (above and given == low):
        fail(key, expected, value)
    return given


def integer(value, key: str, expected: str, *, low: float = -math.inf, high: float = math.inf) -> int:
    """Return the value when it is an int (not a bool) in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        fail(key, expected, value)
    return value


def mapping(value, key: str, allowed=None, required=()) -> dict:
    """
    Return the value when it is a mapping with string keys, each of ``allowed`` (None: any), ``required`` in it.

    ``key`` is the mapping's own ("" at the top level of a file); a missing required key is named alone.
    """
    if not isinstance(value, dict):
        fail(key or "<top level>", "a mapping", value)
    prefix = f"{key}." if key else ""
    for name in value:
        if not isinstance(name, str):
            raise SettingError(f"{prefix}{name!r}: expected a key that is a string, got {type(name).__name__} "
                               f"{name!r}")
    if allowed is not None:
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            raise SettingError(f"{prefix}{unknown[0]}: unknown key; expected one of {sorted(allowed)}")
    for name in sorted(required):
        if name not in value:
            fail(name, "a value (required key missing)", None)
    return value
