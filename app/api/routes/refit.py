"""HIPS refit jobs, the comparison of model sets, and model sets as JPL files."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response, status
from pydantic import BaseModel, Field

from app.analysis_schemas import CompareOut, as_response
from app.api.deps import (
    CurrentUser,
    DatasetDep,
    IdListQuery,
    JobUser,
    ModelSetDep,
    OptionalIdQuery,
    OptionalSolQuery,
    RunnerDep,
    SessionDep,
)
from app.core.errors import AppError
from app.jobs.kinds import JOB_KINDS
from app.models import CameraModelSet
from app.schemas import MAX_INT, JobOut, file_response
from app.services.catalog import dataset_model_set_ids
from app.services.hips_refit import RefitLoss, RefitSubset, RefitWeights
from app.services.refit import compare_sets, model_set_zip, start_refit

__all__ = ["RefitIn", "router"]

router = APIRouter(tags=["refit"])


class RefitIn(BaseModel):
    """A refit: the starting model set, the data window, the free parameters and weights."""

    model_set_id: int = Field(ge=1, le=MAX_INT)
    subset: RefitSubset = "pose+intrinsics"
    weights: RefitWeights = "unity"
    loss: RefitLoss = "linear"
    name: str = Field("hips", min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    sol_min: OptionalSolQuery = None
    sol_max: OptionalSolQuery = None
    data_sets: list[str] | None = None
    resolution: Literal["full", "half"] | None = None
    target_m: list[float] | None = Field(None, min_length=3, max_length=3)


@router.post("/datasets/{dataset_id}/refit", status_code=status.HTTP_202_ACCEPTED)
def refit_dataset(
    session: SessionDep, user: JobUser, runner: RunnerDep, dataset: DatasetDep, body: RefitIn
) -> JobOut:
    """Queue a HIPS refit of a model set on the dataset's accepted detections in a window."""
    model_set = session.get(CameraModelSet, body.model_set_id)
    if model_set is None:
        raise AppError("not_found", what="model set", id=body.model_set_id)
    params = body.model_dump(exclude={"model_set_id"})
    job = start_refit(
        session=session,
        user=user,
        dataset=dataset,
        model_set=model_set,
        params=params,
        kinds=list(JOB_KINDS),
    )
    session.commit()
    runner.wake()
    return JobOut.model_validate(job)


@router.get("/datasets/{dataset_id}/compare")
def compare(
    session: SessionDep,
    user: CurrentUser,
    dataset: DatasetDep,
    model_set_id: IdListQuery,
    data_model_set_id: OptionalIdQuery = None,
    sols_per_bin: Annotated[int, Query(ge=1, le=100_000)] = 10,
) -> CompareOut:
    """Residual statistics per window and model set, and trend panels, on the same data:
    the accepted detections of ``data_model_set_id`` (default: the first ``model_set_id``)."""
    linked = set(dataset_model_set_ids(session=session, dataset=dataset))
    chosen = []
    for ms_id in [*model_set_id, *([] if data_model_set_id is None else [data_model_set_id])]:
        if ms_id not in linked:
            raise AppError("model_set_not_in_dataset", model_set_id=ms_id, dataset_id=dataset.id)
    for ms_id in model_set_id:
        found = session.get(CameraModelSet, ms_id)
        if found is not None:
            chosen.append(found)
    data_set = session.get(CameraModelSet, data_model_set_id or model_set_id[0])
    if data_set is None:  # pragma: no cover - linked ids exist
        raise AppError("not_found", what="model set", id=data_model_set_id)
    table = compare_sets(
        session=session,
        dataset=dataset,
        data_model_set=data_set,
        model_sets=chosen,
        sols_per_bin=sols_per_bin,
    )
    return as_response(CompareOut, table)


@router.get(
    "/model-sets/{model_set_id}/files/models.zip",
    response_class=Response,
    responses=file_response("a zip of the JPL model files", "application/zip"),
)
def download_model_set(model_set: ModelSetDep) -> Response:
    """The model set as JPL text files (full and half resolution) with provenance.json."""
    return Response(
        model_set_zip(model_set),
        media_type="application/zip",
        headers={
            "Content-Disposition": (
                f'attachment; filename="{model_set.name}-v{model_set.version}.zip"'
            )
        },
    )
