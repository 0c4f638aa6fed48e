"""JSON documents of results: what ``json.dumps(..., allow_nan=False)`` accepts."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["json_ready"]


def json_ready(value: Any) -> Any:
    """``value`` as a JSON document: NaN and infinities as None, numpy scalars as Python
    numbers, mapping keys as strings, tuples as lists.

    >>> json_ready({"mean": float("nan"), 1: (np.int64(2), 0.5)})
    {'mean': None, '1': [2, 0.5]}
    """
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value
