"""Detections for the review queue and the detection page.

The queue (``needs_review``) holds the detections that still lack the number of verdicts their
dataset's review policy asks for (:mod:`app.services.consensus`) and that the policy says must
be reviewed (by default those over the spec and those the acceptance rule rejected *near its
boundary*: every failing metric within ``BOUNDARY_FRACTION`` of its threshold, perhaps a
correct detection wrongly rejected) or that someone began to review; a reviewer's default queue
also leaves out what they judged themselves (``unreviewed_by``): "needs my verdict". Settled
detections (adjudicated) never queue. It is ordered most suspect first:

1. over the spec, longest residual first;
2. rejected near the boundary, closest to it first;
3. other rejected detections, then the rest, longest residual first (none last).

The database does the ranking: each detection stores its rank (:mod:`app.services.suspicion`)
and its number of verdicts, an index orders the queue, and a page is one query that starts
after a *cursor* (the rank of the last row shown, :class:`Cursor`) rather than skipping
``offset`` rows. Filters on metrics (``metric_ranges``) read the ``metrics`` JSON, so they are
applied in Python to the ranked rows as they stream in. The queue's length is counted from the
stored ``detection.queued`` flag and the reviewer's own verdicts (:func:`_tally`), on indexes.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter
from sqlalchemy import Select, exists, false, func, not_, select, true, tuple_
from sqlalchemy.orm import Session, contains_eager, defer, joinedload

from app.models import (
    CameraModelSet,
    Dataset,
    Detection,
    Pose,
    Residual,
    Review,
    ReviewPolicy,
    Rig,
    User,
)
from app.schemas import DetectionOut, MetricCheckOut, ResidualOut, ReviewOut
from app.services.audit import sees_all
from app.services.carry_over import CARRY_TOLERANCE_PX, distance_px
from app.services.consensus import (
    DEFAULT_POLICY,
    Policy,
    needs_verdicts,
    policies,
    visible_consensus,
)
from app.services.queue_checks import metric_checks
from app.services.suspicion import (
    BOUNDARY_FRACTION,
    acceptance_margin,
    metric_value,
    near_boundary,
    shipped_rule,
)
from app.services.versions import FigureCache, current

__all__ = [
    "BOUNDARY_FRACTION",
    "Cursor",
    "MetricRange",
    "QueueFilter",
    "QueuePage",
    "acceptance_margin",
    "detection_out",
    "detection_outs",
    "fine_score_map_path",
    "list_detections",
    "near_boundary",
    "queue_page",
    "queue_position",
    "review_out",
    "score_map",
    "shipped_rule",
]

QUEUED = FigureCache(maxsize=64)
"""The number of detections that need verdicts, per dataset and model set, by data version."""

_CHUNK = 100
_STREAM = 500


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


@dataclass(frozen=True)
class Cursor:
    """A place in the queue: the rank ``(tier, key, id)`` of the last row of a page.

    >>> Cursor.decode(Cursor(1, 0.125, 42).encode())
    Cursor(tier=1, key=0.125, id=42)
    """

    tier: int
    key: float
    id: int

    def encode(self) -> str:
        text = json.dumps([self.tier, self.key, self.id])
        return base64.urlsafe_b64encode(text.encode()).decode().rstrip("=")

    @classmethod
    def decode(cls, text: str) -> Cursor:
        """The cursor of :meth:`encode`; ValueError naming what is wrong otherwise."""
        try:
            raw = base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))
            tier, key, id_ = json.loads(raw)
        except (binascii.Error, ValueError, TypeError, UnicodeDecodeError):
            raise ValueError(f"cursor must be a cursor the queue gave, got {text!r}") from None
        if not (
            isinstance(tier, int)
            and isinstance(key, int | float)
            and isinstance(id_, int)
            and abs(tier) < 2**15
            and abs(id_) < 2**63
            and math.isfinite(key)
        ):
            raise ValueError(f"cursor must be a cursor the queue gave, got {text!r}")
        return cls(tier, float(key), id_)

    @classmethod
    def of(cls, detection: Detection) -> Cursor:
        return cls(detection.suspicion_tier, detection.suspicion_key, detection.id)


@dataclass(frozen=True)
class QueuePage:
    """One page of the queue, the length of the whole queue (None when not counted), and the
    cursor of the next page (None at the end)."""

    detections: list[Detection]
    total: int | None
    next_cursor: str | None


def _in_ranges(metrics: Mapping[str, Any], ranges: Sequence[MetricRange]) -> bool:
    for r in ranges:
        value = metric_value(metrics, r.name, "max")
        if value is None or not math.isfinite(value):
            return False
        if (r.low is not None and value < r.low) or (r.high is not None and value > r.high):
            return False
    return True


_RANK = (Detection.suspicion_tier, Detection.suspicion_key, Detection.id)


def _joined_policy(name: str) -> Any:
    """The policy's field of the joined ``review_policy`` row, the default's without one."""
    default = getattr(DEFAULT_POLICY, name)
    if isinstance(default, bool):
        return func.coalesce(getattr(ReviewPolicy, name), true() if default else false())
    return func.coalesce(getattr(ReviewPolicy, name), default)


def _needs_verdicts() -> Any:
    """The policy's test (module docstring) on the stored rank and verdict count."""
    return needs_verdicts(_joined_policy)


