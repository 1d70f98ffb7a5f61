"""cltex.checks, the one home of argument checks: every function, every bound, the whole
message of each refusal (``name: expected ..., got ...``) and the type of what passes."""

from __future__ import annotations

import numpy as np
import pytest

from cltex import checks
from cltex.errors import InputError


def refused(call, message: str):
    with pytest.raises(InputError) as info:
        call()
    assert str(info.value) == message
    return info.value


def test_fail_is_the_one_format():
    err = checks.fail("size", "an integer", "'x'")
    assert isinstance(err, InputError) and str(err) == "size: expected an integer, got 'x'"


def test_choice():
    assert checks.choice("f", "b", ("a", "b")) == "b"
    refused(lambda: checks.choice("f", "c", ("a", "b")), "f: expected one of a, b, got 'c'")
    refused(lambda: checks.choice("f", 1, ("a", "b")), "f: expected one of a, b, got 1")
    refused(lambda: checks.choice("f", None, ("a",)), "f: expected one of a, got None")


@pytest.mark.parametrize("value, want", [(2, 2.0), (2.5, 2.5), (np.float32(0.25), 0.25),
                                         (np.int64(-3), -3.0), (0, 0.0)])
def test_number_passes_finite_numbers_as_float(value, want):
    got = checks.number("x", value)
    assert type(got) is float and got == want


@pytest.mark.parametrize("value, message", [
    (True, "x: expected a number, got True"),
    (np.bool_(False), "x: expected a number, got np.False_"),
    ("2", "x: expected a number, got '2'"),
    (b"2", "x: expected a number, got b'2'"),
    (None, "x: expected a number, got None"),
    ([1], "x: expected a number, got [1]"),
    (float("nan"), "x: expected a finite number, got nan"),
    (float("inf"), "x: expected a finite number, got inf"),
    (-float("inf"), "x: expected a finite number, got -inf"),
])
def test_number_refuses(value, message):
    refused(lambda: checks.number("x", value), message)


def test_number_bounds_inclusive_and_open():
    assert checks.number("x", 0, 0) == 0.0 and checks.number("x", 1, 0, 1) == 1.0
    refused(lambda: checks.number("x", -0.5, 0), "x: expected a number >= 0, got -0.5")
    refused(lambda: checks.number("x", 1.5, 0, 1), "x: expected a number <= 1, got 1.5")
    refused(lambda: checks.number("x", 0, 0, lo_open=True), "x: expected a number > 0, got 0")
    assert checks.number("x", 1e-300, 0, lo_open=True) == 1e-300
    assert checks.number("x", -5, None, 0) == -5.0       # only an upper bound


@pytest.mark.parametrize("value, want", [(3, 3), (3.0, 3), (np.int32(7), 7), (np.float64(8.0), 8),
                                         (-2, -2), (2 ** 40, 2 ** 40)])
def test_integer_passes_whole_numbers_as_int(value, want):
    got = checks.integer("n", value)
    assert type(got) is int and got == want


@pytest.mark.parametrize("value, message", [
    (2.5, "n: expected an integer, got 2.5"),
    ("3", "n: expected an integer, got '3'"),
    (True, "n: expected an integer, got True"),
    (None, "n: expected an integer, got None"),
    (float("nan"), "n: expected an integer, got nan"),
    (float("inf"), "n: expected an integer, got inf"),
])
def test_integer_refuses(value, message):
    refused(lambda: checks.integer("n", value), message)


def test_integer_bounds():
    assert checks.integer("n", 1, 1, 4) == 1 and checks.integer("n", 4, 1, 4) == 4
    refused(lambda: checks.integer("n", 0, 1, 4), "n: expected an integer 1..4, got 0")
    refused(lambda: checks.integer("n", 5, 1, 4), "n: expected an integer 1..4, got 5")
    refused(lambda: checks.integer("n", -1, 0), "n: expected an integer >= 0, got -1")
    refused(lambda: checks.integer("n", 9, None, 8), "n: expected an integer <= 8, got 9")
    assert checks.integer("n", -7, None, 8) == -7


