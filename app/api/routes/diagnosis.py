"""Diagnose jobs, their documents, and saving the extended model."""

from __future__ import annotations

from fastapi import APIRouter, status
from pydantic import BaseModel, Field

from app.analysis_schemas import DiagnosisDocumentOut, SavedModelsOut, as_response
from app.api.deps import (
    CurrentUser,
    DatasetDep,
    JobDep,
    JobUser,
    RunnerDep,
    SessionDep,
    SettingsDep,
)
from app.core.errors import AppError
from app.jobs.kinds import JOB_KINDS
from app.jobs.params import DatasetJobParams
from app.schemas import MAX_INT, JobOut
from app.services.catalog import dataset_model_set_ids
from app.services.diagnosis import diagnosis_document, store_extended_model
from app.services.jobs import create_job

__all__ = ["DiagnoseIn", "SaveExtendedIn", "router"]

router = APIRouter(tags=["diagnosis"])


class DiagnoseIn(BaseModel):
    """A diagnosis of the dataset's accepted detections made with one model set."""

    model_set_id: int = Field(ge=1, le=MAX_INT)


class SaveExtendedIn(BaseModel):
    """The name of the new camera model set (default ``<model set>-diagnosed``)."""

    name: str | None = Field(None, min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")


@router.post("/datasets/{dataset_id}/diagnose", status_code=status.HTTP_202_ACCEPTED)
def diagnose_dataset(
    session: SessionDep, user: JobUser, runner: RunnerDep, dataset: DatasetDep, body: DiagnoseIn
) -> JobOut:
    """Queue a diagnosis: findings, estimates, gain, residual structure, extended model."""
    if body.model_set_id not in dataset_model_set_ids(session=session, dataset=dataset):
        raise AppError(
            "model_set_not_in_dataset", model_set_id=body.model_set_id, dataset_id=dataset.id
        )
    job = create_job(
        session=session,
        kind="diagnose",
        params=DatasetJobParams(dataset_id=dataset.id, model_set_id=body.model_set_id),
        user=user,
        kinds=list(JOB_KINDS),
    )
    session.commit()
    runner.wake()
    return JobOut.model_validate(job)


@router.get("/diagnoses/{job_id}", response_model_exclude_unset=True)
def read_diagnosis(job: JobDep, settings: SettingsDep, user: CurrentUser) -> DiagnosisDocumentOut:
    """The document of a finished diagnose job: ``diagnosis`` (the report section),
    ``structure`` (residuals against every factor, nominal and extended), ``pose_db_id``
    (the pose of each row, for links to the review page) and ``extended``."""
    return as_response(
        DiagnosisDocumentOut, diagnosis_document(data_dir=settings.data_dir, job=job)
    )


@router.post("/diagnoses/{job_id}/save")
def save_diagnosis(
    session: SessionDep, settings: SettingsDep, user: CurrentUser, job: JobDep, body: SaveExtendedIn
) -> SavedModelsOut:
    """Store the extended model as a new arm model (the dataset's) and/or camera model set
    (attached to the dataset). Returns ``{"arm_model_id", "model_set_id"}``."""
    out = store_extended_model(session=session, data_dir=settings.data_dir, job=job, name=body.name)
    session.commit()
    return as_response(SavedModelsOut, out)
