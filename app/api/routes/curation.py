"""Curation: review policies, the lead's adjudication queue, adjudications, the audit history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, status

from app.api.deps import (
    CurrentUser,
    DatasetDep,
    DetectionDep,
    LeadUser,
    OptionalIdQuery,
    SessionDep,
)
from app.core.errors import AppError
from app.models import Adjudication
from app.schemas import (
    AdjudicationIn,
    AdjudicationItemOut,
    AdjudicationOut,
    AuditEventOut,
    ReviewEventOut,
    ReviewPolicyIn,
    ReviewPolicyOut,
)
from app.services.adjudication import adjudicate, adjudication_queue, adjudications_of
from app.services.audit import audit_history, sees_all
from app.services.consensus import Policy, policy_of, set_policy
from app.services.detections import detection_out
from app.services.reviews import review_history, visible_reviews

router = APIRouter(tags=["curation"])


def _adjudication_out(row: Adjudication) -> AdjudicationOut:
    return AdjudicationOut(
        id=row.id,
        detection_id=row.detection_id,
        user_id=row.user_id,
        lead=row.user.username,
        verdict=row.verdict,
        reason=row.reason,
        active=row.active,
        carried_from_detection_id=row.carried_from_detection_id,
        created_at=row.created_at,
        reopened_at=row.reopened_at,
    )


def _policy_out(dataset_id: int, policy: Policy) -> ReviewPolicyOut:
    return ReviewPolicyOut.model_validate({"dataset_id": dataset_id, **policy.as_dict()})


@router.get("/datasets/{dataset_id}/review-policy")
def read_policy(session: SessionDep, user: CurrentUser, dataset: DatasetDep) -> ReviewPolicyOut:
    return _policy_out(dataset.id, policy_of(session=session, dataset_id=dataset.id))


@router.put("/datasets/{dataset_id}/review-policy")
def write_policy(
    session: SessionDep, lead: LeadUser, dataset: DatasetDep, body: ReviewPolicyIn
) -> ReviewPolicyOut:
    """Set the dataset's review policy (leads and admins); every consensus is recomputed."""
    try:
        policy = Policy(**body.model_dump())
    except ValueError as exc:
        raise AppError("bad_policy", reason=str(exc)) from exc
    return _policy_out(
        dataset.id, set_policy(session=session, dataset_id=dataset.id, policy=policy, user=lead)
    )


@router.get("/adjudication")
def read_adjudication_queue(
    session: SessionDep,
    lead: LeadUser,
    dataset_id: OptionalIdQuery = None,
    model_set_id: OptionalIdQuery = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> list[AdjudicationItemOut]:
    """The lead's queue: disputed, then unsure detections, with every verdict and history."""
    found = adjudication_queue(session=session, dataset_id=dataset_id, model_set_id=model_set_id)
    return [
        AdjudicationItemOut(
            detection=detection_out(session=session, detection=d, user=lead),
            history=[
                ReviewEventOut.model_validate(e)
                for e in review_history(session=session, detection=d)
            ],
            adjudications=[
                _adjudication_out(a) for a in adjudications_of(session=session, detection=d)
            ],
        )
        for d in found[:limit]
    ]


@router.post("/detections/{detection_id}/adjudication", status_code=status.HTTP_201_CREATED)
def add_adjudication(
    session: SessionDep, user: CurrentUser, detection: DetectionDep, body: AdjudicationIn
) -> AdjudicationOut:
    """Settle a disputed or unsure detection (leads and admins; reviewers get a 403)."""
    row = adjudicate(
        session=session,
        detection=detection,
        user=user,
        verdict=body.verdict,
        reason=body.reason,
    )
    return _adjudication_out(row)


@router.get("/detections/{detection_id}/adjudication")
def read_adjudications(
    session: SessionDep, user: CurrentUser, detection: DetectionDep
) -> list[AdjudicationOut]:
    """Every adjudication of the detection (blind mode: a reviewer sees them once they
    judged it)."""
    if not sees_all(user) and not visible_reviews(session=session, detection=detection, user=user):
        return []
    return [_adjudication_out(a) for a in adjudications_of(session=session, detection=detection)]


@router.get("/detections/{detection_id}/audit")
def read_detection_audit(
    session: SessionDep, user: CurrentUser, detection: DetectionDep
) -> list[AuditEventOut]:
    """Who did what to the detection, when (blind mode applies)."""
    events = audit_history(session=session, user=user, detection_id=detection.id)
    return [AuditEventOut.model_validate(e) for e in events]


@router.get("/datasets/{dataset_id}/audit")
def read_dataset_audit(
    session: SessionDep,
    user: CurrentUser,
    dataset: DatasetDep,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> list[AuditEventOut]:
    """The dataset's curation history: verdicts, adjudications, policy, exports, refits."""
    events = audit_history(session=session, user=user, dataset_id=dataset.id, limit=limit)
    return [AuditEventOut.model_validate(e) for e in events]
