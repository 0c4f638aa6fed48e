"""Reviews: one current verdict per reviewer and detection, every change kept.

A reviewer's second verdict on the same detection updates their :class:`~app.models.Review`
(``version`` + 1) and adds a :class:`~app.models.ReviewEvent`; two reviewers' verdicts are two
reviews. Blind mode: :func:`visible_reviews` shows others' verdicts on a detection only to a
reviewer who has given theirs (leads and admins see all).

Each verdict is also an event of the curation history (:mod:`app.services.audit`); a changed
verdict reopens a standing adjudication; the detection's consensus is recomputed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import rows_of_detection, upsert
from app.core.errors import AppError
from app.models import (
    AuditEvent,
    Detection,
    Pose,
    Review,
    ReviewEvent,
    ReviewWithdrawal,
    User,
    utcnow,
)
from app.services.adjudication import reopen_adjudication
from app.services.audit import record_detection_event, sees_all
from app.services.consensus import recompute_consensus

__all__ = [
    "VERDICTS",
    "UndoableVerdict",
    "Verdict",
    "review_detection",
    "review_history",
    "reviews_of",
    "undo_review",
    "undoable_verdicts",
    "visible_reviews",
    "withdrawals_of",
]

Verdict = Literal["found", "not_found", "unsure"]
VERDICTS: tuple[str, ...] = ("found", "not_found", "unsure")


def review_detection(
    *, session: Session, detection: Detection, user: User, verdict: str, comment: str = ""
) -> Review:
    """Record ``user``'s verdict on ``detection``; the previous one stays in the history.

    Safe under concurrency: the review row is created by an insert that ignores a conflict on
    (detection, reviewer), so two requests of one reviewer cannot make two current reviews,
    and two reviewers never touch each other's row.
    """
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {VERDICTS}, got {verdict!r}")
    now = utcnow()
    previous = session.scalar(
        select(Review.verdict).where(Review.detection_id == detection.id, Review.user_id == user.id)
    )
    upsert(
        session,
        Review,
        [
            {
                "detection_id": detection.id,
                "user_id": user.id,
                "verdict": verdict,
                "comment": comment,
                "version": 0,
                "created_at": now,
                "updated_at": now,
            }
        ],
        keys=("detection_id", "user_id"),
    )
    review = session.scalars(
        select(Review)
        .where(Review.detection_id == detection.id, Review.user_id == user.id)
        .execution_options(populate_existing=True)
    ).one()
    review.version += 1
    review.verdict = verdict
    review.comment = comment
    review.updated_at = now
    review.carried_from_detection_id = None
    session.add(
        ReviewEvent(
            review_id=review.id,
            detection_id=detection.id,
            user_id=user.id,
            version=review.version,
            verdict=verdict,
            comment=comment,
            created_at=now,
        )
    )
    session.flush()
    record_detection_event(
        session=session,
        user=user,
        action="review",
        detection=detection,
        detail={"verdict": verdict, "comment": comment, "version": review.version},
    )
    if previous != verdict:
        reopen_adjudication(session=session, detection=detection, user=user)
    recompute_consensus(session=session, detection_ids=[detection.id])
    return review


def undo_review(
    *, session: Session, detection: Detection, user: User, version: int
) -> Review | None:
    """Undo the change that made ``version`` of ``user``'s review of ``detection``.

    The review goes back to its verdict and comment of ``version - 1`` (a new version, so the
    history shows both the change and its undo); undoing a first verdict withdraws the review
    (None), kept as a :class:`~app.models.ReviewWithdrawal`. 409 when the review has changed
    since ``version``.
    """
    review = session.scalars(
        select(Review).where(Review.detection_id == detection.id, Review.user_id == user.id)
    ).one_or_none()
    if review is None:
        raise AppError("not_found", what="your review of detection", id=detection.id)
    if review.version != version:
        raise AppError("review_changed", id=detection.id, current=review.version, version=version)
    if version <= 1:
        session.add(
            ReviewWithdrawal(
                review_id=review.id,
                detection_id=detection.id,
                user_id=user.id,
                verdict=review.verdict,
                comment=review.comment,
                given_at=review.created_at,
                withdrawn_at=utcnow(),
            )
        )
        withdrawn = review.verdict
        session.delete(review)
        session.flush()
        record_detection_event(
            session=session,
            user=user,
            action="withdraw",
            detection=detection,
            detail={"verdict": withdrawn},
        )
        reopen_adjudication(session=session, detection=detection, user=user)
        recompute_consensus(session=session, detection_ids=[detection.id])
        return None
    before = session.scalars(
        select(ReviewEvent)
        .where(ReviewEvent.review_id == review.id, ReviewEvent.version == version - 1)
        .order_by(ReviewEvent.id.desc())
    ).first()
    if before is None:
        raise AppError(
            "not_found", what=f"version {version - 1} of the review of detection", id=detection.id
        )
    restored = review_detection(
        session=session,
        detection=detection,
        user=user,
        verdict=before.verdict,
        comment=before.comment,
    )
    record_detection_event(
        session=session,
        user=user,
        action="undo",
        detection=detection,
        detail={"undid_version": version, "version": restored.version},
    )
    return restored


@dataclass(frozen=True)
class UndoableVerdict:
    """One of a reviewer's verdicts that :func:`undo_review` can still undo, and its pose."""

    review: Review
    sol: int
    pose_key: str


