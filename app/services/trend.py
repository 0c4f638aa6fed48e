"""Residual trend (KVRes Figs. 5-12): residual length against sol, one panel per model set.

Each panel holds the points of one camera model set (a detection with a residual: its sol,
length in mm, resolution, data-set tag, consensus state as the user may see it, and whether
the acceptance rule rejected it) and their summary: count, mean, median, p95 and share over
the spec, computed in SQL (:func:`app.services.summary.summarize_values`).

Above ``max_points`` points a panel is **binned** on the server: ``points`` is empty and
``bins`` holds, per sol interval, the count, the least, mean and greatest length, how many
are over the spec and how many were rejected (one GROUP BY). Every point stays reachable:
asking again with a narrower sol range (``sol_min``/``sol_max``) returns the raw points once
the range holds no more than ``max_points``.

A panel's size, bins and summary are kept (:data:`app.services.summary.FIGURES`) under the
``detections`` data version (:mod:`app.services.versions`); its points, coloured by what the
user may see of the reviews, are read each time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from app.models import CameraModelSet, Dataset, Detection, Pose, Residual, Rig, User
from app.services.consensus import visible_consensus
from app.services.judgement import judged_by
from app.services.summary import FIGURES, summarize_values
from app.services.versions import Versions, current
from kvres_core.geometry.residuals import DEFAULT_SPEC_MM

__all__ = ["DEFAULT_MAX_POINTS", "TrendFilter", "residual_trend"]

DEFAULT_MAX_POINTS = 3000
"""Points per panel above which the panel is binned."""
_BINS = 400
_STREAM_ROWS = 5000


@dataclass(frozen=True)
class TrendFilter:
    """The trend's filters; None means no filter."""

    rig_id: int | None = None
    dataset_id: int | None = None
    resolution: str | None = None
    data_set: str | None = None
    sol_min: int | None = None
    sol_max: int | None = None


def _filtered(query: Any, model_set_id: int, f: TrendFilter) -> Any:
    query = (
        query.select_from(Detection)
        .join(Pose, Pose.id == Detection.pose_id)
        .join(Residual, Residual.detection_id == Detection.id)
        .where(Detection.model_set_id == model_set_id)
    )
    if f.rig_id is not None:
        query = query.join(Dataset, Dataset.id == Pose.dataset_id).where(Dataset.rig_id == f.rig_id)
    if f.dataset_id is not None:
        query = query.where(Pose.dataset_id == f.dataset_id)
    if f.resolution is not None:
        query = query.where(Pose.resolution == f.resolution)
    if f.data_set is not None:
        query = query.where(Pose.data_set == f.data_set)
    if f.sol_min is not None:
        query = query.where(Pose.sol >= f.sol_min)
    if f.sol_max is not None:
        query = query.where(Pose.sol <= f.sol_max)
    return query


def _points(session: Session, model_set_id: int, f: TrendFilter, user: User) -> list[Any]:
    query = _filtered(
        select(
            Detection.id,
            Pose.id,
            Pose.pose_key,
            Pose.sol,
            Residual.residual_mm,
            Pose.resolution,
            Pose.data_set,
            Detection.consensus,
            judged_by(user.id),
            Detection.auto_verdict,
        ),
        model_set_id,
        f,
    ).order_by(Pose.sol, Detection.id)
    keys = ("detection_id", "pose_id", "pose_key", "sol", "residual_mm", "resolution", "data_set")
    points = []
    for row in session.execute(query.execution_options(yield_per=_STREAM_ROWS)):
        point = dict(zip(keys, row[:7], strict=True))
        point["state"] = visible_consensus(row[7], user=user, judged=bool(row[8]))
        point["auto_rejected"] = row[9] == "rejected"
        points.append(point)
    return points


