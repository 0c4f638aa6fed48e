"""Jobs as the API and CLI see them: create, list, cancel, retry, read the log."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.errors import AppError
from app.jobs.params import JOB_PARAMS, JobParams, check_job_params
from app.models import Job, JobFailure, JobLog, User, utcnow

__all__ = [
    "ACTIVE_STATUSES",
    "cancel_job",
    "check_job_quota",
    "create_job",
    "job_failures",
    "job_log",
    "list_jobs",
    "retry_job",
]

ACTIVE_STATUSES = ("queued", "running")


def check_job_quota(*, session: Session, user: User, default_limit: int) -> None:
    """Refuse (429) a new job when ``user`` has their limit of jobs queued or running.

    The limit is the user's own ``max_active_jobs`` or ``default_limit``; admins have none.
    """
    if user.role == "admin":
        return
    limit = default_limit if user.max_active_jobs is None else user.max_active_jobs
    active = session.scalar(
        select(func.count(Job.id)).where(
            Job.created_by_id == user.id, Job.status.in_(ACTIVE_STATUSES)
        )
    )
    if (active or 0) >= limit:
        raise AppError("job_quota", username=user.username, active=active, limit=limit)


def create_job(
    *,
    session: Session,
    kind: str,
    params: Mapping[str, object] | JobParams,
    user: User | None,
    kinds: Sequence[str],
) -> Job:
    """Queue a job of ``kind`` (one of ``kinds``) with ``params``.

    The parameters of a kind of :data:`~app.jobs.params.JOB_PARAMS` are checked against its
    model (a 422 names the wrong field) and stored with the keys given; another kind's (a
    test's) are stored as they are.
    """
    if kind not in kinds:
        raise AppError("bad_job_kind", kind=kind, kinds=", ".join(sorted(kinds)))
    if kind in JOB_PARAMS:
        stored = check_job_params(kind, params).model_dump(mode="json", exclude_unset=True)
    elif isinstance(params, JobParams):
        stored = params.model_dump(mode="json", exclude_unset=True)
    else:
        stored = dict(params)
    job = Job(kind=kind, params=stored, created_by_id=None if user is None else user.id)
    session.add(job)
    session.flush()
    session.add(JobLog(job_id=job.id, message=f"queued {kind} job"))
    return job


def list_jobs(
    *, session: Session, status: str | None = None, kind: str | None = None, limit: int = 100
) -> list[Job]:
    """Jobs, newest first, optionally of one status or kind."""
    query = select(Job).order_by(Job.id.desc()).limit(limit)
    if status is not None:
        query = query.where(Job.status == status)
    if kind is not None:
        query = query.where(Job.kind == kind)
    return list(session.scalars(query))


def cancel_job(*, session: Session, job: Job) -> Job:
    """Cancel a queued job at once, or ask the runner to stop a running one."""
    if job.status == "queued":
        job.status = "cancelled"
        job.finished_at = utcnow()
        session.add(JobLog(job_id=job.id, message="cancelled before it started"))
    elif job.status == "running":
        job.cancel_requested = True
        session.add(JobLog(job_id=job.id, message="cancel requested"))
    else:
        raise AppError("job_not_cancellable", id=job.id, status=job.status)
    job.updated_at = utcnow()
    return job


def retry_job(*, session: Session, job: Job) -> Job:
    """Queue a failed or cancelled job (or one that succeeded with failed items) again; its
    plan skips the items already stored."""
    if job.status not in ("failed", "cancelled") and not (
        job.status == "succeeded" and job.failure_count > 0
    ):
        raise AppError("job_not_retryable", id=job.id, status=job.status)
    job.status = "queued"
    job.cancel_requested = False
    job.error = None
    job.finished_at = None
    job.updated_at = utcnow()
    session.add(JobLog(job_id=job.id, message="queued again (retry)"))
    return job


def job_log(*, session: Session, job: Job, after_id: int = 0, limit: int = 1000) -> list[JobLog]:
    """The job's log lines after ``after_id``, oldest first."""
    query = (
        select(JobLog)
        .where(JobLog.job_id == job.id, JobLog.id > after_id)
        .order_by(JobLog.id)
        .limit(limit)
    )
    return list(session.scalars(query))


def job_failures(*, session: Session, job: Job, limit: int = 1000) -> list[JobFailure]:
    """The items of ``job`` that failed, with their reasons, in the order they failed."""
    query = select(JobFailure).where(JobFailure.job_id == job.id).order_by(JobFailure.id)
    return list(session.scalars(query.limit(limit)))
