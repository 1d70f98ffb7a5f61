"""Argument checks at the API boundary: one home, one message format.

Every check raises ``cltex.InputError`` with the message ``name: expected ..., got ...``
(``name`` is the argument, field or key path the user wrote), and returns the value in the
type the kernels take. Kernels trust what these return.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

MAX_SIDE = 16384            # the largest image side any cltex call accepts


def fail(name: str, expected: str, got: str) -> InputError:
    """The one message format, ``InputError("name: expected EXPECTED, got GOT")``; ``got``
    is text the caller formats (``repr(value)``, ``"shape (2, 3)"``). Raise what it returns."""
    return InputError(f"{name}: expected {expected}, got {got}")


def choice(name: str, value, allowed):
    """``value`` if it is one of ``allowed`` (a sequence of strings)."""
    if not isinstance(value, str) or value not in allowed:
        raise fail(name, f"one of {', '.join(map(str, allowed))}", repr(value))
    return value


def number(name: str, value, lo=None, hi=None, *, lo_open: bool = False) -> float:
    """``value`` as a finite float in [lo, hi] (``lo_open``: (lo, hi]); bools and strings
    are refused (``True`` is not a number a user means, ``"2"`` is a parsing mistake)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise fail(name, "a number", repr(value))
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise fail(name, "a number", repr(value)) from None
    if not math.isfinite(v):
        raise fail(name, "a finite number", repr(value))
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise fail(name, f"a number {'>' if lo_open else '>='} {lo}", repr(value))
    if hi is not None and v > hi:
        raise fail(name, f"a number <= {hi}", repr(value))
    return v


def integer(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int in [lo, hi]: ints, integral floats and integral NumPy scalars
    pass; 2.5, "3", True and NaN do not."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise fail(name, "an integer", repr(value))
    if isinstance(value, (int, np.integer)):
        k = int(value)
    else:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise fail(name, "an integer", repr(value)) from None
        if not math.isfinite(v) or not v.is_integer():
            raise fail(name, "an integer", repr(value))
        k = int(v)
    if (lo is not None and k < lo) or (hi is not None and k > hi):
        span = f"{lo}..{hi}" if lo is not None and hi is not None else (
            f">= {lo}" if lo is not None else f"<= {hi}")
        raise fail(name, f"an integer {span}", repr(value))
    return k


def image_size(width, height=None, names=("width", "height")) -> tuple[int, int]:
    """(width, height) of an image, each 1..MAX_SIDE; ``height=None`` means square."""
    w = integer(names[0], width, 1, MAX_SIDE)
    return w, (w if height is None else integer(names[1], height, 1, MAX_SIDE))


def real_dtype(dtype, name: str = "dtype"):
    """The NumPy scalar type of a float32 or float64 ``dtype``."""
    try:
        real = np.dtype(dtype).type
    except TypeError:
        raise fail(name, "float32 or float64", repr(dtype)) from None
    if real not in (np.float32, np.float64):
        raise fail(name, "float32 or float64", np.dtype(dtype).name)
    return real


def boolean(name: str, value) -> bool:
    """``value`` if it is a bool (True / False, or a NumPy bool)."""
    if not isinstance(value, (bool, np.bool_)):
        raise fail(name, "true or false", repr(value))
    return bool(value)


def array(name: str, value, *, ndim=None, last=None, kinds: str = "fiub",
          finite: bool = True, min_size: int = 0) -> np.ndarray:
    """``value`` as an ndarray of a numeric kind (``kinds``: NumPy kind letters), with
    ``ndim`` dimensions (an int or a tuple of ints) and last axis ``last``, all finite.
    Returned without a copy where possible; callers cast to what their kernel takes."""
    arr = np.asarray(value) if not isinstance(value, np.ndarray) else value
    if arr.dtype.kind not in kinds:
        raise fail(name, "a numeric array", f"dtype {arr.dtype}")
    dims = (ndim,) if isinstance(ndim, int) else ndim
    if dims is not None and arr.ndim not in dims:
        want = " or ".join(f"{d}-d" for d in dims)
        raise fail(name, f"a {want} array", f"shape {arr.shape}")
    if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
        raise fail(name, f"shape (..., {last})", f"shape {arr.shape}")
    if arr.size < min_size:
        raise fail(name, f"at least {min_size} values", f"shape {arr.shape}")
    if finite and arr.dtype.kind in "fc" and arr.size and not np.isfinite(arr).all():
        raise fail(name, "finite values", "NaN or infinity")
    return arr
