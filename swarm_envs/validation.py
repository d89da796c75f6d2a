"""Checks of parameters and input arrays, with one form of message.

Each check takes the parameter's name and value and returns the value in its canonical
type (``float``, ``int``, ``str``, ``bool`` or a float64 array), or raises an error whose
message reads ``"<name> must be ..., got ..."``:

- a value of the wrong type (a bool, a string or None where a number belongs, a float
  where an integer belongs, a non-numeric array) raises :class:`ParameterTypeError`,
  which is both a ``TypeError`` and a ``ValueError``: the scenarios promise a
  ``ValueError`` for every bad parameter, the robot models and the world a ``TypeError``
  for a value that is not a number, and both hold;
- a value of the right type out of its range (zero where a length belongs, NaN, an
  unknown name) raises ``ValueError``.

A bool is never a number here (``True`` is an ``int`` to Python): a flag where a length
or a count belongs is always a mistake.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Integral, Real

import numpy as np

__all__ = [
    "ParameterTypeError",
    "bool_array",
    "choice",
    "flag",
    "integer",
    "positive",
    "real",
    "real_array",
]


class ParameterTypeError(TypeError, ValueError):
    """A parameter of the wrong type (see the module docstring)."""


def _got(value: object) -> str:
    """``value`` as the tail of a message: its type and repr (``float nan``, ``bool True``)."""
    return f"{type(value).__name__} {value!r}"


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    """``"> 0"``, ``">= 0"``, ``"<= 1"`` or ``"in (0, 1]"``."""
    def text(x: float) -> str:
        return f"{x:g}"
    if high == math.inf:
        return f"{'>' if low_open else '>='} {text(low)}"
    if low == -math.inf:
        return f"{'<' if high_open else '<='} {text(high)}"
    return f"in {'(' if low_open else '['}{text(low)}, {text(high)}{')' if high_open else ']'}"


def _is_bool(value: object) -> bool:
    return isinstance(value, (bool, np.bool_))


def real(name: str, value: object, *, low: float = -math.inf, high: float = math.inf,
         low_open: bool = False, high_open: bool = False, finite: bool = True) -> float:
    """``value`` as a float: a real number (not a bool), finite unless ``finite`` is False
    (never NaN), within ``[low, high]`` (``low_open``, ``high_open`` exclude the ends).

    Raises
    ------
    ParameterTypeError
        For anything but a real number.
    ValueError
        For NaN, an infinity where ``finite``, or a value out of the interval.
    """
    if _is_bool(value) or not isinstance(value, Real):
        raise ParameterTypeError(f"{name} must be a real number, got {_got(value)}")
    out = float(value)
    if math.isnan(out) or (finite and math.isinf(out)):
        raise ValueError(f"{name} must be {'finite' if finite else 'a number'}, got {out!r}")
    if (out < low or out > high or (low_open and out == low)
            or (high_open and out == high)):
        raise ValueError(f"{name} must be {_interval(low, high, low_open, high_open)}, "
                         f"got {out!r}")
    return out


def positive(name: str, value: object, *, high: float = math.inf,
             allow_inf: bool = False) -> float:
    """``value`` as a float in ``(0, high]``: a finite (or, with ``allow_inf``, possibly
    infinite) real number > 0; see :func:`real`."""
    return real(name, value, low=0.0, high=high, low_open=True, finite=not allow_inf)


def integer(name: str, value: object, *, low: int | None = None,
            high: int | None = None) -> int:
    """``value`` as an int: a Python or numpy integer (not a bool, not a float even if
    integral), within ``[low, high]``.

    Raises
    ------
    ParameterTypeError
        For anything but an integer.
    ValueError
        For a value out of the interval.
    """
    if _is_bool(value) or not isinstance(value, Integral):
        raise ParameterTypeError(f"{name} must be an integer, got {_got(value)}")
    out = int(value)
    lo = -math.inf if low is None else low
    hi = math.inf if high is None else high
    if out < lo or out > hi:
        raise ValueError(f"{name} must be {_interval(lo, hi, False, False)}, got {out}")
    return out


def choice(name: str, value: object, options: Sequence[str]) -> str:
    """``value`` if it is one of the strings ``options``.

    Raises
    ------
    ParameterTypeError
        For a value that is not a str.
    ValueError
        For a str that is not an option (the message lists them).
    """
    valid = ", ".join(repr(o) for o in options)
    if not isinstance(value, str):
        raise ParameterTypeError(f"{name} must be a str, one of {valid}, got {_got(value)}")
    if value not in options:
        raise ValueError(f"{name} must be one of {valid}, got {value!r}")
    return value


def flag(name: str, value: object) -> bool:
    """``value`` as a bool: True or False (Python's or numpy's), not a truthy number.

    Raises
    ------
    ParameterTypeError
        For anything else.
    """
    if not _is_bool(value):
        raise ParameterTypeError(f"{name} must be True or False, got {_got(value)}")
    return bool(value)


def _shape_text(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + \
        ("," if len(shape) == 1 else "") + ")"


def _check_shape(name: str, arr: np.ndarray, shape: Sequence[int | None]) -> None:
    if arr.ndim != len(shape) or any(s is not None and s != a
                                     for s, a in zip(shape, arr.shape, strict=True)):
        raise ValueError(f"{name} must have shape {_shape_text(shape)}, got {arr.shape}")


def real_array(name: str, value: object, shape: Sequence[int | None], *,
               row: str = "row") -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (``None`` matches any length);
    no copy where ``value`` already is one.

    Raises
    ------
    ParameterTypeError
        For an array that does not hold real numbers (bool, str, object dtypes).
    ValueError
        For another shape, or a non-finite entry (the message names the first ``row``
        that holds one, e.g. ``"u must be finite (robot 3 is not)"``).
    """
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise ParameterTypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    _check_shape(name, arr, shape)
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr)
    if not finite.all():
        bad = int(np.flatnonzero(~finite.reshape(arr.shape[0], -1).all(axis=1))[0]) \
            if arr.ndim else 0
        raise ValueError(f"{name} must be finite ({row} {bad} is not)")
    return arr


def bool_array(name: str, value: object, shape: Sequence[int | None]) -> np.ndarray:
    """``value`` as a bool array of ``shape``: only the bool dtype is taken (a float or
    integer array here is almost always a mix-up with a neighbouring argument, a distance
    or an index, which truth-testing would hide).

    Raises
    ------
    ParameterTypeError
        For another dtype.
    ValueError
        For another shape.
    """
    arr = np.asarray(value)
    _check_shape(name, arr, shape)
    if arr.dtype != np.bool_:
        raise ParameterTypeError(f"{name} must be a bool array, got dtype {arr.dtype}")
    return arr
