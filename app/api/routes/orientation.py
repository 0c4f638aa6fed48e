"""The plate's orientation: one detection's measured normal, and its trend per model set."""

from __future__ import annotations

from fastapi import APIRouter

from app.analysis_schemas import OrientationTrendOut, as_response
from app.api.deps import (
    CurrentUser,
    DetectionDep,
    IdListQuery,
    OptionalIdQuery,
    OptionalSolQuery,
    SessionDep,
)
from app.services.orientation import OrientationOut, detection_orientation, orientation_trend

router = APIRouter(tags=["orientation"])


@router.get("/detections/{detection_id}/orientation")
def read_orientation(
    session: SessionDep, user: CurrentUser, detection: DetectionDep
) -> OrientationOut:
    """The measured plate normal, its orientation residual, and the arrows to draw."""
    return detection_orientation(session=session, detection=detection)


@router.get("/trend/orientation")
def read_orientation_trend(
    session: SessionDep,
    user: CurrentUser,
    model_set_id: IdListQuery,
    dataset_id: OptionalIdQuery = None,
    resolution: str | None = None,
    sol_min: OptionalSolQuery = None,
    sol_max: OptionalSolQuery = None,
) -> OrientationTrendOut:
    """Orientation residual vs sol, one panel per ``model_set_id`` (repeat the parameter)."""
    trend = orientation_trend(
        session=session,
        model_set_ids=model_set_id,
        dataset_id=dataset_id,
        resolution=resolution,
        sol_min=sol_min,
        sol_max=sol_max,
    )
    return as_response(OrientationTrendOut, trend)
