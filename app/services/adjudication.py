"""Adjudication: a lead settles a disputed or unsure detection with a verdict and a reason.

Every adjudication is kept; the latest one stands (``active``) until a reviewer changes a
verdict on the detection, which reopens it (:func:`reopen_adjudication`) and puts the
detection back to what its verdicts say (usually ``disputed``, so back in the lead's queue).
Only leads and admins adjudicate (:func:`app.services.audit.sees_all`).
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import rows_of_detection
from app.core.errors import AppError
from app.models import Adjudication, Detection, Pose, Residual, User, utcnow
from app.services.audit import record_detection_event, sees_all
from app.services.consensus import TO_ADJUDICATE, recompute_consensus

__all__ = [
    "ADJUDICATION_VERDICTS",
    "adjudicate",
    "adjudication_queue",
    "adjudications_of",
    "reopen_adjudication",
]

ADJUDICATION_VERDICTS = ("found", "not_found")


def adjudicate(
    *, session: Session, detection: Detection, user: User, verdict: str, reason: str
) -> Adjudication:
    """Settle ``detection`` (lead or admin only; 403 otherwise, 409 when not in dispute)."""
    if not sees_all(user):
        raise AppError(
            "forbidden_lead", action=f"POST /api/v1/detections/{detection.id}/adjudication"
        )
    if verdict not in ADJUDICATION_VERDICTS:
        raise ValueError(f"verdict must be one of {ADJUDICATION_VERDICTS}, got {verdict!r}")
    if not reason.strip():
        raise AppError("bad_adjudication", reason="an adjudication needs a reason, got none")
    state = recompute_consensus(session=session, detection_ids=[detection.id])[detection.id]
    if state not in TO_ADJUDICATE and not state.startswith("adjudicated_"):
        raise AppError("not_adjudicable", id=detection.id, state=state)
    for standing in session.scalars(
        select(Adjudication).where(Adjudication.detection_id == detection.id, Adjudication.active)
    ):
        standing.active = False
    row = Adjudication(
        detection_id=detection.id,
        user_id=user.id,
        verdict=verdict,
        reason=reason.strip(),
        active=True,
        created_at=utcnow(),
    )
    session.add(row)
    session.flush()
    record_detection_event(
        session=session,
        user=user,
        action="adjudicate",
        detection=detection,
        detail={"verdict": verdict, "reason": row.reason, "was": state},
    )
    recompute_consensus(session=session, detection_ids=[detection.id])
    return row


def reopen_adjudication(*, session: Session, detection: Detection, user: User) -> bool:
    """Reopen the standing adjudication of ``detection`` (a reviewer changed a verdict)."""
    standing = list(
        session.scalars(
            select(Adjudication).where(
                Adjudication.detection_id == detection.id, Adjudication.active
            )
        )
    )
    now = utcnow()
    for row in standing:
        row.active = False
        row.reopened_at = now
        record_detection_event(
            session=session,
            user=user,
            action="reopen",
            detection=detection,
            detail={"adjudication_id": row.id, "verdict": row.verdict},
        )
    return bool(standing)


def adjudications_of(*, session: Session, detection: Detection) -> list[Adjudication]:
    """Every adjudication of the detection, oldest first."""
    return rows_of_detection(session, Adjudication, detection.id)


def adjudication_queue(
    *, session: Session, dataset_id: int | None = None, model_set_id: int | None = None
) -> list[Detection]:
    """The detections a lead must settle: disputed first, then unsure; longest residual
    first within each."""
    query = (
        select(Detection, Residual.residual_mm)
        .join(Pose, Pose.id == Detection.pose_id)
        .outerjoin(Residual, Residual.detection_id == Detection.id)
        .where(Detection.consensus.in_(TO_ADJUDICATE))
    )
    if dataset_id is not None:
        query = query.where(Pose.dataset_id == dataset_id)
    if model_set_id is not None:
        query = query.where(Detection.model_set_id == model_set_id)
    rows = list(session.execute(query))
    rows.sort(
        key=lambda r: (
            TO_ADJUDICATE.index(r[0].consensus),
            -(r[1] if r[1] is not None else -1.0),
            r[0].id,
        )
    )
    return [d for d, _ in rows]