def _where(query: Select[Any], filters: QueueFilter, *, residual_joined: bool) -> Select[Any]:
    """``query`` (from detection joined to its pose) with the filters' joins and conditions."""
    conditions: list[Any] = []
    if filters.dataset_id is not None:
        conditions.append(Pose.dataset_id == filters.dataset_id)
    if filters.rig_id is not None:
        rigs = select(Dataset.id).where(Dataset.rig_id == filters.rig_id)
        conditions.append(Pose.dataset_id.in_(rigs.scalar_subquery()))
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
    if filters.residual_min_mm is not None or filters.residual_max_mm is not None:
        if not residual_joined:
            query = query.join(Residual, Residual.detection_id == Detection.id)
        if filters.residual_min_mm is not None:
            conditions.append(Residual.residual_mm >= filters.residual_min_mm)
        if filters.residual_max_mm is not None:
            conditions.append(Residual.residual_mm <= filters.residual_max_mm)
    if filters.unreviewed_by is not None:
        mine = exists().where(
            Review.detection_id == Detection.id, Review.user_id == filters.unreviewed_by
        )
        conditions.append(not_(mine))
    if filters.needs_review:
        query = query.outerjoin(ReviewPolicy, ReviewPolicy.dataset_id == Pose.dataset_id)
        conditions.append(_needs_verdicts())
    return query.where(*conditions) if conditions else query


def _after(query: Select[Any], cursor: Cursor | None) -> Select[Any]:
    if cursor is None:
        return query
    return query.where(tuple_(*_RANK) > tuple_(cursor.tier, cursor.key, cursor.id))


def _rows_query(filters: QueueFilter, cursor: Cursor | None) -> Select[Any]:
    """Detections with their pose and residual loaded, in queue order, after ``cursor``."""
    query = (
        select(Detection)
        .join(Pose, Pose.id == Detection.pose_id)
        .outerjoin(Residual, Residual.detection_id == Detection.id)
        .options(
            # Only what the API view shows: the poses' joint angles and extras stay unread.
            contains_eager(Detection.pose).load_only(
                Pose.dataset_id, Pose.pose_key, Pose.sol, Pose.resolution, Pose.data_set
            ),
            contains_eager(Detection.residual),
            defer(Detection.detector_config),
        )
    )
    query = _where(query, filters, residual_joined=True)
    return _after(query, cursor).order_by(*_RANK)


def _ids_query(filters: QueueFilter, *columns: Any) -> Select[Any]:
    query = select(*columns).select_from(Detection).join(Pose, Pose.id == Detection.pose_id)
    return _where(query, filters, residual_joined=False)


