"""base.validation.as_int: integers in, Python ints out, a named error otherwise."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.base import validation
from pikempc.base.validation import as_int


@pytest.mark.parametrize("value", [0, 3, np.int64(3), np.int8(3), np.uint16(3), 3.0, np.float32(3.0), np.float64(3.0)])
def test_integers_and_integral_floats_are_accepted(value):
    out = as_int(value, "n")
    assert out == int(value) and type(out) is int


def test_large_integers_stay_exact():
    assert as_int(2**70, "n") == 2**70


@pytest.mark.parametrize("value", [True, False, np.bool_(True), "3", b"3", 2.5, np.float64(0.1), np.nan, np.inf, -np.inf, None, [3], np.array([3]), 3 + 0j])
def test_non_integers_are_rejected(value):
    with pytest.raises(pk.ValidationError) as err:
        as_int(value, "n_steps")
    assert str(err.value) == f"n_steps: expected a non-negative integer, got {value!r}"


def test_validation_error_is_also_a_value_error():
    with pytest.raises(ValueError):
        as_int("x", "n")


@pytest.mark.parametrize(
    "value, minimum, maximum, message",
    [
        (-1, 0, None, "n: expected a non-negative integer, got -1"),
        (0, 1, None, "n: expected a positive integer, got 0"),
        (np.int64(0), 1, None, f"n: expected a positive integer, got {np.int64(0)!r}"),
        (6, 1, 5, "n: expected an integer >= 1 and <= 5, got 6"),
        (6.0, 1, 5, "n: expected an integer >= 1 and <= 5, got 6.0"),
        (2.5, 1, 5, "n: expected an integer >= 1 and <= 5, got 2.5"),
        (6, None, 5, "n: expected an integer <= 5, got 6"),
    ],
)
def test_out_of_range_values_name_the_bounds(value, minimum, maximum, message):
    with pytest.raises(pk.ValidationError) as err:
        as_int(value, "n", minimum=minimum, maximum=maximum)
    assert str(err.value) == message


@pytest.mark.parametrize("value, minimum, maximum", [(1, 1, None), (5, 1, 5), (5.0, 5, 5), (-3, None, None), (-3, -3, 0)])
def test_bounds_are_inclusive_and_optional(value, minimum, maximum):
    assert as_int(value, "n", minimum=minimum, maximum=maximum) == int(value)


def test_as_int_is_exported():
    assert "as_int" in validation.__all__
