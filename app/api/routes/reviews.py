"""Reviews of a detection: give a verdict, read them (blind), read the history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, status

from app.api.deps import CurrentUser, DetectionDep, SessionDep
from app.schemas import (
    ReviewEventOut,
    ReviewIn,
    ReviewOut,
    ReviewUndoIn,
    ReviewUndoOut,
    UndoableVerdictOut,
)
from app.services.detections import review_out
from app.services.reviews import (
    review_detection,
    review_history,
    undo_review,
    undoable_verdicts,
    visible_reviews,
    withdrawals_of,
)

router = APIRouter(prefix="/detections/{detection_id}/reviews", tags=["reviews"])
mine_router = APIRouter(prefix="/reviews", tags=["reviews"])


@mine_router.get("/mine/undoable")
def read_my_undoable(
    session: SessionDep, user: CurrentUser, limit: Annotated[int, Query(ge=1, le=200)] = 20
) -> list[UndoableVerdictOut]:
    """Your last verdict changes that undo after undo can still take back, newest first (every
    change in force of a review changed several times): the review page's undo goes back
    through them after a reload."""
    return [
        UndoableVerdictOut(
            detection_id=v.detection_id,
            version=v.version,
            verdict=v.verdict,
            comment=v.comment,
            updated_at=v.given_at,
            sol=v.sol,
            pose_key=v.pose_key,
        )
        for v in undoable_verdicts(session=session, user=user, limit=limit)
    ]


@router.post("", status_code=status.HTTP_201_CREATED)
def add_review(
    session: SessionDep, user: CurrentUser, detection: DetectionDep, body: ReviewIn
) -> ReviewOut:
    """Give (or change) the current user's verdict; the earlier one stays in the history."""
    review = review_detection(
        session=session, detection=detection, user=user, verdict=body.verdict, comment=body.comment
    )
    return review_out(review)


@router.post("/undo")
def undo_my_review(
    session: SessionDep, user: CurrentUser, detection: DetectionDep, body: ReviewUndoIn
) -> ReviewUndoOut:
    """Undo the user's last change in force of the review (``version``: the review's current
    version, or the version of that change): the review as before it (null: none). Undo after
    undo goes back through every change."""
    review = undo_review(session=session, detection=detection, user=user, version=body.version)
    return ReviewUndoOut(None if review is None else review_out(review))


@router.get("")
def read_reviews(
    session: SessionDep, user: CurrentUser, detection: DetectionDep
) -> list[ReviewOut]:
    """The reviews the user may see: none of others' until they gave theirs (blind mode)."""
    return [review_out(r) for r in visible_reviews(session=session, detection=detection, user=user)]


@router.get("/history")
def read_history(
    session: SessionDep, user: CurrentUser, detection: DetectionDep
) -> list[ReviewEventOut]:
    """Every verdict given on the detection, withdrawn ones too, oldest first (blind mode)."""
    if not visible_reviews(session=session, detection=detection, user=user):
        return []
    events = [
        ReviewEventOut.model_validate(e)
        for e in review_history(session=session, detection=detection)
    ]
    for w in withdrawals_of(session=session, detection=detection):
        given = ReviewEventOut(
            id=w.id,
            review_id=w.review_id,
            detection_id=w.detection_id,
            user_id=w.user_id,
            version=1,
            verdict=w.verdict,
            comment=w.comment,
            created_at=w.given_at,
        )
        withdrawn = ReviewEventOut.model_validate(
            {**given.model_dump(), "created_at": w.withdrawn_at, "kind": "withdrawn"}
        )
        events += [given, withdrawn]
    return sorted(events, key=lambda e: e.created_at)