def test_image_size():
    assert checks.image_size(8) == (8, 8)
    assert checks.image_size(8, 3) == (8, 3)
    assert checks.image_size(checks.MAX_SIDE, 1) == (checks.MAX_SIDE, 1)
    refused(lambda: checks.image_size(0), f"width: expected an integer 1..{checks.MAX_SIDE}, got 0")
    refused(lambda: checks.image_size(4, checks.MAX_SIDE + 1),
            f"height: expected an integer 1..{checks.MAX_SIDE}, got {checks.MAX_SIDE + 1}")
    refused(lambda: checks.image_size(4, 2, names=("w", "h")) and checks.image_size(0, names=("w", "h")),
            f"w: expected an integer 1..{checks.MAX_SIDE}, got 0")


def test_real_dtype():
    assert checks.real_dtype(np.float32) is np.float32
    assert checks.real_dtype("float64") is np.float64
    assert checks.real_dtype(np.dtype("f4")) is np.float32
    refused(lambda: checks.real_dtype(np.int8), "dtype: expected float32 or float64, got int8")
    refused(lambda: checks.real_dtype(np.float16, "kind"), "kind: expected float32 or float64, got float16")
    refused(lambda: checks.real_dtype("nonsense"), "dtype: expected float32 or float64, got 'nonsense'")


def test_boolean():
    assert checks.boolean("b", True) is True and checks.boolean("b", np.bool_(False)) is False
    refused(lambda: checks.boolean("b", 1), "b: expected true or false, got 1")
    refused(lambda: checks.boolean("b", "yes"), "b: expected true or false, got 'yes'")


def test_array_passes_without_a_copy():
    a = np.arange(6.0).reshape(2, 3)
    assert checks.array("a", a, ndim=2, last=3) is a
    assert checks.array("a", [[1, 2]], ndim=(1, 2)).shape == (1, 2)
    ints = np.array([[np.iinfo(np.int64).max]])          # integers: no finiteness test
    assert checks.array("a", ints) is ints
    nan = np.array([np.nan])
    assert checks.array("a", nan, finite=False) is nan


def test_array_refusals():
    refused(lambda: checks.array("a", np.array(["x"])), "a: expected a numeric array, got dtype <U1")
    refused(lambda: checks.array("a", np.zeros((2, 2, 2)), ndim=2),
            "a: expected a 2-d array, got shape (2, 2, 2)")
    refused(lambda: checks.array("a", np.zeros(3), ndim=(2, 3)),
            "a: expected a 2-d or 3-d array, got shape (3,)")
    refused(lambda: checks.array("a", np.zeros((2, 4)), last=3),
            "a: expected shape (..., 3), got shape (2, 4)")
    refused(lambda: checks.array("a", np.float64(1.0), last=3),
            "a: expected shape (..., 3), got shape ()")
    refused(lambda: checks.array("a", np.zeros((0, 3)), min_size=1),
            "a: expected at least 1 values, got shape (0, 3)")
    refused(lambda: checks.array("a", np.array([1.0, np.inf])),
            "a: expected finite values, got NaN or infinity")
    refused(lambda: checks.array("a", np.array([np.nan + 0j])),       # complex: not "fiub"
            "a: expected a numeric array, got dtype complex128")
    refused(lambda: checks.array("a", np.array([np.nan + 0j]), kinds="fc"),
            "a: expected finite values, got NaN or infinity")
    refused(lambda: checks.array("a", np.zeros(2, bool), kinds="f"),
            "a: expected a numeric array, got dtype bool")


def test_array_edges():
    """Boundaries mutation testing found unpinned: an empty array passes by default, exactly
    ``min_size`` values pass, ``last`` is the last axis of a 3-d array, and a value float()
    cannot read is shown as it is."""
    empty = np.zeros(0)
    assert checks.array("a", empty) is empty
    assert checks.array("a", np.zeros(2), min_size=2).shape == (2,)
    assert checks.array("a", np.zeros((2, 3, 4)), last=4).shape == (2, 3, 4)
    refused(lambda: checks.array("a", np.zeros((2, 4, 3)), last=4),
            "a: expected shape (..., 4), got shape (2, 4, 3)")
    refused(lambda: checks.integer("n", [1]), "n: expected an integer, got [1]")