def _stream(
    session: Session, filters: QueueFilter, cursor: Cursor | None, offset: int, limit: int
) -> Iterator[Detection]:
    """At most ``limit`` detections of the queue after ``cursor`` and ``offset`` more, in
    order; with metric ranges the ranked rows stream in and are tested here."""
    query = _rows_query(filters, cursor)
    if not filters.metric_ranges:
        yield from session.scalars(query.offset(offset or None).limit(limit))
        return
    result = session.scalars(query.execution_options(yield_per=_STREAM))
    try:
        kept = (d for d in result if _in_ranges(d.metrics or {}, filters.metric_ranges))
        yield from islice(kept, offset, offset + limit)
    finally:
        result.close()


# The filters :func:`_tally` counts on indexes; any other goes through the queue's own query.
_TALLIED = frozenset({"dataset_id", "model_set_id", "needs_review", "unreviewed_by"})


def _tally(session: Session, filters: QueueFilter) -> int | None:
    """The length of the review queue from the stored ``queued`` flag, or None when
    ``filters`` hold more than a dataset and model set.

    "Needs my verdict" is what needs verdicts less what of it the reviewer judged: one count
    on ``ix_detection_queued`` and one on the reviewer's verdicts (``ix_review_user``), not a
    test of every queued detection against the reviewer's verdicts. The first, which grows
    with the queue, is kept (:data:`QUEUED`) under the data versions read before it
    (:mod:`app.services.versions`): counted again after any write of detections or reviews.
    """
    if not filters.needs_review or any(
        getattr(filters, f.name) not in (None, (), False)
        for f in fields(filters)
        if f.name not in _TALLIED
    ):
        return None

    def narrowed(query: Select[Any]) -> Select[Any]:
        query = query.where(Detection.queued)
        if filters.model_set_id is not None:
            query = query.where(Detection.model_set_id == filters.model_set_id)
        if filters.dataset_id is not None:
            query = query.join(Pose, Pose.id == Detection.pose_id).where(
                Pose.dataset_id == filters.dataset_id
            )
        return query

    pair = (current(session), filters.model_set_id, filters.dataset_id)
    total = QUEUED.get(
        ("queued", *pair),
        lambda: session.scalar(narrowed(select(func.count()).select_from(Detection))) or 0,
    )
    if filters.unreviewed_by is not None:
        judged = (
            select(func.count())
            .select_from(Review)
            .join(Detection, Detection.id == Review.detection_id)
            .where(Review.user_id == filters.unreviewed_by)
        )
        total -= session.scalar(narrowed(judged)) or 0
    return total


def _count(session: Session, filters: QueueFilter, before: Cursor | None = None) -> int:
    """The length of the queue (of the part of it before ``before``)."""
    if before is None:
        tallied = _tally(session, filters)
        if tallied is not None:
            return tallied
    if filters.metric_ranges:
        query = _ids_query(filters, Detection.metrics)
        if before is not None:
            query = query.where(tuple_(*_RANK) < tuple_(before.tier, before.key, before.id))
        rows = session.execute(query.execution_options(yield_per=_STREAM))
        return sum(1 for (metrics,) in rows if _in_ranges(metrics or {}, filters.metric_ranges))
    query = _ids_query(filters, func.count())
    if before is not None:
        query = query.where(tuple_(*_RANK) < tuple_(before.tier, before.key, before.id))
    return session.scalar(query) or 0


def queue_page(
    *,
    session: Session,
    filters: QueueFilter,
    limit: int = 100,
    cursor: Cursor | None = None,
    offset: int = 0,
    count: bool = True,
) -> QueuePage:
    """``limit`` detections of the queue after ``cursor`` (and ``offset`` more skipped, the
    old way of paging), the queue's length when ``count``, and the next page's cursor."""
    found = list(islice(_stream(session, filters, cursor, offset, limit + 1), limit + 1))
    more = len(found) > limit
    found = found[:limit]
    total = _count(session, filters) if count else None
    following = Cursor.of(found[-1]).encode() if more and found else None
    return QueuePage(found, total, following)


def list_detections(
    *, session: Session, filters: QueueFilter, offset: int = 0, limit: int = 100
) -> list[Detection]:
    """Detections matching ``filters``, most suspect first (module docstring)."""
    page = queue_page(session=session, filters=filters, offset=offset, limit=limit, count=False)
    return page.detections


