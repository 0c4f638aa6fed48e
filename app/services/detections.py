"""Detections for the review queue and the detection page.

The queue (``needs_review``) holds the detections that still lack the number of verdicts their
dataset's review policy asks for (:mod:`app.services.consensus`) and that the policy says must
be reviewed (by default those over the spec and those the acceptance rule rejected *near its
boundary*: every failing metric within ``boundary_fraction`` of its threshold, perhaps a
correct detection wrongly rejected) or that someone began to review; a reviewer's default queue
also leaves out what they judged themselves (``unreviewed_by``): "needs my verdict". Settled
detections (adjudicated) never queue. It is ordered most suspect first:

1. over the spec, longest residual first;
2. rejected near the boundary, closest to it first;
3. other rejected detections, then the rest, longest residual first (none last).

Filters on metrics (``metric_ranges``) and the boundary test read the detection's ``metrics``
JSON, so they are applied here in Python after the SQL filters; a dataset has thousands of
detections, not millions.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import and_, exists, func, not_, select
from sqlalchemy.orm import Session

from app.models import CameraModelSet, Dataset, Detection, Pose, Residual, Review, User
from app.schemas import DetectionOut, MetricCheckOut, ResidualOut, ReviewOut
from app.services.carry_over import carry_over_note
from app.services.consensus import Policy, policies, policy_of, policy_requires, visible_consensus
from app.services.queue_checks import metric_checks
from app.services.reviews import visible_reviews
from kvres_core.detection.acceptance import AcceptanceRule, rule_from_dict
from kvres_core.errors import ConfigurationError

__all__ = [
    "BOUNDARY_FRACTION",
    "MetricRange",
    "QueueFilter",
    "acceptance_margin",
    "detection_out",
    "fine_score_map_path",
    "list_detections",
    "near_boundary",
    "queue_page",
    "queue_position",
    "review_out",
    "score_map",
    "shipped_rule",
]

BOUNDARY_FRACTION = 0.25
"""A rejected detection is near the boundary when its margin is at least -0.25."""


@dataclass(frozen=True)
class MetricRange:
    """``low <= metrics[name] <= high`` (either bound may be None)."""

    name: str
    low: float | None = None
    high: float | None = None

    @classmethod
    def parse(cls, text: str) -> MetricRange:
        """``"name:low:high"`` with empty bounds allowed: ``"peak_score:0.2:"``."""
        parts = text.split(":")
        if len(parts) != 3 or not parts[0]:
            raise ValueError(f"metric range must be 'name:low:high', got {text!r}")
        try:
            low = float(parts[1]) if parts[1] else None
            high = float(parts[2]) if parts[2] else None
        except ValueError:
            raise ValueError(f"metric range bounds must be numbers, got {text!r}") from None
        return cls(parts[0], low, high)


@dataclass(frozen=True)
class QueueFilter:
    """Filters of the queue; None means no filter. ``needs_review`` selects the default queue."""

    dataset_id: int | None = None
    model_set_id: int | None = None
    pose_id: int | None = None
    rig_id: int | None = None
    data_set: str | None = None
    resolution: str | None = None
    sol_min: int | None = None
    sol_max: int | None = None
    residual_min_mm: float | None = None
    residual_max_mm: float | None = None
    metric_ranges: tuple[MetricRange, ...] = ()
    needs_review: bool = False
    unreviewed_by: int | None = None
    boundary_fraction: float = BOUNDARY_FRACTION


@lru_cache(maxsize=1)
def shipped_rule() -> AcceptanceRule | None:
    """The acceptance rule shipped with kvres_core (``mbcp-v1``), or None when absent."""
    try:
        text = (
            resources.files("kvres_core")
            .joinpath("data/acceptance/mbcp-v1.json")
            .read_text(encoding="utf-8")
        )
        return rule_from_dict(json.loads(text), source="mbcp-v1.json")
    except (FileNotFoundError, ConfigurationError, ValueError):
        return None


def _metric(metrics: Mapping[str, Any], name: str, sense: str) -> float | None:
    """``metrics[name]``, or the worse of ``name_left`` / ``name_right``."""
    values = [metrics.get(name)]
    if values[0] is None:
        values = [metrics.get(f"{name}_left"), metrics.get(f"{name}_right")]
    numbers = [float(v) for v in values if isinstance(v, int | float)]
    if not numbers:
        return None
    return max(numbers) if sense == "max" else min(numbers)


def acceptance_margin(metrics: Mapping[str, Any], rule: AcceptanceRule | None) -> float | None:
    """The detection's smallest relative margin to the rule's thresholds (< 0: fails one).

    Each threshold ``t`` gives ``(value - t) / |t|`` for a minimum and ``(t - value) / |t|``
    for a maximum; a NaN metric gives -inf. ``metrics["acceptance_margin"]`` wins when the
    pipeline stored one. None when nothing can be measured.
    """
    stored = metrics.get("acceptance_margin")
    if isinstance(stored, int | float):
        return float(stored)
    if rule is None:
        return None
    margins = []
    for name, threshold in rule.thresholds.items():
        value = _metric(metrics, name, threshold.sense)
        if value is None:
            continue
        if not math.isfinite(value):
            margins.append(-math.inf)
            continue
        scale = max(abs(threshold.value), 1e-9)
        delta = value - threshold.value if threshold.sense == "min" else threshold.value - value
        margins.append(delta / scale)
    return min(margins) if margins else None


def _near_boundary(detection: Detection, margin: float | None, fraction: float) -> bool:
    if detection.auto_verdict != "rejected":
        return False
    # Without a measurable margin every rejection may be near the boundary.
    return margin is None or margin >= -fraction


def near_boundary(detection: Detection, *, fraction: float = BOUNDARY_FRACTION) -> bool:
    """Whether the rule rejected the detection within ``fraction`` of its thresholds."""
    margin = acceptance_margin(detection.metrics or {}, shipped_rule())
    return _near_boundary(detection, margin, fraction)


def _in_ranges(metrics: Mapping[str, Any], ranges: Sequence[MetricRange]) -> bool:
    for r in ranges:
        value = _metric(metrics, r.name, "max")
        if value is None or not math.isfinite(value):
            return False
        if (r.low is not None and value < r.low) or (r.high is not None and value > r.high):
            return False
    return True


def _suspicion(
    detection: Detection,
    residual_mm: float | None,
    over_spec: bool,
    margin: float | None,
    near: bool,
) -> tuple[int, float, int]:
    length = -residual_mm if residual_mm is not None else math.inf
    if over_spec:
        return (0, length, detection.id)
    if near:
        return (1, abs(margin) if margin is not None else math.inf, detection.id)
    if detection.auto_verdict == "rejected":
        return (2, length, detection.id)
    return (3, length, detection.id)


def _candidates(session: Session, filters: QueueFilter) -> list[tuple[Detection, Residual | None]]:
    query = (
        select(Detection, Residual)
        .join(Pose, Pose.id == Detection.pose_id)
        .outerjoin(Residual, Residual.detection_id == Detection.id)
    )
    conditions: list[Any] = []
    if filters.dataset_id is not None:
        conditions.append(Pose.dataset_id == filters.dataset_id)
    if filters.rig_id is not None:
        query = query.join(Dataset, Dataset.id == Pose.dataset_id)
        conditions.append(Dataset.rig_id == filters.rig_id)
    if filters.model_set_id is not None:
        conditions.append(Detection.model_set_id == filters.model_set_id)
    if filters.pose_id is not None:
        conditions.append(Detection.pose_id == filters.pose_id)
    if filters.data_set is not None:
        conditions.append(Pose.data_set == filters.data_set)
    if filters.resolution is not None:
        conditions.append(Pose.resolution == filters.resolution)
    if filters.sol_min is not None:
        conditions.append(Pose.sol >= filters.sol_min)
    if filters.sol_max is not None:
        conditions.append(Pose.sol <= filters.sol_max)
    if filters.residual_min_mm is not None:
        conditions.append(Residual.residual_mm >= filters.residual_min_mm)
    if filters.residual_max_mm is not None:
        conditions.append(Residual.residual_mm <= filters.residual_max_mm)
    if filters.unreviewed_by is not None:
        conditions.append(
            not_(
                exists().where(
                    and_(
                        Review.detection_id == Detection.id, Review.user_id == filters.unreviewed_by
                    )
                )
            )
        )
    if conditions:
        query = query.where(*conditions)
    return [(d, r) for d, r in session.execute(query)]


def _needs_verdicts(
    detection: Detection, count: int, policy: Policy, over: bool, near: bool
) -> bool:
    """Whether the detection still lacks verdicts the policy asks for (module docstring)."""
    if detection.consensus.startswith("adjudicated_") or count >= policy.required_verdicts:
        return False
    return count > 0 or policy_requires(policy, over_spec=over, near_boundary=near)


def _review_context(
    session: Session, filters: QueueFilter
) -> tuple[dict[int, int], dict[int, int], dict[int, Policy]]:
    """Verdict counts per detection, the dataset of each detection, the datasets' policies."""
    if not filters.needs_review:
        return {}, {}, {}
    counts: dict[int, int] = {
        detection_id: n
        for detection_id, n in session.execute(
            select(Review.detection_id, func.count()).group_by(Review.detection_id)
        )
    }
    query = select(Detection.id, Pose.dataset_id).join(Pose, Pose.id == Detection.pose_id)
    if filters.dataset_id is not None:
        query = query.where(Pose.dataset_id == filters.dataset_id)
    dataset_of: dict[int, int] = {d: ds for d, ds in session.execute(query)}
    return counts, dataset_of, policies(session=session, dataset_ids=set(dataset_of.values()))