def _bins(
    session: Session, model_set_id: int, f: TrendFilter, spec_mm: float, sols: tuple[int, int]
) -> list[dict[str, Any]]:
    low, high = sols
    width = max(1, -(-(high - low + 1) // _BINS))
    index = ((Pose.sol - low) // width).label("bin")
    x = Residual.residual_mm
    query = _filtered(
        select(
            index,
            func.count(),
            func.min(x),
            func.avg(x),
            func.max(x),
            func.sum(case((x > spec_mm, 1), else_=0)),
            func.sum(case((Detection.auto_verdict == "rejected", 1), else_=0)),
            func.min(Pose.sol),
            func.max(Pose.sol),
        ),
        model_set_id,
        f,
    ).group_by(index)
    return [
        {
            "sol_min": int(sol_lo),
            "sol_max": int(sol_hi),
            "count": int(n),
            "min_mm": float(lo),
            "mean_mm": float(mean),
            "max_mm": float(hi),
            "over_spec": int(over),
            "auto_rejected": int(rejected),
        }
        for _, n, lo, mean, hi, over, rejected, sol_lo, sol_hi in session.execute(
            query.order_by(index)
        )
    ]


def _panel_figures(
    session: Session, model_set_id: int, f: TrendFilter, spec_mm: float, max_points: int
) -> dict[str, Any]:
    """What the panel shows whoever asks: its size, sol range, bins (when binned), summary."""
    n, sol_lo, sol_hi = session.execute(
        _filtered(select(func.count(), func.min(Pose.sol), func.max(Pose.sol)), model_set_id, f)
    ).one()
    binned = n > max_points
    return {
        "n": n,
        "sol_lo": sol_lo,
        "sol_hi": sol_hi,
        "bins": _bins(session, model_set_id, f, spec_mm, (sol_lo, sol_hi)) if binned else [],
        "summary": summarize_values(
            session=session,
            values=_filtered(select(Residual.residual_mm), model_set_id, f),
            spec_mm=spec_mm,
        ),
    }


def _panel(
    session: Session,
    model_set: CameraModelSet,
    f: TrendFilter,
    user: User,
    spec_mm: float,
    max_points: int,
    versions: Versions,
) -> dict[str, Any]:
    key = ("trend", *versions.of_detections(), model_set.id, f, spec_mm, max_points)
    figures = FIGURES.get(
        key, lambda: _panel_figures(session, model_set.id, f, spec_mm, max_points)
    )
    n, sol_lo, sol_hi = figures["n"], figures["sol_lo"], figures["sol_hi"]
    binned = n > max_points
    rig = session.get(Rig, model_set.rig_id)
    return {
        "model_set": {
            "id": model_set.id,
            "name": model_set.name,
            "version": model_set.version,
            "rig_id": model_set.rig_id,
            "rig": rig.name if rig is not None else "",
        },
        "binned": binned,
        "sol_range": [sol_lo, sol_hi] if n else None,
        "points": [] if binned else _points(session, model_set.id, f, user),
        "bins": figures["bins"],
        "summary": dict(figures["summary"]),
    }


def residual_trend(
    *,
    session: Session,
    user: User,
    model_set_ids: Sequence[int],
    filters: TrendFilter | None = None,
    max_points: int = DEFAULT_MAX_POINTS,
) -> dict[str, Any]:
    """The panels of the trend plot (module docstring), in the order of ``model_set_ids``.

    Returns
    -------
    dict
        ``spec_mm``, ``max_points`` and ``panels``: a list of ``{"model_set": {id, name,
        version, rig_id, rig}, "binned", "sol_range", "points": [{detection_id, pose_id,
        pose_key, sol, residual_mm, resolution, data_set, state, auto_rejected}], "bins":
        [{sol_min, sol_max, count, min_mm, mean_mm, max_mm, over_spec, auto_rejected}],
        "summary": {count, mean_mm, median_mm, std_mm, p95_mm, frac_over_spec}}``.
    """
    f = filters or TrendFilter()
    spec_mm = DEFAULT_SPEC_MM
    if f.dataset_id is not None:
        dataset = session.get(Dataset, f.dataset_id)
        spec_mm = dataset.spec_mm if dataset is not None else spec_mm
    versions = current(session)
    panels = []
    for model_set_id in model_set_ids:
        model_set = session.get(CameraModelSet, model_set_id)
        if model_set is not None:
            panels.append(_panel(session, model_set, f, user, spec_mm, max_points, versions))
    return {"spec_mm": spec_mm, "max_points": max_points, "panels": panels}
