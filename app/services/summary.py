"""The dashboard's figures: the catalogue, headline residuals per model set, what needs review.

For each dataset and each of its model sets: the detections, those found, the residual
summary (count, mean, median, std, p95, share over the spec) and the review counts: over the
spec, rejected near the acceptance boundary, not reviewed by anyone, and not reviewed by the
user (each a link to the queue with that filter).

Every figure is an aggregate query per pair: counts and means in SQL, the median and p95
by ``percentile_cont`` on PostgreSQL and by the ordered row at the percentile's rank on other
databases (linear interpolation, as :func:`kvres_core.geometry.residuals.summarize`). The review
counts apply the queue's rule (:mod:`app.services.detections`) to one streamed query of the
candidates; only the boundary test of a rejected detection reads its ``metrics`` in Python.
"""

from __future__ import annotations

import math
from typing import Any

from sqlalchemy import Select, and_, case, func, or_, select
from sqlalchemy.orm import Session, aliased

from app.models import (
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Detection,
    Pose,
    Residual,
    Review,
    Rig,
    User,
)
from app.services.consensus import Policy, policy_of
from app.services.detections import BOUNDARY_FRACTION, acceptance_margin, shipped_rule

__all__ = ["dashboard_summary", "residual_summary", "review_counts", "summarize_values"]

_STREAM_ROWS = 2000