def _ranked(session: Session, filters: QueueFilter) -> list[Detection]:
    rule = shipped_rule()
    counts, dataset_of, by_dataset = _review_context(session, filters)
    ranked = []
    for detection, residual in _candidates(session, filters):
        metrics = detection.metrics or {}
        if filters.metric_ranges and not _in_ranges(metrics, filters.metric_ranges):
            continue
        margin = acceptance_margin(metrics, rule)
        near = _near_boundary(detection, margin, filters.boundary_fraction)
        over = bool(residual.over_spec) if residual is not None else False
        if filters.needs_review and not _needs_verdicts(
            detection, counts.get(detection.id, 0), by_dataset[dataset_of[detection.id]], over, near
        ):
            continue
        length = residual.residual_mm if residual is not None else None
        ranked.append((_suspicion(detection, length, over, margin, near), detection))
    ranked.sort(key=lambda pair: pair[0])
    return [d for _, d in ranked]


def list_detections(
    *, session: Session, filters: QueueFilter, offset: int = 0, limit: int = 100
) -> list[Detection]:
    """Detections matching ``filters``, most suspect first (module docstring)."""
    return _ranked(session, filters)[offset : offset + limit]


def queue_page(
    *, session: Session, filters: QueueFilter, offset: int = 0, limit: int = 100
) -> tuple[list[Detection], int]:
    """One page of the queue (as :func:`list_detections`) and the length of the whole queue."""
    ranked = _ranked(session, filters)
    return ranked[offset : offset + limit], len(ranked)


