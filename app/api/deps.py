"""Dependencies of the API handlers, as ``Annotated`` aliases.

``SessionDep`` is a database session committed when the handler returns; ``CurrentUser``
the logged-in user (401 otherwise), ``AdminUser`` one with the admin role (403 otherwise),
``LeadUser`` a lead (adjudicates) or an admin (403 otherwise).
:class:`Loader` is the one place that loads a row named by the path or answers 404, and
checks that the user may change it or answers 403. :func:`verify_csrf` guards every
state-changing request of the API router.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated, Any, Generic, TypeVar

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.errors import AppError
from app.core.security import CSRF_FORM_FIELD, CSRF_HEADER, tokens_match
from app.jobs.runner import JobRunner
from app.models import Base, CameraModelSet, Dataset, Detection, Job, Pose, User

__all__ = [
    "AdminUser",
    "CurrentUser",
    "DatasetDep",
    "DetectionDep",
    "EditableJob",
    "JobDep",
    "LeadUser",
    "Loader",
    "ModelSetDep",
    "PoseDep",
    "ReadableJobFiles",
    "RunnerDep",
    "SessionDep",
    "SettingsDep",
    "verify_csrf",
]

Row = TypeVar("Row", bound=Base)

_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def get_session(request: Request) -> Iterator[Session]:
    session: Session = request.app.state.sessions()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_runner(request: Request) -> JobRunner:
    runner: JobRunner = request.app.state.runner
    return runner


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]


def get_current_user(request: Request, session: SessionDep) -> User:
    user_id = request.session.get("user_id")
    user = None if user_id is None else session.get(User, user_id)
    if user is None or not user.is_active:
        raise AppError("not_authenticated")
    return user


CurrentUser = Annotated[User, Depends(get_current_user)]


def get_admin_user(request: Request, user: CurrentUser) -> User:
    if user.role != "admin":
        raise AppError("forbidden", action=f"{request.method} {request.url.path}")
    return user


AdminUser = Annotated[User, Depends(get_admin_user)]


def get_lead_user(request: Request, user: CurrentUser) -> User:
    if user.role not in ("admin", "lead"):
        raise AppError("forbidden_lead", action=f"{request.method} {request.url.path}")
    return user


LeadUser = Annotated[User, Depends(get_lead_user)]


async def verify_csrf(request: Request) -> None:
    """Refuse a state-changing request whose CSRF token is not the session's (403)."""
    if request.method in _SAFE_METHODS:
        return
    given = request.headers.get(CSRF_HEADER)
    content_type = request.headers.get("content-type", "")
    if given is None and content_type.startswith(
        ("application/x-www-form-urlencoded", "multipart/form-data")
    ):
        value = (await request.form()).get(CSRF_FORM_FIELD)
        given = value if isinstance(value, str) else None
    if not tokens_match(request.session.get("csrf_token"), given):
        raise AppError("csrf_failed")


class Loader(Generic[Row]):
    """Load ``model`` by the path parameter ``{what}_id`` or 404; optionally may-edit or 403.

    ``may_edit(user, row)`` is asked only when given; a False answer is a 403 naming the
    action (the error code ``refusal``).
    """

    def __init__(
        self,
        model: type[Row],
        what: str,
        *,
        may_edit: Callable[[User, Row], bool] | None = None,
        refusal: str = "forbidden_edit",
    ) -> None:
        self.model = model
        self.what = what
        self.may_edit = may_edit
        self.refusal = refusal

    def __call__(self, request: Request, session: SessionDep, user: CurrentUser) -> Row:
        raw = request.path_params.get(f"{self.what.replace(' ', '_')}_id", "")
        row_id: Any = int(raw) if str(raw).isdigit() else None
        row = None if row_id is None else session.get(self.model, row_id)
        if row is None:
            raise AppError("not_found", what=self.what, id=raw)
        if self.may_edit is not None and not self.may_edit(user, row):
            raise AppError(self.refusal, what=self.what, id=raw)
        return row


def _job_editable(user: User, job: Job) -> bool:
    return user.role == "admin" or job.created_by_id == user.id


def _files_readable(user: User, job: Job) -> bool:
    """Blind mode: an export's files show verdicts as its creator may see them."""
    return user.role in ("admin", "lead") or job.created_by_id == user.id


DatasetDep = Annotated[Dataset, Depends(Loader(Dataset, "dataset"))]
PoseDep = Annotated[Pose, Depends(Loader(Pose, "pose"))]
DetectionDep = Annotated[Detection, Depends(Loader(Detection, "detection"))]
ModelSetDep = Annotated[CameraModelSet, Depends(Loader(CameraModelSet, "model set"))]
JobDep = Annotated[Job, Depends(Loader(Job, "job"))]
EditableJob = Annotated[Job, Depends(Loader(Job, "job", may_edit=_job_editable))]
ReadableJobFiles = Annotated[
    Job, Depends(Loader(Job, "job", may_edit=_files_readable, refusal="forbidden_files"))
]
