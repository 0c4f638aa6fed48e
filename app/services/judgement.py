"""What a user may know of the reviews of many detections at once (blind mode, in bulk).

:func:`review_states` gives, per detection, the state the trend plot colours it by: its
consensus state (:data:`app.services.consensus.CONSENSUS_STATES`), or ``hidden`` when others
reviewed it and the user, a reviewer who has not, may not see their verdicts yet.
:func:`verdicts_by_detection` is the ``{detection: {reviewer: verdict}}`` map the scoring
needs. :func:`pair_verdicts` and :func:`pair_states` give the same for all the detections of a
dataset and model set by one join each, whatever their number; :func:`judged_by` is the
column expression "the user reviewed this detection" for a query's own select.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from sqlalchemy import and_, exists, select
from sqlalchemy.orm import Session

from app.models import Detection, Pose, Review, User
from app.services.consensus import CONSENSUS_STATES, visible_consensus

__all__ = [
    "REVIEW_STATES",
    "judged_by",
    "pair_states",
    "pair_verdicts",
    "review_states",
    "verdicts_by_detection",
]

REVIEW_STATES = (*CONSENSUS_STATES, "hidden")
_CHUNK = 500
_STREAM_ROWS = 5000


def judged_by(user_id: int) -> Any:
    """``EXISTS`` a review by the user of the query's detection (correlated on Detection)."""
    return exists().where(and_(Review.detection_id == Detection.id, Review.user_id == user_id))


def _of_pair(dataset_id: int, model_set_id: int) -> Any:
    return and_(Pose.dataset_id == dataset_id, Detection.model_set_id == model_set_id)


def pair_verdicts(
    *, session: Session, dataset_id: int, model_set_id: int
) -> dict[int, dict[str, str]]:
    """``{detection id: {username: verdict}}`` of the pair's reviewed detections (one join)."""
    out: dict[int, dict[str, str]] = {}
    rows = session.execute(
        select(Review.detection_id, User.username, Review.verdict)
        .join(User, User.id == Review.user_id)
        .join(Detection, Detection.id == Review.detection_id)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(_of_pair(dataset_id, model_set_id))
        .execution_options(yield_per=_STREAM_ROWS)
    )
    for detection_id, username, verdict in rows:
        out.setdefault(detection_id, {})[username] = verdict
    return out


def pair_states(
    *, session: Session, dataset_id: int, model_set_id: int, user: User
) -> dict[int, str]:
    """The consensus state of each of the pair's detections as ``user`` may see it."""
    rows = session.execute(
        select(Detection.id, Detection.consensus, judged_by(user.id))
        .join(Pose, Pose.id == Detection.pose_id)
        .where(_of_pair(dataset_id, model_set_id))
        .execution_options(yield_per=_STREAM_ROWS)
    )
    return {i: visible_consensus(state, user=user, judged=bool(j)) for i, state, j in rows}


def verdicts_by_detection(
    *, session: Session, detection_ids: Iterable[int]
) -> dict[int, dict[str, str]]:
    """``{detection id: {username: verdict}}`` of the current reviews (every detection given)."""
    ids = list(detection_ids)
    out: dict[int, dict[str, str]] = {i: {} for i in ids}
    for start in range(0, len(ids), _CHUNK):
        rows = session.execute(
            select(Review.detection_id, User.username, Review.verdict)
            .join(User, User.id == Review.user_id)
            .where(Review.detection_id.in_(ids[start : start + _CHUNK]))
        )
        for detection_id, username, verdict in rows:
            out[detection_id][username] = verdict
    return out


def review_states(*, session: Session, detection_ids: Iterable[int], user: User) -> dict[int, str]:
    """The consensus state of each detection as ``user`` may see it (module docstring)."""
    ids = list(detection_ids)
    states: dict[int, str] = {}
    for start in range(0, len(ids), _CHUNK):
        for detection_id, state, judged in session.execute(
            select(Detection.id, Detection.consensus, judged_by(user.id)).where(
                Detection.id.in_(ids[start : start + _CHUNK])
            )
        ):
            states[detection_id] = visible_consensus(state, user=user, judged=bool(judged))
    return {i: states.get(i, "unreviewed") for i in ids}