def _number(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _pair_residuals(dataset_id: int, model_set_id: int) -> Select[Any]:
    return (
        select(Residual.residual_mm)
        .join(Detection, Detection.id == Residual.detection_id)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(Pose.dataset_id == dataset_id, Detection.model_set_id == model_set_id)
    )


def _lerp(low: float, high: float, t: float) -> float:
    """numpy's linear interpolation between neighbours (exact at both ends)."""
    return high - (high - low) * (1.0 - t) if t >= 0.5 else low + (high - low) * t


def _ranked_values(
    session: Session, values: Select[Any], n: int, quantiles: tuple[float, ...]
) -> list[float]:
    """The quantiles of ``n`` values from the rows at their ranks in one ordered pass
    (a window function), interpolated as numpy's 'linear' (the median as numpy's)."""
    sub = values.subquery()
    x = sub.c[0]
    ranks = [q * (n - 1) for q in quantiles]
    wanted = sorted({r for rank in ranks for r in (math.floor(rank), math.ceil(rank))})
    numbered = select(x.label("x"), (func.row_number().over(order_by=x) - 1).label("rank"))
    inner = numbered.subquery()
    rows = session.execute(select(inner.c.rank, inner.c.x).where(inner.c.rank.in_(wanted)))
    at = {int(rank): value for rank, value in rows}
    out = []
    for q, rank in zip(quantiles, ranks, strict=True):
        low, high = float(at[math.floor(rank)]), float(at[math.ceil(rank)])
        if rank == math.floor(rank):
            out.append(low)
        elif q == 0.5:  # numpy's median: the mean of the two middle values
            out.append((low + high) / 2.0)
        else:
            out.append(_lerp(low, high, rank - math.floor(rank)))
    return out


def _quantiles(session: Session, values: Select[Any], n: int) -> tuple[float, float]:
    """(median, p95) of the values."""
    if session.get_bind().dialect.name == "postgresql":
        sub = values.subquery()
        x = sub.c[0]
        row = session.execute(
            select(
                func.percentile_cont(0.5).within_group(x),
                func.percentile_cont(0.95).within_group(x),
            )
        ).one()
        return float(row[0]), float(row[1])
    median, p95 = _ranked_values(session, values, n, (0.5, 0.95))
    return median, p95


def residual_summary(
    *, session: Session, dataset_id: int, model_set_id: int, spec_mm: float
) -> dict[str, Any]:
    """:func:`kvres_core.geometry.residuals.summarize` of a pair's residuals, computed in SQL."""
    return summarize_values(
        session=session, values=_pair_residuals(dataset_id, model_set_id), spec_mm=spec_mm
    )


def summarize_values(*, session: Session, values: Select[Any], spec_mm: float) -> dict[str, Any]:
    """:func:`kvres_core.geometry.residuals.summarize` of the lengths ``values`` selects (one
    column, NULL left out), in SQL; None where it would give NaN."""
    sub = values.subquery()
    x = sub.c[0]
    n, mean, square, over = session.execute(
        select(
            func.count(x),
            func.avg(x),
            func.avg(x * x),
            func.avg(case((x > spec_mm, 1.0), else_=0.0)),
        )
    ).one()
    if not n:
        return {
            "count": 0,
            "mean_mm": None,
            "median_mm": None,
            "std_mm": None,
            "p95_mm": None,
            "frac_over_spec": None,
        }
    mean = float(mean)
    variance = float(square) - mean * mean
    median, p95 = _quantiles(session, values, int(n))
    return {
        "count": int(n),
        "mean_mm": mean,
        "median_mm": median,
        "std_mm": math.sqrt(max(float(variance), 0.0)),
        "p95_mm": p95,
        "frac_over_spec": float(over),
    }


def _detection_counts(session: Session, dataset_id: int, model_set_id: int) -> tuple[int, int, int]:
    """(detections, found, automatically accepted) of the pair."""
    one = case((Detection.ok, 1), else_=0)
    accepted = case((Detection.auto_verdict == "accepted", 1), else_=0)
    n, found, auto = session.execute(
        select(func.count(Detection.id), func.sum(one), func.sum(accepted))
        .join(Pose, Pose.id == Detection.pose_id)
        .where(Pose.dataset_id == dataset_id, Detection.model_set_id == model_set_id)
    ).one()
    return int(n or 0), int(found or 0), int(auto or 0)


def _queue_candidates(
    dataset_id: int, model_set_id: int, policy: Policy, user_id: int
) -> Select[Any]:
    """The pair's detections that may need verdicts, with what the queue's rule reads."""
    verdicts = (
        select(func.count())
        .where(Review.detection_id == Detection.id)
        .correlate(Detection)
        .scalar_subquery()
    )
    mine = aliased(Review)
    rejected = Detection.auto_verdict == "rejected"
    over = func.coalesce(Residual.over_spec, False)
    reasons: list[Any] = [verdicts > 0]
    if policy.review_all:
        reasons.append(True)
    if policy.review_over_spec:
        reasons.append(Residual.over_spec.is_(True))
    if policy.review_near_boundary:
        reasons.append(rejected)
    return (
        select(
            verdicts,
            over,
            case((rejected, Detection.metrics)),
            mine.id.is_not(None),
        )
        .join(Pose, Pose.id == Detection.pose_id)
        .outerjoin(Residual, Residual.detection_id == Detection.id)
        .outerjoin(mine, and_(mine.detection_id == Detection.id, mine.user_id == user_id))
        .where(
            Pose.dataset_id == dataset_id,
            Detection.model_set_id == model_set_id,
            Detection.consensus.not_like("adjudicated_%"),
            verdicts < policy.required_verdicts,
            or_(*reasons),
        )
    )


def review_counts(
    *, session: Session, dataset_id: int, model_set_id: int, user: User
) -> dict[str, int]:
    """The pair's queue length, over spec and near the boundary in it, and the user's share."""
    policy = policy_of(session=session, dataset_id=dataset_id)
    rule = shipped_rule()
    out = {"queue": 0, "over_spec": 0, "near_boundary": 0, "mine": 0}
    query = _queue_candidates(dataset_id, model_set_id, policy, user.id)
    for count, over, metrics, judged in session.execute(
        query.execution_options(yield_per=_STREAM_ROWS)
    ):
        near = False
        if metrics is not None:
            margin = acceptance_margin(metrics or {}, rule)
            near = margin is None or margin >= -BOUNDARY_FRACTION
        wanted = (
            count > 0
            or policy.review_all
            or (policy.review_over_spec and bool(over))
            or (policy.review_near_boundary and near)
        )
        if not wanted:
            continue
        out["queue"] += 1
        out["over_spec"] += int(bool(over))
        out["near_boundary"] += int(near)
        out["mine"] += int(not judged)
    return out


def _pair_summary(
    session: Session, dataset: Dataset, model_set: CameraModelSet, user: User
) -> dict[str, Any]:
    detections, found, accepted = _detection_counts(session, dataset.id, model_set.id)
    summary = residual_summary(
        session=session, dataset_id=dataset.id, model_set_id=model_set.id, spec_mm=dataset.spec_mm
    )
    return {
        "dataset_id": dataset.id,
        "dataset": dataset.name,
        "model_set_id": model_set.id,
        "model_set": f"{model_set.name} v{model_set.version}",
        "detections": detections,
        "found": found,
        "accepted": accepted,
        "summary": {k: _number(v) for k, v in summary.items()},
        "review": review_counts(
            session=session, dataset_id=dataset.id, model_set_id=model_set.id, user=user
        ),
    }


def dashboard_summary(*, session: Session, user: User) -> dict[str, Any]:
    """Rigs, datasets (with pose counts), model sets and the per-pair figures."""
    rigs = list(session.scalars(select(Rig).order_by(Rig.name)))
    datasets = list(session.scalars(select(Dataset).order_by(Dataset.name)))
    pose_counts: dict[int, int] = {
        dataset_id: count
        for dataset_id, count in session.execute(
            select(Pose.dataset_id, func.count(Pose.id)).group_by(Pose.dataset_id)
        )
    }
    links = [
        (dataset_id, model_set_id)
        for dataset_id, model_set_id in session.execute(
            select(DatasetModelSet.dataset_id, DatasetModelSet.model_set_id)
        )
    ]
    model_sets = {m.id: m for m in session.scalars(select(CameraModelSet))}
    detected = {
        (dataset_id, model_set_id)
        for dataset_id, model_set_id in session.execute(
            select(Pose.dataset_id, Detection.model_set_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .distinct()
        )
    }
    by_id = {d.id: d for d in datasets}
    pairs = [
        _pair_summary(session, by_id[dataset_id], model_sets[model_set_id], user)
        for dataset_id, model_set_id in sorted(links)
        if (dataset_id, model_set_id) in detected
    ]
    rig_names = {r.id: r.name for r in rigs}
    return {
        "rigs": [
            {
                "id": r.id,
                "name": r.name,
                "description": r.description,
                "datasets": sum(1 for d in datasets if d.rig_id == r.id),
                "model_sets": sum(1 for m in model_sets.values() if m.rig_id == r.id),
            }
            for r in rigs
        ],
        "datasets": [
            {
                "id": d.id,
                "name": d.name,
                "rig": rig_names.get(d.rig_id, ""),
                "source_format": d.source_format,
                "poses": pose_counts.get(d.id, 0),
                "model_set_ids": sorted(m for ds, m in links if ds == d.id),
                "detected_model_set_ids": sorted(m for ds, m in detected if ds == d.id),
            }
            for d in datasets
        ],
        "model_sets": [
            {
                "id": m.id,
                "rig": rig_names.get(m.rig_id, ""),
                "rig_id": m.rig_id,
                "name": m.name,
                "version": m.version,
                "provenance": m.provenance,
            }
            for m in sorted(model_sets.values(), key=lambda m: (m.rig_id, m.name, m.version))
        ],
        "pairs": pairs,
    }
