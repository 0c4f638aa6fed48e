"""Checks of the review queue's filters, and what a detection is judged against.

:func:`check_queue_filter` refuses filters that cannot mean what the user wanted (an inverted
sol range, an unknown metric) with a 422 naming the field and the rule, instead of quietly
answering an empty queue. :func:`metric_checks` lists each threshold of the acceptance rule
with the detection's value, so that the page shows every metric's threshold and which ones
rejected it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

from app.core.errors import AppError
from app.schemas import MetricCheckOut
from kvres_core.detection.acceptance import AcceptanceRule
from kvres_core.detection.metrics import METRIC_NAMES

__all__ = ["RESOLUTIONS", "check_queue_filter", "known_metric", "metric_checks"]

Side = Literal["left", "right", "both"]

RESOLUTIONS: tuple[str, ...] = ("full", "half")


def known_metric(name: str) -> bool:
    """A metric of :data:`~kvres_core.detection.metrics.METRIC_NAMES`, or one camera's
    (``_left``)."""
    base = name.removesuffix("_left").removesuffix("_right")
    return name in METRIC_NAMES or base in METRIC_NAMES or name == "acceptance_margin"


def _bad(field: str, rule: str, value: object) -> AppError:
    return AppError("bad_filter", field=field, rule=rule, value=value)


def _check_range(low_field: str, low: float | None, high_field: str, high: float | None) -> None:
    for field, value in ((low_field, low), (high_field, high)):
        if value is not None and (not math.isfinite(value) or value < 0):
            raise _bad(field, "must be a number >= 0", value)
    if low is not None and high is not None and low > high:
        raise _bad(low_field, f"must not exceed {high_field} ({high:g})", low)


def check_queue_filter(
    *,
    sol_min: int | None,
    sol_max: int | None,
    residual_min_mm: float | None,
    residual_max_mm: float | None,
    resolution: str | None,
    metric_ranges: tuple[Any, ...],
) -> None:
    """Raise ``AppError("bad_filter")`` naming the first field that breaks its rule."""
    _check_range("sol_min", sol_min, "sol_max", sol_max)
    _check_range("residual_min_mm", residual_min_mm, "residual_max_mm", residual_max_mm)
    if resolution is not None and resolution not in RESOLUTIONS:
        raise _bad("resolution", f"must be one of {', '.join(RESOLUTIONS)}", resolution)
    for r in metric_ranges:
        if not known_metric(r.name):
            raise _bad("metric", "must name a detection metric (e.g. peak_score)", r.name)
        if r.low is not None and r.high is not None and r.low > r.high:
            raise _bad("metric", f"{r.name}: the low bound must not exceed the high bound", r.low)


def _value(metrics: Mapping[str, Any], name: str, side: str) -> float | None:
    value = metrics.get(name if side == "both" else f"{name}_{side}")
    return float(value) if isinstance(value, int | float) else None


def metric_checks(metrics: Mapping[str, Any], rule: AcceptanceRule | None) -> list[MetricCheckOut]:
    """One row per threshold and camera (or ``both``) that has a value, failing or passing."""
    if rule is None:
        return []
    out = []
    for name, threshold in rule.thresholds.items():
        sides: list[Side] = ["both"] if name in metrics else ["left", "right"]
        for side in sides:
            value = _value(metrics, name, side)
            if value is None:
                continue
            passes = math.isfinite(value) and (
                value <= threshold.value if threshold.sense == "max" else value >= threshold.value
            )
            out.append(
                MetricCheckOut(
                    name=name,
                    side=side,
                    sense=threshold.sense,
                    threshold=threshold.value,
                    value=value if math.isfinite(value) else None,
                    passes=passes,
                )
            )
    return out
