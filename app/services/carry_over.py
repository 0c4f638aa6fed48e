"""Verdicts follow the pose: carry them over to another model set's detection of it.

A reviewer's verdict says whether the plate was found *at that image position*. When a new
detection (another model set, the same pose and fiducial) lands within
:data:`CARRY_TOLERANCE_PX` of a judged one in *both* images (Euclidean distance of the
detected (sample, line) in the left and in the right image), its verdicts, and a standing
adjudication, are copied to it, marked ``carried_from_detection_id``; each copy is an event
of the curation history. Otherwise the new detection is new work, and
:func:`carry_over_note` says why (the nearest judged detection and how far it is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import upsert
from app.models import (
    Adjudication,
    CameraModelSet,
    Detection,
    Review,
    ReviewEvent,
    utcnow,
)
from app.services.audit import record_detection_event
from app.services.consensus import recompute_consensus

__all__ = [
    "CARRY_TOLERANCE_PX",
    "Match",
    "carry_over_note",
    "carry_over_verdicts",
    "distance_px",
    "nearest_judged",
]

CARRY_TOLERANCE_PX = 0.5
"""Largest distance (px, in each image) at which verdicts carry over."""


@dataclass(frozen=True)
class Match:
    """The nearest judged detection of the same pose and fiducial, and its distance (px)."""

    source: Detection
    distance_px: float


def distance_px(a: Detection, b: Detection) -> float:
    """The larger of the left and right distances between the detected positions (inf when
    either lacks one)."""
    worst = 0.0
    for side in ("left", "right"):
        pa = (getattr(a, f"detected_{side}_sample"), getattr(a, f"detected_{side}_line"))
        pb = (getattr(b, f"detected_{side}_sample"), getattr(b, f"detected_{side}_line"))
        if None in pa or None in pb:
            return math.inf
        worst = max(worst, math.hypot(pa[0] - pb[0], pa[1] - pb[1]))
    return worst


def nearest_judged(*, session: Session, detection: Detection) -> Match | None:
    """The nearest other-model-set detection of the same pose and fiducial that has verdicts
    of its own (not carried), or None when there is none."""
    judged = select(Review.detection_id).where(Review.carried_from_detection_id.is_(None))
    others = list(
        session.scalars(
            select(Detection).where(
                Detection.pose_id == detection.pose_id,
                Detection.fiducial == detection.fiducial,
                Detection.id != detection.id,
                Detection.id.in_(judged),
            )
        )
    )
    if not others:
        return None
    best = min(others, key=lambda o: (distance_px(detection, o), o.id))
    return Match(best, distance_px(detection, best))


def _copy_reviews(session: Session, target: Detection, source: Detection) -> int:
    now = utcnow()
    reviews = list(session.scalars(select(Review).where(Review.detection_id == source.id)))
    rows = [
        {
            "detection_id": target.id,
            "user_id": r.user_id,
            "verdict": r.verdict,
            "comment": r.comment,
            "version": 1,
            "carried_from_detection_id": source.id,
            "created_at": now,
            "updated_at": now,
        }
        for r in reviews
    ]
    upsert(session, Review, rows, keys=("detection_id", "user_id"))
    for copy in session.scalars(
        select(Review).where(
            Review.detection_id == target.id, Review.carried_from_detection_id == source.id
        )
    ):
        session.add(
            ReviewEvent(
                review_id=copy.id,
                detection_id=target.id,
                user_id=copy.user_id,
                version=1,
                verdict=copy.verdict,
                comment=f"carried over from detection {source.id}",
                created_at=now,
            )
        )
    standing = session.scalar(
        select(Adjudication).where(Adjudication.detection_id == source.id, Adjudication.active)
    )
    if standing is not None:
        session.add(
            Adjudication(
                detection_id=target.id,
                user_id=standing.user_id,
                verdict=standing.verdict,
                reason=standing.reason,
                active=True,
                carried_from_detection_id=source.id,
                created_at=now,
            )
        )
    session.flush()
    return len(rows)


def carry_over_verdicts(
    *, session: Session, detection_ids: list[int], tolerance_px: float = CARRY_TOLERANCE_PX
) -> dict[int, int]:
    """Carry verdicts to each unjudged detection of ``detection_ids`` from its nearest judged
    twin within ``tolerance_px``; returns ``{target id: source id}`` of those carried."""
    carried: dict[int, int] = {}
    have_reviews = set(
        session.scalars(select(Review.detection_id).where(Review.detection_id.in_(detection_ids)))
    )
    for detection in session.scalars(select(Detection).where(Detection.id.in_(detection_ids))):
        if detection.id in have_reviews:
            continue
        match = nearest_judged(session=session, detection=detection)
        if match is None or not match.distance_px <= tolerance_px:
            continue
        n = _copy_reviews(session, detection, match.source)
        record_detection_event(
            session=session,
            user=None,
            action="carry_over",
            detection=detection,
            detail={
                "from_detection_id": match.source.id,
                "distance_px": round(match.distance_px, 4),
                "tolerance_px": tolerance_px,
                "verdicts": n,
            },
        )
        carried[detection.id] = match.source.id
    if carried:
        recompute_consensus(session=session, detection_ids=list(carried))
    return carried


def carry_over_note(*, session: Session, detection: Detection) -> str:
    """Why a detection of a pose judged with another model set is (or is not) new work."""
    carried_from = session.scalar(
        select(Review.carried_from_detection_id).where(
            Review.detection_id == detection.id, Review.carried_from_detection_id.is_not(None)
        )
    )
    if carried_from is not None:
        return f"verdicts carried over from detection {carried_from}"
    has_own = session.scalar(select(Review.id).where(Review.detection_id == detection.id))
    if has_own is not None:
        return ""
    match = nearest_judged(session=session, detection=detection)
    if match is None:
        return ""
    model_set = session.get(CameraModelSet, match.source.model_set_id)
    label = "" if model_set is None else f" ({model_set.name} v{model_set.version})"
    distance = "no position" if math.isinf(match.distance_px) else f"{match.distance_px:.2f} px"
    return (
        f"new work: the judged detection {match.source.id}{label} of this pose is "
        f"{distance} away, over the {CARRY_TOLERANCE_PX} px tolerance"
    )
