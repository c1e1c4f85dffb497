"""The check of a plant's one-value inputs (reactor_sim.plant.inputs), as the plant and tclab nodes take it."""
from __future__ import annotations

import math

import pytest

from reactor_sim.plant.inputs import CLAMPED, MISNAMED, NON_FINITE, TAKEN, check_input

pytestmark = pytest.mark.core

BOUNDS = (0.0, 1.0)


@pytest.mark.parametrize("names", [[], ["u"]])
def test_a_finite_value_within_the_bounds_is_taken_as_sent_named_or_not(names):
    verdict = check_input("control_input", "u", names, [0.25], BOUNDS)
    assert (verdict.value, verdict.kind, verdict.problem) == (0.25, TAKEN, "")
    assert verdict.counter("control_input") == ""


@pytest.mark.parametrize("names", [["d"], ["u", "d"], ["U"]])
def test_a_misnamed_input_is_refused_and_counted_as_misnamed(names):
    verdict = check_input("control_input", "u", names, [0.25], BOUNDS)
    assert verdict.value is None and verdict.kind == MISNAMED
    assert verdict.problem == f"control_input named {names}, expected ['u']: ignored"
    assert verdict.counter("control_input") == "rejected_control_input_misnamed"


@pytest.mark.parametrize("positions", [[math.nan], [math.inf], [-math.inf], [], [0.1, 0.2]])
def test_anything_but_one_finite_value_is_refused_as_non_finite(positions):
    verdict = check_input("disturbance", "d", ["d"], positions)
    assert verdict.value is None and verdict.kind == NON_FINITE
    assert verdict.problem == f"disturbance {positions} is not one finite value"
    assert verdict.counter("disturbance") == "rejected_disturbance_nonfinite"


@pytest.mark.parametrize("sent, taken", [(-0.5, 0.0), (1.5, 1.0), (1e300, 1.0)])
def test_a_value_outside_the_bounds_is_clamped_into_them_and_counted(sent, taken):
    verdict = check_input("control_input", "u", ["u"], [sent], BOUNDS)
    assert verdict.value == taken and verdict.kind == CLAMPED
    assert verdict.problem == f"control_input u = {sent} outside [0.0, 1.0]: clamped"
    assert verdict.counter("control_input") == "clamped_control_input"


def test_without_bounds_any_finite_value_is_taken():
    verdict = check_input("disturbance", "d", [], [-250.0])
    assert (verdict.value, verdict.kind) == (-250.0, TAKEN)
