"""The curation history: one append-only table of who did what, when.

Every verdict, carried-over verdict, adjudication, reopened adjudication, policy change,
export, refit and role change adds one :class:`~app.models.AuditEvent`; nothing ever changes
or removes one (the ORM refuses to: :func:`_refuse_change`). Reading it applies blind mode: a
reviewer sees another reviewer's verdict events only on detections they judged themselves.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import event, select
from sqlalchemy.orm import Session

from app.models import AuditEvent, Detection, Pose, Review, User, utcnow

__all__ = [
    "AUDIT_ACTIONS",
    "AuditLocked",
    "audit_history",
    "record_detection_event",
    "record_event",
    "sees_all",
]

AUDIT_ACTIONS = (
    "review",
    "withdraw",
    "undo",
    "carry_over",
    "adjudicate",
    "reopen",
    "policy",
    "export",
    "refit",
    "role",
)
_VERDICT_ACTIONS = frozenset({"review", "withdraw", "undo", "carry_over", "adjudicate", "reopen"})


class AuditLocked(RuntimeError):
    """Raised on an attempt to change or delete an audit event."""


@event.listens_for(AuditEvent, "before_update")
@event.listens_for(AuditEvent, "before_delete")
def _refuse_change(_mapper: Any, _connection: Any, target: AuditEvent) -> None:
    raise AuditLocked(f"audit event {target.id} is append-only and cannot be changed")


def sees_all(user: User) -> bool:
    """Leads and admins see every verdict (blind mode applies to reviewers only)."""
    return user.role in ("admin", "lead")


def record_event(
    *,
    session: Session,
    user: User | None,
    action: str,
    dataset_id: int | None,
    detection_id: int | None = None,
    detail: dict[str, Any] | None = None,
) -> AuditEvent:
    """Append one event to the history."""
    if action not in AUDIT_ACTIONS:
        raise ValueError(f"audit action must be one of {AUDIT_ACTIONS}, got {action!r}")
    row = AuditEvent(
        at=utcnow(),
        user_id=None if user is None else user.id,
        username="" if user is None else user.username,
        action=action,
        dataset_id=dataset_id,
        detection_id=detection_id,
        detail=detail or {},
    )
    session.add(row)
    session.flush()
    return row


def record_detection_event(
    *,
    session: Session,
    user: User | None,
    action: str,
    detection: Detection,
    detail: dict[str, Any] | None = None,
) -> AuditEvent:
    """:func:`record_event` of one detection, filed under the dataset of its pose."""
    dataset_id = session.scalar(select(Pose.dataset_id).where(Pose.id == detection.pose_id))
    return record_event(
        session=session,
        user=user,
        action=action,
        dataset_id=dataset_id,
        detection_id=detection.id,
        detail=detail,
    )


def audit_history(
    *,
    session: Session,
    user: User,
    dataset_id: int | None = None,
    detection_id: int | None = None,
    limit: int = 1000,
) -> list[AuditEvent]:
    """The events of a dataset or a detection, oldest first, as ``user`` may see them."""
    query = select(AuditEvent).order_by(AuditEvent.id)
    if dataset_id is not None:
        query = query.where(AuditEvent.dataset_id == dataset_id)
    if detection_id is not None:
        query = query.where(AuditEvent.detection_id == detection_id)
    events = list(session.scalars(query))
    if not sees_all(user):
        judged = set(session.scalars(select(Review.detection_id).where(Review.user_id == user.id)))
        events = [
            e
            for e in events
            if e.action not in _VERDICT_ACTIONS
            or e.user_id == user.id
            or (e.detection_id is not None and e.detection_id in judged)
        ]
    return events[-limit:] if limit else events
