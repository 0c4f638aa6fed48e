"""Argument checks shared by the science modules.

They raise ``ValueError`` with the argument's name, the expected shape and what was given:

>>> import numpy as np
>>> check_shape(np.zeros((5, 2)), ("*", 3), name="points_in_rover")
Traceback (most recent call last):
...
ValueError: points_in_rover must have shape (..., 3), got (5, 2)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import SupportsFloat

import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray

__all__ = ["as_float_array", "check_finite", "check_shape", "finite_or_none"]


def _describe(spec: Sequence[int | str]) -> str:
    parts = ["..." if s == "*" else ("N" if s == "N" else str(s)) for s in spec]
    if len(parts) == 1 and parts[0] != "...":
        return f"({parts[0]},)"
    return "(" + ", ".join(parts) + ")"


def check_shape(
    array: npt.NDArray[np.generic], spec: Sequence[int | str], *, name: str
) -> npt.NDArray[np.generic]:
    """Check ``array.shape`` against ``spec`` and return the array.

    ``spec`` is a sequence of ints (exact sizes), ``"N"`` (any size) and at most one ``"*"``
    in first place (any number of leading axes, including none).
    """
    shape = array.shape
    if spec and spec[0] == "*":
        tail = spec[1:]
        ok = len(shape) >= len(tail) and all(
            s == "N" or s == d for s, d in zip(tail, shape[len(shape) - len(tail) :], strict=True)
        )
    else:
        ok = len(shape) == len(spec) and all(
            s == "N" or s == d for s, d in zip(spec, shape, strict=True)
        )
    if not ok:
        raise ValueError(f"{name} must have shape {_describe(spec)}, got {shape}")
    return array


def check_finite(array: npt.NDArray[np.generic], *, name: str) -> npt.NDArray[np.generic]:
    """Raise ``ValueError`` naming the first non-finite entry of ``array``."""
    bad = ~np.isfinite(array)
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        value = array[index].item()
        raise ValueError(f"{name} must be finite, got {value!r} at index {index or '()'}")
    return array


def as_float_array(
    value: npt.ArrayLike, spec: Sequence[int | str], *, name: str, finite: bool = True
) -> FloatArray:
    """Convert to a float64 array, then check its shape and (by default) finiteness."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers, got {value!r}") from exc
    check_shape(array, spec, name=name)
    if finite:
        check_finite(array, name=name)
    return array


def finite_or_none(value: SupportsFloat) -> float | None:
    """``float(value)``, or None for NaN and infinities (JSON has neither)."""
    number = float(value)
    return number if math.isfinite(number) else None