def queue_position(*, session: Session, filters: QueueFilter, detection_id: int) -> tuple[int, int]:
    """(0-based index of the detection in the queue or -1, length of the queue)."""
    ids = [d.id for d in _ranked(session, filters)]
    return (ids.index(detection_id) if detection_id in ids else -1, len(ids))


def _pair(sample: float | None, line: float | None) -> list[float] | None:
    return None if sample is None or line is None else [sample, line]


def review_out(review: Review) -> ReviewOut:
    return ReviewOut(
        id=review.id,
        detection_id=review.detection_id,
        user_id=review.user_id,
        reviewer=review.user.username,
        verdict=review.verdict,
        comment=review.comment,
        version=review.version,
        created_at=review.created_at,
        updated_at=review.updated_at,
        carried_from_detection_id=review.carried_from_detection_id,
    )


def _queue_reason(detection: Detection, near: bool, count: int, policy: Policy, note: str) -> str:
    """Why the detection is (or would be) in the queue: what makes it suspect, how many
    verdicts it has of how many, and whether verdicts of its pose carried over."""
    residual = detection.residual
    reasons = []
    if residual is not None and residual.over_spec:
        reasons.append("over spec")
    if near:
        reasons.append("rejected near the boundary")
    elif detection.auto_verdict == "rejected":
        reasons.append("rejected")
    if count == 0:
        reasons.append("unreviewed")
    elif count < policy.required_verdicts:
        reasons.append(f"{count} of {policy.required_verdicts} verdicts")
    if note:
        reasons.append(note)
    return ", ".join(reasons)


