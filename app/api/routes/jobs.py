"""Jobs: list, read, log, failed items, cancel, retry, download an export's files."""

from __future__ import annotations

import io
import zipfile
from typing import Annotated

from fastapi import APIRouter, Query, Response
from fastapi.responses import FileResponse

from app.api.deps import (
    CountQuery,
    CurrentUser,
    EditableJob,
    JobDep,
    JobUser,
    ReadableJobFiles,
    RunnerDep,
    SessionDep,
    SettingsDep,
)
from app.core.errors import AppError
from app.schemas import JobFailureOut, JobLogOut, JobOut, file_response
from app.services.jobs import cancel_job, job_failures, job_log, list_jobs, retry_job

router = APIRouter(prefix="/jobs", tags=["jobs"])

_EXPORT_FILES = {
    "detections.csv": "text/csv",
    "detections.json": "application/json",
    "manifest.json": "application/json",
}


@router.get("")
def read_jobs(
    session: SessionDep,
    user: CurrentUser,
    status: str | None = None,
    kind: str | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[JobOut]:
    jobs = list_jobs(session=session, status=status, kind=kind, limit=limit)
    return [JobOut.model_validate(j) for j in jobs]


@router.get("/{job_id}")
def read_job(job: JobDep) -> JobOut:
    return JobOut.model_validate(job)


@router.get("/{job_id}/log")
def read_job_log(session: SessionDep, job: JobDep, after_id: CountQuery = 0) -> list[JobLogOut]:
    return [
        JobLogOut.model_validate(line)
        for line in job_log(session=session, job=job, after_id=after_id)
    ]


@router.get("/{job_id}/failures")
def read_job_failures(session: SessionDep, job: JobDep) -> list[JobFailureOut]:
    """The items of the job that failed (a pose, a folder), each with its reason."""
    return [JobFailureOut.model_validate(f) for f in job_failures(session=session, job=job)]


@router.post("/{job_id}/cancel")
def cancel(session: SessionDep, job: EditableJob) -> JobOut:
    return JobOut.model_validate(cancel_job(session=session, job=job))


@router.post("/{job_id}/retry")
def retry(session: SessionDep, runner: RunnerDep, user: JobUser, job: EditableJob) -> JobOut:
    out = JobOut.model_validate(retry_job(session=session, job=job))
    session.commit()
    runner.wake()
    return out


@router.get(
    "/{job_id}/files/dataset.zip",
    response_class=Response,
    responses=file_response("a zip of the dataset folder", "application/zip"),
)
def download_dataset_zip(job: ReadableJobFiles, settings: SettingsDep) -> Response:
    """The v1 dataset folder an export job wrote (with measurements.csv), as a zip."""
    folder = (job.result or {}).get("folder")
    root = None if folder is None else settings.data_dir / folder / "dataset"
    if root is None or not root.is_dir():
        raise AppError("not_found", what="file 'dataset.zip' of job", id=job.id)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(root.rglob("*")):
            if path.is_file():
                archive.write(path, f"dataset/{path.relative_to(root).as_posix()}")
    return Response(
        buffer.getvalue(),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="job{job.id}-dataset.zip"'},
    )


@router.get(
    "/{job_id}/files/{name}",
    response_class=FileResponse,
    responses=file_response("the file", *sorted(set(_EXPORT_FILES.values()))),
)
def download(job: ReadableJobFiles, settings: SettingsDep, name: str) -> FileResponse:
    """A file an export job wrote (``detections.csv``, ``detections.json``,
    ``manifest.json``); for its creator, leads and admins (blind mode)."""
    folder = (job.result or {}).get("folder")
    path = (
        None if folder is None or name not in _EXPORT_FILES else settings.data_dir / folder / name
    )
    if path is None or not path.is_file():
        raise AppError("not_found", what=f"file {name!r} of job", id=job.id)
    return FileResponse(path, media_type=_EXPORT_FILES[name], filename=f"job{job.id}-{name}")