def undoable_verdicts(*, session: Session, user: User, limit: int = 20) -> list[UndoableVerdict]:
    """``user``'s last verdicts, newest first, that an undo can take back (what Ctrl+Z goes
    back through, across page loads and sessions).

    A verdict is one while it is the current version of the reviewer's review: a later change
    replaces it, an undo takes it off (the version an undo made is not itself a verdict to
    undo: the audit history marks it), and a carried-over verdict was never given here.
    """
    out: list[UndoableVerdict] = []
    chunk, offset = max(limit, 50), 0
    while len(out) < limit:
        rows = session.execute(
            select(Review, Pose.sol, Pose.pose_key)
            .join(Detection, Detection.id == Review.detection_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(Review.user_id == user.id, Review.carried_from_detection_id.is_(None))
            .order_by(Review.updated_at.desc(), Review.id.desc())
            .offset(offset)
            .limit(chunk)
        ).all()
        if not rows:
            break
        offset += chunk
        undos = {
            (e.detection_id, int(e.detail.get("version", 0)))
            for e in session.scalars(
                select(AuditEvent).where(
                    AuditEvent.action == "undo",
                    AuditEvent.user_id == user.id,
                    AuditEvent.detection_id.in_([r.detection_id for r, _, _ in rows]),
                )
            )
        }
        out += [
            UndoableVerdict(review, int(sol), str(key))
            for review, sol, key in rows
            if (review.detection_id, review.version) not in undos
        ]
    return out[:limit]


def reviews_of(*, session: Session, detection: Detection) -> list[Review]:
    """The current reviews of a detection, oldest first."""
    return rows_of_detection(session, Review, detection.id)


def visible_reviews(*, session: Session, detection: Detection, user: User) -> list[Review]:
    """The reviews ``user`` may see: all for a lead or an admin or once they gave theirs."""
    reviews = reviews_of(session=session, detection=detection)
    if sees_all(user) or any(r.user_id == user.id for r in reviews):
        return reviews
    return []


def review_history(*, session: Session, detection: Detection) -> list[ReviewEvent]:
    """Every verdict ever given on a detection, oldest first."""
    return rows_of_detection(session, ReviewEvent, detection.id)


def withdrawals_of(*, session: Session, detection: Detection) -> list[ReviewWithdrawal]:
    """The first verdicts on a detection that their reviewers withdrew, oldest first."""
    return rows_of_detection(session, ReviewWithdrawal, detection.id)