def queue_position(*, session: Session, filters: QueueFilter, detection_id: int) -> tuple[int, int]:
    """(0-based index of the detection in the queue or -1, length of the queue)."""
    total = _count(session, filters)
    query = _ids_query(filters, Detection.id, *_RANK[:2], Detection.metrics).where(
        Detection.id == detection_id
    )
    row = session.execute(query).first()
    if row is None or (
        filters.metric_ranges and not _in_ranges(row.metrics or {}, filters.metric_ranges)
    ):
        return -1, total
    here = Cursor(row.suspicion_tier, row.suspicion_key, row.id)
    return _count(session, filters, before=here), total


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


def _queue_reason(detection: Detection, count: int, policy: Policy, note: str) -> str:
    """Why the detection is (or would be) in the queue: what makes it suspect, how many
    verdicts it has of how many, and whether verdicts of its pose carried over."""
    reasons = []
    if detection.suspicion_tier == 0:
        reasons.append("over spec")
    if detection.near_boundary:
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


def _chunks(values: Sequence[int]) -> Iterator[list[int]]:
    ordered = sorted(set(values))
    for start in range(0, len(ordered), _CHUNK):
        yield ordered[start : start + _CHUNK]


@dataclass(frozen=True)
class _Context:
    """What the API view of a page of detections needs beyond the rows, read in batches."""

    reviews: dict[int, list[Review]]
    datasets: dict[int, tuple[str, str]]
    model_sets: dict[int, tuple[str, int]]
    policies: dict[int, Policy]
    notes: dict[int, str]


def _carry_over_notes(
    session: Session,
    detections: Sequence[Detection],
    reviews: Mapping[int, list[Review]],
    model_sets: dict[int, tuple[str, int]],
) -> dict[int, str]:
    """:func:`app.services.carry_over.carry_over_note` of each detection, in batches."""
    notes: dict[int, str] = {}
    unjudged = []
    for d in detections:
        carried = next(
            (
                r.carried_from_detection_id
                for r in reviews.get(d.id, [])
                if r.carried_from_detection_id
            ),
            None,
        )
        if carried is not None:
            notes[d.id] = f"verdicts carried over from detection {carried}"
        elif not reviews.get(d.id):
            unjudged.append(d)
    if not unjudged:
        return notes
    # Two lookups by index, the poses' detections then which of them have verdicts of their
    # own, so that no plan starts from the whole review table (nor needs fresh statistics).
    twins: dict[tuple[int, str], list[Detection]] = defaultdict(list)
    for chunk in _chunks([d.pose_id for d in unjudged]):
        candidates = {
            o.id: o for o in session.scalars(select(Detection).where(Detection.pose_id.in_(chunk)))
        }
        for ids in _chunks(list(candidates)):
            judged = select(Review.detection_id).where(
                Review.detection_id.in_(ids), Review.carried_from_detection_id.is_(None)
            )
            for other_id in set(session.scalars(judged)):
                other = candidates[other_id]
                twins[(other.pose_id, other.fiducial)].append(other)
    for group in twins.values():
        group.sort(key=lambda o: o.id)
    missing = {o.model_set_id for group in twins.values() for o in group} - set(model_sets)
    if missing:
        names = select(CameraModelSet.id, CameraModelSet.name, CameraModelSet.version)
        for chunk in _chunks(list(missing)):
            for id_, name, version in session.execute(names.where(CameraModelSet.id.in_(chunk))):
                model_sets[id_] = (name, version)
    for d in unjudged:
        others = [o for o in twins.get((d.pose_id, d.fiducial), []) if o.id != d.id]
        if not others:
            continue
        best = min(others, key=lambda o: (distance_px(d, o), o.id))
        far = distance_px(d, best)
        name, version = model_sets.get(best.model_set_id, ("", 0))
        label = f" ({name} v{version})" if name else ""
        distance = "no position" if math.isinf(far) else f"{far:.2f} px"
        notes[d.id] = (
            f"new work: the judged detection {best.id}{label} of this pose is "
            f"{distance} away, over the {CARRY_TOLERANCE_PX} px tolerance"
        )
    return notes


