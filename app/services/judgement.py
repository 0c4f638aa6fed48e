"""What a user may know of the reviews of many detections at once (blind mode, in bulk).

:func:`review_states` gives, per detection, the state the trend plot colours it by: its
consensus state (:data:`app.services.consensus.CONSENSUS_STATES`), or ``hidden`` when others
reviewed it and the user, a reviewer who has not, may not see their verdicts yet.
:func:`verdicts_by_detection`
is the ``{detection: {reviewer: verdict}}`` map the scoring needs.
"""

from __future__ import annotations

from collections.abc import Iterable

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Detection, Review, User
from app.services.consensus import CONSENSUS_STATES, visible_consensus

__all__ = ["REVIEW_STATES", "review_states", "verdicts_by_detection"]

REVIEW_STATES = (*CONSENSUS_STATES, "hidden")


def verdicts_by_detection(
    *, session: Session, detection_ids: Iterable[int]
) -> dict[int, dict[str, str]]:
    """``{detection id: {username: verdict}}`` of the current reviews (every detection given)."""
    ids = list(detection_ids)
    out: dict[int, dict[str, str]] = {i: {} for i in ids}
    if not ids:
        return out
    rows = session.execute(
        select(Review.detection_id, User.username, Review.verdict)
        .join(User, User.id == Review.user_id)
        .where(Review.detection_id.in_(ids))
    )
    for detection_id, username, verdict in rows:
        out[detection_id][username] = verdict
    return out


def review_states(*, session: Session, detection_ids: Iterable[int], user: User) -> dict[int, str]:
    """The consensus state of each detection as ``user`` may see it (module docstring)."""
    ids = list(detection_ids)
    if not ids:
        return {}
    states = dict.fromkeys(ids, "unreviewed")
    for start in range(0, len(ids), 500):
        chunk = ids[start : start + 500]
        for detection_id, state in session.execute(
            select(Detection.id, Detection.consensus).where(Detection.id.in_(chunk))
        ):
            states[detection_id] = state
    judged = set(session.scalars(select(Review.detection_id).where(Review.user_id == user.id)))
    return {
        i: visible_consensus(state, user=user, judged=i in judged) for i, state in states.items()
    }
