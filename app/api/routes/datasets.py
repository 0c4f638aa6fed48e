"""Datasets: list, read, ingest, and start their detect and export jobs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, status

from app.api.deps import (
    AdminUser,
    CountQuery,
    CurrentUser,
    DatasetDep,
    JobUser,
    OptionalIdQuery,
    OptionalSolQuery,
    RunnerDep,
    SessionDep,
)
from app.core.errors import AppError
from app.jobs.kinds import JOB_KINDS
from app.jobs.params import DatasetJobParams, IngestParams
from app.schemas import DatasetDetailOut, DatasetOut, DetectIn, ExportIn, IngestIn, JobOut, PoseOut
from app.services.catalog import (
    dataset_model_set_ids,
    dataset_pose_count,
    list_datasets,
    list_poses,
)
from app.services.jobs import create_job

router = APIRouter(prefix="/datasets", tags=["datasets"])


@router.get("")
def read_datasets(
    session: SessionDep, user: CurrentUser, rig_id: OptionalIdQuery = None
) -> list[DatasetOut]:
    return [DatasetOut.model_validate(d) for d in list_datasets(session=session, rig_id=rig_id)]


@router.get("/{dataset_id}")
def read_dataset(session: SessionDep, dataset: DatasetDep) -> DatasetDetailOut:
    return DatasetDetailOut.model_validate(
        {
            **DatasetOut.model_validate(dataset).model_dump(),
            "poses": dataset_pose_count(session=session, dataset=dataset),
            "model_set_ids": dataset_model_set_ids(session=session, dataset=dataset),
        }
    )


@router.get("/{dataset_id}/poses")
def read_poses(
    session: SessionDep,
    dataset: DatasetDep,
    sol_min: OptionalSolQuery = None,
    sol_max: OptionalSolQuery = None,
    data_set: str | None = None,
    offset: CountQuery = 0,
    limit: Annotated[int, Query(ge=1, le=5000)] = 500,
) -> list[PoseOut]:
    poses = list_poses(
        session=session,
        dataset=dataset,
        sol_min=sol_min,
        sol_max=sol_max,
        data_set=data_set,
        offset=offset,
        limit=limit,
    )
    return [PoseOut.model_validate(p) for p in poses]


@router.post("/ingest", status_code=status.HTTP_202_ACCEPTED)
def ingest_folder(
    session: SessionDep, admin: AdminUser, runner: RunnerDep, body: IngestIn
) -> JobOut:
    """Queue an ingest job of a v1 dataset folder or a folder of PDS3 or PDS4 products."""
    path = Path(body.path).expanduser()
    if not path.is_dir():
        raise AppError("bad_folder", path=body.path)
    job = create_job(
        session=session,
        kind="ingest",
        params=IngestParams(path=str(path.resolve()), name=body.name, arm=body.arm),
        user=admin,
        kinds=list(JOB_KINDS),
    )
    session.commit()
    runner.wake()
    return JobOut.model_validate(job)


def _start(
    session: SessionDep,
    user: CurrentUser,
    runner: RunnerDep,
    dataset: DatasetDep,
    kind: str,
    model_set_id: int,
) -> JobOut:
    if model_set_id not in dataset_model_set_ids(session=session, dataset=dataset):
        raise AppError("model_set_not_in_dataset", model_set_id=model_set_id, dataset_id=dataset.id)
    job = create_job(
        session=session,
        kind=kind,
        params=DatasetJobParams(dataset_id=dataset.id, model_set_id=model_set_id),
        user=user,
        kinds=list(JOB_KINDS),
    )
    session.commit()
    runner.wake()
    return JobOut.model_validate(job)


@router.post("/{dataset_id}/detect", status_code=status.HTTP_202_ACCEPTED)
def detect_dataset(
    session: SessionDep, user: JobUser, runner: RunnerDep, dataset: DatasetDep, body: DetectIn
) -> JobOut:
    """Queue a detect + triangulate + residuals job for one of the dataset's model sets."""
    return _start(session, user, runner, dataset, "detect", body.model_set_id)


@router.post("/{dataset_id}/export", status_code=status.HTTP_202_ACCEPTED)
def export_dataset(
    session: SessionDep, user: JobUser, runner: RunnerDep, dataset: DatasetDep, body: ExportIn
) -> JobOut:
    """Queue an export of the accepted detections (CSV, JSON, v1 folder)."""
    return _start(session, user, runner, dataset, "export", body.model_set_id)