def _context(session: Session, detections: Sequence[Detection]) -> _Context:
    """Reviews (with their reviewers), dataset and model set names, policies and carry-over
    notes of the detections: a few queries in chunks of ids, none per detection."""
    reviews: dict[int, list[Review]] = defaultdict(list)
    for chunk in _chunks([d.id for d in detections]):
        query = (
            select(Review)
            .where(Review.detection_id.in_(chunk))
            .options(joinedload(Review.user))
            .order_by(Review.id)
        )
        for review in session.scalars(query):
            reviews[review.detection_id].append(review)
    dataset_ids = {d.pose.dataset_id for d in detections}
    datasets: dict[int, tuple[str, str]] = {}
    named = select(Dataset.id, Dataset.name, Rig.name).join(Rig, Rig.id == Dataset.rig_id)
    for chunk in _chunks(list(dataset_ids)):
        for id_, name, rig in session.execute(named.where(Dataset.id.in_(chunk))):
            datasets[id_] = (name, rig)
    model_sets: dict[int, tuple[str, int]] = {}
    versions = select(CameraModelSet.id, CameraModelSet.name, CameraModelSet.version)
    for chunk in _chunks([d.model_set_id for d in detections]):
        for id_, name, version in session.execute(versions.where(CameraModelSet.id.in_(chunk))):
            model_sets[id_] = (name, version)
    notes = _carry_over_notes(session, detections, reviews, model_sets)
    return _Context(
        reviews=reviews,
        datasets=datasets,
        model_sets=model_sets,
        policies=policies(session=session, dataset_ids=dataset_ids),
        notes=notes,
    )


_RESIDUAL_FIELDS = tuple(ResidualOut.model_fields)
_OUTS = TypeAdapter(list[DetectionOut])


def _out(detection: Detection, user: User, context: _Context) -> dict[str, Any]:
    """The fields of the detection's :class:`DetectionOut`, checked with the page's others."""
    reviews = context.reviews.get(detection.id, [])
    count = len(reviews)
    mine = next((r for r in reviews if r.user_id == user.id), None)
    visible = reviews if sees_all(user) or mine is not None else []
    residual = detection.residual
    margin = acceptance_margin(detection.metrics or {}, shipped_rule())
    pose = detection.pose
    policy = context.policies.get(pose.dataset_id, DEFAULT_POLICY)
    dataset, rig = context.datasets.get(pose.dataset_id, ("", ""))
    model_set, version = context.model_sets.get(detection.model_set_id, ("", 1))
    checks = metric_checks(detection.metrics or {}, shipped_rule())
    note = context.notes.get(detection.id, "")
    return dict(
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
        near_boundary=detection.near_boundary,
        queue_reason=_queue_reason(detection, count, policy, note),
        consensus=visible_consensus(detection.consensus, user=user, judged=mine is not None),
        verdict_count=count,
        has_score_map_left=detection.score_map_left_path is not None,
        has_score_map_right=detection.score_map_right_path is not None,
        residual=None
        if residual is None
        else {name: getattr(residual, name) for name in _RESIDUAL_FIELDS},
        my_verdict=None if mine is None else mine.verdict,
        reviews=[review_out(r) for r in visible] if visible else None,
        rig=rig,
        dataset=dataset,
        model_set=model_set,
        model_set_version=version,
        checks=checks,
        rejected_by=_rejected_by(detection, checks),
    )


def detection_outs(
    *, session: Session, detections: Sequence[Detection], user: User
) -> list[DetectionOut]:
    """The API views of a page of detections (as :func:`detection_out`), read in batches."""
    if not detections:
        return []
    context = _context(session, detections)
    # One validation of the whole page (in pydantic's core), not one per row and nested model.
    return _OUTS.validate_python([_out(d, user, context) for d in detections])


def detection_out(*, session: Session, detection: Detection, user: User) -> DetectionOut:
    """The API view of a detection, with the reviews ``user`` may see (blind mode)."""
    return detection_outs(session=session, detections=[detection], user=user)[0]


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
