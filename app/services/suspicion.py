"""The review queue's rank, stored with each detection so that the database orders the queue.

A detection's place in the queue ("most suspect first", :mod:`app.services.detections`) depends
only on the detection and its residual, so it is kept in three columns of ``detection``:

``suspicion_tier``
    0 over the spec, 1 rejected near the acceptance boundary, 2 other rejected, 3 the rest;
``suspicion_key``
    within a tier, smaller first: minus the residual length (longest first) in tiers 0, 2 and
    3, the distance to the boundary ``|margin|`` in tier 1; :data:`LAST` when there is none;
``near_boundary``
    the rule rejected it within :data:`BOUNDARY_FRACTION` of its thresholds.

The queue is ordered by ``(suspicion_tier, suspicion_key, id)``, an index of those columns.
``verdict_count`` (the number of current reviews) is kept by
:func:`app.services.consensus.recompute_consensus`.

The columns are kept up to date by a ``before_flush`` hook for detections and residuals written
through the ORM, by :func:`refresh_suspicion` after bulk upserts (the pipeline's store step),
and by :func:`backfill_suspicion` for rows inserted in bulk (migrations, benchmark databases).
Each of them also refreshes ``queued`` (:func:`app.services.consensus.refresh_queued`), which
reads the rank: an ``after_flush`` hook for the ORM writes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, cast

from sqlalchemy import Connection, Table, bindparam, event, func, select, update
from sqlalchemy.orm import Session, UOWTransaction

from app.models import Detection, Residual, Review
from app.services.consensus import refresh_queued
from kvres_core.detection.acceptance import AcceptanceRule, rule_from_dict
from kvres_core.errors import ConfigurationError

__all__ = [
    "BOUNDARY_FRACTION",
    "LAST",
    "Suspicion",
    "acceptance_margin",
    "backfill_suspicion",
    "metric_value",
    "near_boundary",
    "refresh_suspicion",
    "shipped_rule",
    "suspicion_of",
]

BOUNDARY_FRACTION = 0.25
"""A rejected detection is near the boundary when its margin is at least -0.25."""

LAST = 1.0e300
"""The key of a detection without the measure its tier orders by: after every other."""

_CHUNK = 100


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


def metric_value(metrics: Mapping[str, Any], name: str, sense: str) -> float | None:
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
        value = metric_value(metrics, name, threshold.sense)
        if value is None:
            continue
        if not math.isfinite(value):
            margins.append(-math.inf)
            continue
        scale = max(abs(threshold.value), 1e-9)
        delta = value - threshold.value if threshold.sense == "min" else threshold.value - value
        margins.append(delta / scale)
    return min(margins) if margins else None


def _near(auto_verdict: str | None, margin: float | None, fraction: float) -> bool:
    if auto_verdict != "rejected":
        return False
    # Without a measurable margin every rejection may be near the boundary.
    return margin is None or margin >= -fraction


def near_boundary(detection: Detection, *, fraction: float = BOUNDARY_FRACTION) -> bool:
    """Whether the rule rejected the detection within ``fraction`` of its thresholds."""
    margin = acceptance_margin(detection.metrics or {}, shipped_rule())
    return _near(detection.auto_verdict, margin, fraction)


@dataclass(frozen=True)
class Suspicion:
    """The stored rank of a detection (module docstring)."""

    tier: int
    key: float
    near_boundary: bool

    def columns(self) -> dict[str, Any]:
        return {
            "suspicion_tier": self.tier,
            "suspicion_key": self.key,
            "near_boundary": self.near_boundary,
        }


def suspicion_of(
    *,
    metrics: Mapping[str, Any] | None,
    auto_verdict: str | None,
    residual_mm: float | None,
    over_spec: bool | None,
) -> Suspicion:
    """The queue rank of a detection with these metrics, verdict and residual.

    >>> suspicion_of(metrics={}, auto_verdict="accepted", residual_mm=12.5, over_spec=True)
    Suspicion(tier=0, key=-12.5, near_boundary=False)
    """
    margin = acceptance_margin(metrics or {}, shipped_rule())
    near = _near(auto_verdict, margin, BOUNDARY_FRACTION)
    length = -float(residual_mm) if residual_mm is not None else LAST
    if over_spec:
        return Suspicion(0, length, near)
    if near:
        distance = abs(margin) if margin is not None and math.isfinite(margin) else LAST
        return Suspicion(1, distance, near)
    return Suspicion(2 if auto_verdict == "rejected" else 3, length, near)


def _chunks(ids: Sequence[int]) -> Iterable[list[int]]:
    for start in range(0, len(ids), _CHUNK):
        yield list(ids[start : start + _CHUNK])


_ROWS = (
    select(
        Detection.id,
        Detection.metrics,
        Detection.auto_verdict,
        Residual.residual_mm,
        Residual.over_spec,
        Detection.suspicion_tier,
        Detection.suspicion_key,
        Detection.near_boundary,
    )
    .select_from(Detection)
    .outerjoin(Residual, Residual.detection_id == Detection.id)
)

_DETECTIONS = cast(Table, Detection.__table__)
_UPDATE = (
    update(_DETECTIONS)
    .where(_DETECTIONS.c.id == bindparam("detection_id"))
    .values(
        suspicion_tier=bindparam("tier"),
        suspicion_key=bindparam("key"),
        near_boundary=bindparam("near"),
    )
)


def _store(connection: Connection | Session, rows: Iterable[Any]) -> int:
    changes = []
    for row in rows:
        s = suspicion_of(
            metrics=row.metrics,
            auto_verdict=row.auto_verdict,
            residual_mm=row.residual_mm,
            over_spec=row.over_spec,
        )
        if (row.suspicion_tier, row.suspicion_key, row.near_boundary) != (
            s.tier,
            s.key,
            s.near_boundary,
        ):
            changes.append(
                {"detection_id": row.id, "tier": s.tier, "key": s.key, "near": s.near_boundary}
            )
    if changes:
        connection.execute(_UPDATE, changes)
    return len(changes)


def refresh_suspicion(*, session: Session, detection_ids: Iterable[int]) -> int:
    """Recompute and store the rank of these detections; returns how many changed."""
    changed = 0
    for chunk in _chunks(sorted(set(detection_ids))):
        changed += _store(session, session.execute(_ROWS.where(Detection.id.in_(chunk))))
        refresh_queued(session, _DETECTIONS.c.id.in_(chunk))
    return changed


def backfill_suspicion(
    connection: Connection, *, after_id: int = 0, batch: int = 2000, queued: bool = True
) -> None:
    """Rank every detection with an id over ``after_id``, count its verdicts and (``queued``)
    store whether it needs verdicts, in batches of ids (for rows inserted in bulk; migration
    0003 ran before ``queued`` existed)."""
    last = after_id
    while True:
        rows = list(
            connection.execute(_ROWS.where(Detection.id > last).order_by(Detection.id).limit(batch))
        )
        if not rows:
            break
        _store(connection, rows)
        last = rows[-1].id
    counts = select(func.count()).where(Review.detection_id == _DETECTIONS.c.id).scalar_subquery()
    connection.execute(
        update(_DETECTIONS).where(_DETECTIONS.c.id > after_id).values(verdict_count=counts)
    )
    if queued:
        refresh_queued(connection, _DETECTIONS.c.id > after_id)


def _residuals(
    session: Session, detections: Sequence[Detection], written: Mapping[int, Residual]
) -> dict[int, tuple[float | None, bool | None]]:
    """(length, over spec) of each detection's residual by ``id(detection)``: the residual
    being written, else the stored one (read in chunks), else the one set on a new detection."""
    out: dict[int, tuple[float | None, bool | None]] = {}
    stored = [d.id for d in detections if d.id is not None and d.id not in written]
    found: dict[int, tuple[float | None, bool | None]] = {}
    with session.no_autoflush:
        for chunk in _chunks(stored):
            query = select(Residual.detection_id, Residual.residual_mm, Residual.over_spec)
            for detection_id, mm, over in session.execute(
                query.where(Residual.detection_id.in_(chunk))
            ):
                found[detection_id] = (mm, over)
    for d in detections:
        residual = written.get(d.id) if d.id is not None else d.__dict__.get("residual")
        if residual is not None and residual not in session.deleted:
            out[id(d)] = (residual.residual_mm, residual.over_spec)
        else:
            out[id(d)] = found.get(d.id, (None, None)) if d.id is not None else (None, None)
    return out


@event.listens_for(Session, "before_flush")
def _rank_on_flush(session: Session, _context: UOWTransaction, _instances: object) -> None:
    """Keep the rank of detections and residuals written through the ORM."""
    changed = [o for o in (*session.new, *session.dirty) if isinstance(o, Detection | Residual)]
    if not changed:
        return
    written = {o.detection_id: o for o in changed if isinstance(o, Residual)}
    detections: dict[int, Detection] = {}
    for obj in changed:
        if isinstance(obj, Detection):
            detections[id(obj)] = obj
            continue
        with session.no_autoflush:
            owner = obj.__dict__.get("detection") or session.get(Detection, obj.detection_id)
        if owner is not None:
            detections[id(owner)] = owner
    residuals = _residuals(session, list(detections.values()), written)
    for key, detection in detections.items():
        residual_mm, over_spec = residuals[key]
        s = suspicion_of(
            metrics=detection.metrics,
            auto_verdict=detection.auto_verdict,
            residual_mm=residual_mm,
            over_spec=over_spec,
        )
        for name, value in s.columns().items():
            if getattr(detection, name) != value:
                setattr(detection, name, value)


@event.listens_for(Session, "after_flush")
def _queued_after_flush(session: Session, _context: UOWTransaction) -> None:
    """Store ``queued`` of the detections whose rank the flush may have changed (in SQL, so it
    runs once the rows are written)."""
    ids = {
        o.id if isinstance(o, Detection) else o.detection_id
        for o in (*session.new, *session.dirty)
        if isinstance(o, Detection | Residual)
    }
    connection = session.connection()
    for chunk in _chunks(sorted(i for i in ids if i is not None)):
        refresh_queued(connection, _DETECTIONS.c.id.in_(chunk))
