"""The dashboard's figures: the catalogue, headline residuals per model set, what needs review.

For each dataset and each of its model sets: the detections, those found, the residual
summary (count, mean, median, std, p95, share over the spec) and the review counts: over the
spec, rejected near the acceptance boundary, not reviewed by anyone, and not reviewed by the
user (each a link to the queue with that filter).

Every figure is an aggregate query per pair: counts and means in SQL, the median and p95
by ``percentile_cont`` on PostgreSQL and by the ordered row at the percentile's rank on other
databases (linear interpolation, as :func:`kvres_core.geometry.residuals.summarize`). The review
counts are one more aggregate, over the queue's stored columns (``verdict_count``,
``suspicion_tier``, ``near_boundary``, ``consensus``: :mod:`app.services.suspicion`), read from
the covering index ``ix_detection_pair``.

Figures are kept in :data:`FIGURES` under the data versions they depend on
(:mod:`app.services.versions`): the pose counts, the pairs with detections, and each pair's
detection counts and residual summary under the ``detections`` version (they do not change
with verdicts); the review counts, per user, under both versions.
"""

from __future__ import annotations

import math
from typing import Any

from sqlalchemy import Select, case, exists, func, literal_column, or_, select, true
from sqlalchemy.orm import Session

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
from app.services.consensus import policy_of
from app.services.versions import FigureCache, Versions, current

__all__ = ["FIGURES", "dashboard_summary", "residual_summary", "review_counts", "summarize_values"]

FIGURES = FigureCache(maxsize=64)
"""The pairs' detection counts and residual summaries (and the trend's panels), by data version."""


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
    # Ordered by ``x + 0``: an index on the lengths alone would order them, but reading every
    # row through it costs more than sorting the pair's lengths read from the covering indexes.
    order = func.row_number().over(order_by=x + 0.0)
    numbered = select(x.label("x"), (order - 1).label("rank"))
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


def review_counts(
    *, session: Session, dataset_id: int, model_set_id: int, user: User
) -> dict[str, int]:
    """The pair's queue length, over spec and near the boundary in it, and the user's share.

    One aggregate over the stored queue columns (:mod:`app.services.suspicion`): a detection
    is in the queue when it is not adjudicated, has fewer than the policy's required verdicts
    and has one already, or the policy reviews every detection, or it is over the spec
    (``suspicion_tier`` 0) and the policy reviews those, or it is ``near_boundary`` and the
    policy reviews those. ``mine``: those the user has not reviewed.
    """
    policy = policy_of(session=session, dataset_id=dataset_id)
    reasons: list[Any] = [Detection.verdict_count > 0]
    if policy.review_all:
        reasons.append(true())
    if policy.review_over_spec:
        reasons.append(Detection.suspicion_tier == 0)
    if policy.review_near_boundary:
        reasons.append(Detection.near_boundary)
    judged = exists().where(Review.detection_id == Detection.id, Review.user_id == user.id)
    one: Any = literal_column("1")  # not a bound parameter: the statement's parameters stay few

    def counted(condition: Any) -> Any:
        return func.count(case((condition, one)))

    queue, over, near, mine = session.execute(
        select(
            func.count(),
            counted(Detection.suspicion_tier == 0),
            counted(Detection.near_boundary),
            counted(~judged),
        )
        .select_from(Detection)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(
            Pose.dataset_id == dataset_id,
            Detection.model_set_id == model_set_id,
            Detection.consensus.not_like("adjudicated_%"),
            Detection.verdict_count < policy.required_verdicts,
            or_(*reasons),
        )
    ).one()
    return {
        "queue": int(queue or 0),
        "over_spec": int(over or 0),
        "near_boundary": int(near or 0),
        "mine": int(mine or 0),
    }


def _pair_figures(session: Session, dataset: Dataset, model_set_id: int) -> dict[str, Any]:
    """What the pair's detections and residuals give, whoever asks."""
    detections, found, accepted = _detection_counts(session, dataset.id, model_set_id)
    summary = residual_summary(
        session=session, dataset_id=dataset.id, model_set_id=model_set_id, spec_mm=dataset.spec_mm
    )
    return {"counts": (detections, found, accepted), "summary": summary}


def _pair_summary(
    session: Session,
    dataset: Dataset,
    model_set: CameraModelSet,
    user: User,
    versions: Versions,
) -> dict[str, Any]:
    # Kept while no detection, residual or pose was written (the review counts change with
    # every verdict and are counted each time).
    key = ("pair", *versions.of_detections(), dataset.id, model_set.id, dataset.spec_mm)
    figures = FIGURES.get(key, lambda: _pair_figures(session, dataset, model_set.id))
    detections, found, accepted = figures["counts"]
    summary = figures["summary"]
    return {
        "dataset_id": dataset.id,
        "dataset": dataset.name,
        "model_set_id": model_set.id,
        "model_set": f"{model_set.name} v{model_set.version}",
        "detections": detections,
        "found": found,
        "accepted": accepted,
        "summary": {k: _number(v) for k, v in summary.items()},
        # Kept until the next write of either kind (a verdict, an undo, a new detection).
        "review": FIGURES.get(
            ("review", versions, dataset.id, model_set.id, user.id),
            lambda: review_counts(
                session=session, dataset_id=dataset.id, model_set_id=model_set.id, user=user
            ),
        ),
    }


def _catalogue(session: Session) -> tuple[dict[int, int], frozenset[tuple[int, int]]]:
    """The poses per dataset, and the (dataset, model set) pairs with detections."""
    pose_counts: dict[int, int] = {
        dataset_id: count
        for dataset_id, count in session.execute(
            select(Pose.dataset_id, func.count(Pose.id)).group_by(Pose.dataset_id)
        )
    }
    detected = frozenset(
        (dataset_id, model_set_id)
        for dataset_id, model_set_id in session.execute(
            select(Pose.dataset_id, Detection.model_set_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .distinct()
        )
    )
    return pose_counts, detected


def dashboard_summary(*, session: Session, user: User) -> dict[str, Any]:
    """Rigs, datasets (with pose counts), model sets and the per-pair figures."""
    versions = current(session)
    rigs = list(session.scalars(select(Rig).order_by(Rig.name)))
    datasets = list(session.scalars(select(Dataset).order_by(Dataset.name)))
    pose_counts, detected = FIGURES.get(
        ("catalogue", *versions.of_detections()), lambda: _catalogue(session)
    )
    links = [
        (dataset_id, model_set_id)
        for dataset_id, model_set_id in session.execute(
            select(DatasetModelSet.dataset_id, DatasetModelSet.model_set_id)
        )
    ]
    model_sets = {m.id: m for m in session.scalars(select(CameraModelSet))}
    by_id = {d.id: d for d in datasets}
    pairs = [
        _pair_summary(session, by_id[dataset_id], model_sets[model_set_id], user, versions)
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