def _rejected_by(detection: Detection, checks: list[MetricCheckOut]) -> list[str]:
    """What rejected a detection: each failing threshold, else the detector's reason."""
    if detection.auto_verdict != "rejected":
        return []
    failed = []
    for c in checks:
        if c.passes:
            continue
        where = "" if c.side == "both" else f" ({c.side})"
        value = "not a number" if c.value is None else f"{c.value:.3g}"
        bound = ">=" if c.sense == "min" else "<="
        failed.append(f"{c.name}{where} is {value}, needs {bound} {c.threshold:.3g}")
    return failed or [detection.reason or "not detected in both cameras"]


def detection_out(*, session: Session, detection: Detection, user: User) -> DetectionOut:
    """The API view of a detection, with the reviews ``user`` may see (blind mode)."""
    reviews = visible_reviews(session=session, detection=detection, user=user)
    count = session.scalar(select(func.count()).where(Review.detection_id == detection.id)) or 0
    mine = next((r for r in reviews if r.user_id == user.id), None)
    residual = detection.residual
    margin = acceptance_margin(detection.metrics or {}, shipped_rule())
    near = _near_boundary(detection, margin, BOUNDARY_FRACTION)
    pose = detection.pose
    policy = policy_of(session=session, dataset_id=pose.dataset_id)
    note = carry_over_note(session=session, detection=detection)
    dataset = session.get(Dataset, pose.dataset_id)
    model_set = session.get(CameraModelSet, detection.model_set_id)
    checks = metric_checks(detection.metrics or {}, shipped_rule())
    return DetectionOut(
        id=detection.id,
        pose_id=detection.pose_id,
        model_set_id=detection.model_set_id,
        dataset_id=pose.dataset_id,
        pose_key=pose.pose_key,
        sol=pose.sol,
        resolution=pose.resolution,
        data_set=pose.data_set,
        fiducial=detection.fiducial,
        ok=detection.ok,
        reason=detection.reason,
        predicted_left=_pair(detection.predicted_left_sample, detection.predicted_left_line),
        predicted_right=_pair(detection.predicted_right_sample, detection.predicted_right_line),
        detected_left=_pair(detection.detected_left_sample, detection.detected_left_line),
        detected_right=_pair(detection.detected_right_sample, detection.detected_right_line),
        score_left=detection.score_left,
        score_right=detection.score_right,
        metrics=detection.metrics,
        auto_verdict=detection.auto_verdict,
        acceptance_margin=None if margin is None or not math.isfinite(margin) else margin,
        near_boundary=near,
        queue_reason=_queue_reason(detection, near, count, policy, note),
        consensus=visible_consensus(detection.consensus, user=user, judged=mine is not None),
        verdict_count=count,
        has_score_map_left=detection.score_map_left_path is not None,
        has_score_map_right=detection.score_map_right_path is not None,
        residual=None if residual is None else ResidualOut.model_validate(residual),
        my_verdict=None if mine is None else mine.verdict,
        reviews=[review_out(r) for r in reviews] if reviews else None,
        rig=dataset.rig.name if dataset is not None else "",
        dataset=dataset.name if dataset is not None else "",
        model_set=model_set.name if model_set is not None else "",
        model_set_version=model_set.version if model_set is not None else 1,
        checks=checks,
        rejected_by=_rejected_by(detection, checks),
    )


def fine_score_map_path(coarse: Path) -> Path:
    """Where the 0.1 px map of a coarse score map is kept (``..._fine.npy`` beside it)."""
    return coarse.with_name(f"{coarse.stem}_fine.npy")


def score_map(
    *, detection: Detection, side: str, data_dir: Path, fine: bool = False
) -> list[list[float]] | None:
    """The coarse (or fine) score map of one camera as nested lists (rows = lines), or None."""
    relative = detection.score_map_left_path if side == "left" else detection.score_map_right_path
    if relative is None:
        return None
    path = data_dir / relative
    if fine:
        path = fine_score_map_path(path)
    if not path.is_file():
        return None
    values: list[list[float]] = np.load(path).astype(float).tolist()
    return values
