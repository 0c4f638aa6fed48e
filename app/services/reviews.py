"""Reviews: one current verdict per reviewer and detection, every change kept.

A reviewer's second verdict on the same detection updates their :class:`~app.models.Review`
(``version`` + 1) and adds a :class:`~app.models.ReviewEvent`; two reviewers' verdicts are two
reviews. Blind mode: :func:`visible_reviews` shows others' verdicts on a detection only to a
reviewer who has given theirs (leads and admins see all).

Each verdict is also an event of the curation history (:mod:`app.services.audit`); a changed
verdict reopens a standing adjudication; the detection's consensus is recomputed.
"""

from __future__ import annotations

from typing import Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import upsert
from app.models import Detection, Pose, Review, ReviewEvent, User, utcnow
from app.services.adjudication import reopen_adjudication
from app.services.audit import record_event, sees_all
from app.services.consensus import recompute_consensus

__all__ = [
    "VERDICTS",
    "Verdict",
    "review_detection",
    "review_history",
    "reviews_of",
    "visible_reviews",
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
    record_event(
        session=session,
        user=user,
        action="review",
        dataset_id=session.scalar(select(Pose.dataset_id).where(Pose.id == detection.pose_id)),
        detection_id=detection.id,
        detail={"verdict": verdict, "comment": comment, "version": review.version},
    )
    if previous != verdict:
        reopen_adjudication(session=session, detection=detection, user=user)
    recompute_consensus(session=session, detection_ids=[detection.id])
    return review


def reviews_of(*, session: Session, detection: Detection) -> list[Review]:
    """The current reviews of a detection, oldest first."""
    return list(
        session.scalars(
            select(Review).where(Review.detection_id == detection.id).order_by(Review.id)
        )
    )


def visible_reviews(*, session: Session, detection: Detection, user: User) -> list[Review]:
    """The reviews ``user`` may see: all for a lead or an admin or once they gave theirs."""
    reviews = reviews_of(session=session, detection=detection)
    if sees_all(user) or any(r.user_id == user.id for r in reviews):
        return reviews
    return []


def review_history(*, session: Session, detection: Detection) -> list[ReviewEvent]:
    """Every verdict ever given on a detection, oldest first."""
    return list(
        session.scalars(
            select(ReviewEvent)
            .where(ReviewEvent.detection_id == detection.id)
            .order_by(ReviewEvent.id)
        )
    )
