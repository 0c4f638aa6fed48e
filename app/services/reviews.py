"""Reviews: one current verdict per reviewer and detection, every change kept.

A reviewer's second verdict on the same detection updates their :class:`~app.models.Review`
(``version`` + 1) and adds a :class:`~app.models.ReviewEvent`; two reviewers' verdicts are two
reviews. Blind mode: :func:`visible_reviews` shows others' verdicts on a detection only to a
reviewer who has given theirs (leads and admins see all).

Each verdict is also an event of the curation history (:mod:`app.services.audit`); a changed
verdict reopens a standing adjudication; the detection's consensus is recomputed.
"""

from __future__ import annotations

import datetime as dt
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


def _undo_marks(session: Session, review: Review) -> dict[int, int]:
    """The versions of ``review`` an undo made, each with the version whose change it undid
    (an undo's version reads as the review stood before that change)."""
    events = session.scalars(
        select(AuditEvent).where(
            AuditEvent.action == "undo",
            AuditEvent.user_id == review.user_id,
            AuditEvent.detection_id == review.detection_id,
            AuditEvent.at >= review.created_at,  # not the undos of a review withdrawn before
        )
    )
    return {
        int(e.detail["version"]): int(e.detail["undid_version"])
        for e in events
        if e.detail.get("review_id", review.id) == review.id
        and "version" in e.detail
        and "undid_version" in e.detail
    }


def _changes_in_force(review: Review, marks: dict[int, int]) -> list[int]:
    """The versions whose changes make ``review`` what it is now, newest first: what undo after
    undo takes back in turn (a version an undo made is not a change, and the changes it took
    back are not in force any more)."""
    standing = {0: 0}  # version -> the change that made the review as it stood then (0: none)
    for version in range(1, review.version + 1):
        undid = marks.get(version)
        standing[version] = version if undid is None else standing.get(undid - 1, 0)
    chain: list[int] = []
    change = standing[review.version]
    while change > 0:
        chain.append(change)
        change = standing[change - 1]
    return chain


def undo_review(
    *, session: Session, detection: Detection, user: User, version: int
) -> Review | None:
    """Undo the last change in force of ``user``'s review of ``detection``.

    ``version`` names the review's current version, or the version whose change an undo takes
    back (what :func:`undoable_verdicts` lists): after an undo the next undo takes back the
    change before, and so on through every change of the review. The review goes back to its
    verdict and comment before that change (a new version, so the history shows both the
    change and its undo); taking back the first verdict withdraws the review (None), kept as a
    :class:`~app.models.ReviewWithdrawal`. 409 when ``version`` is neither (the review changed).
    """
    review = session.scalars(
        select(Review).where(Review.detection_id == detection.id, Review.user_id == user.id)
    ).one_or_none()
    if review is None:
        raise AppError("not_found", what="your review of detection", id=detection.id)
    chain = _changes_in_force(review, _undo_marks(session, review))
    change = chain[0] if chain else review.version
    if version not in (review.version, change):
        raise AppError("review_changed", id=detection.id, current=review.version, version=version)
    if change <= 1:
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
        .where(ReviewEvent.review_id == review.id, ReviewEvent.version == change - 1)
        .order_by(ReviewEvent.id.desc())
    ).first()
    if before is None:
        raise AppError(
            "not_found", what=f"version {change - 1} of the review of detection", id=detection.id
        )
    review_id = review.id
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
        detail={"undid_version": change, "version": restored.version, "review_id": review_id},
    )
    return restored


@dataclass(frozen=True)
class UndoableVerdict:
    """One change of a reviewer's verdict that :func:`undo_review` can still take back (its
    version, verdict, comment and time), and its pose."""

    detection_id: int
    version: int
    verdict: str
    comment: str
    given_at: dt.datetime
    sol: int
    pose_key: str


def undoable_verdicts(*, session: Session, user: User, limit: int = 20) -> list[UndoableVerdict]:
    """``user``'s last verdict changes that undo after undo takes back, newest first (what
    Ctrl+Z goes back through, across page loads and sessions).

    Every change in force of each review is one: a review changed three times lists three,
    and the next undo of it takes back the newest. A version an undo made is not a change to
    undo, the changes undone are not in force, and a carried-over verdict was never given here.
    """
    out: list[UndoableVerdict] = []
    chunk, offset = max(limit, 50), 0
    while True:
        rows = session.execute(
            select(Review, Pose.sol, Pose.pose_key)
            .join(Detection, Detection.id == Review.detection_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(Review.user_id == user.id, Review.carried_from_detection_id.is_(None))
            .order_by(Review.updated_at.desc(), Review.id.desc())
            .offset(offset)
            .limit(chunk)
        ).all()
        offset += chunk
        for review, sol, key in rows:
            chain = _changes_in_force(review, _undo_marks(session, review))
            events = {
                e.version: e
                for e in session.scalars(
                    select(ReviewEvent).where(
                        ReviewEvent.review_id == review.id, ReviewEvent.version.in_(chain)
                    )
                )
            }
            out += [
                UndoableVerdict(
                    review.detection_id,
                    v,
                    events[v].verdict,
                    events[v].comment,
                    events[v].created_at,
                    int(sol),
                    str(key),
                )
                for v in chain
                if v in events
            ]
        out.sort(key=lambda u: (u.given_at, u.detection_id, u.version), reverse=True)
        # a review not read yet changed last before its updated_at: stop when none can rank
        if len(rows) < chunk or (
            len(out) >= limit and out[limit - 1].given_at >= rows[-1][0].updated_at
        ):
            break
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
