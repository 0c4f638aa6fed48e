"""Dependencies of the API handlers, as ``Annotated`` aliases.

``SessionDep`` is a database session committed when the handler returns; ``CurrentUser``
the logged-in user (401 otherwise), ``AdminUser`` one with the admin role (403 otherwise),
``LeadUser`` a lead (adjudicates) or an admin (403 otherwise).
:class:`Loader` is the one place that loads a row named by the path or answers 404, and
checks that the user may change it or answers 403. :func:`verify_csrf` guards every
state-changing request of the API router.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterator
from typing import Annotated, Generic, TypeVar

from fastapi import Depends, Path, Query, Request
from pydantic import Field
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.db import session_scope
from app.core.errors import AppError
from app.core.security import CSRF_FORM_FIELD, CSRF_HEADER, tokens_match
from app.jobs.runner import JobRunner
from app.models import Base, CameraModelSet, Dataset, Detection, Job, Pose, User
from app.schemas import MAX_INT
from app.services.jobs import check_job_quota
from app.services.sessions import session_user

__all__ = [
    "LOGIN_TOKEN_KEY",
    "AdminUser",
    "CountQuery",
    "CurrentUser",
    "DatasetDep",
    "DetectionDep",
    "EditableJob",
    "IdListQuery",
    "IdPath",
    "IdQuery",
    "JobDep",
    "JobUser",
    "LeadUser",
    "Loader",
    "ModelSetDep",
    "OptionalIdQuery",
    "OptionalSolQuery",
    "PoseDep",
    "ReadableJobFiles",
    "RunnerDep",
    "SessionDep",
    "SettingsDep",
    "optional_user",
    "verify_csrf",
]

Row = TypeVar("Row", bound=Base)

#: An id in a path or a query: 1 to 2**63 - 1 (the database's integer), else 422.
IdPath = Annotated[int, Path(ge=1, le=MAX_INT)]
IdQuery = Annotated[int, Query(ge=1, le=MAX_INT)]
OptionalIdQuery = Annotated[int | None, Query(ge=1, le=MAX_INT)]
#: A list of ids in a query (the parameter repeated).
IdListQuery = Annotated[list[Annotated[int, Field(ge=1, le=MAX_INT)]], Query(min_length=1)]
#: A count or offset in a query: 0 to 2**63 - 1.
CountQuery = Annotated[int, Query(ge=0, le=MAX_INT)]
#: A sol bound in a query.
OptionalSolQuery = Annotated[int | None, Query(ge=-1_000_000, le=1_000_000)]

_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def get_session(request: Request) -> Iterator[Session]:
    with session_scope(request.app.state.sessions) as session:
        yield session


def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_runner(request: Request) -> JobRunner:
    runner: JobRunner = request.app.state.runner
    return runner


# scope="function": the commit runs when the handler returns, before the response is sent, so a
# client that has the answer finds its writes (a login, a verdict) in its very next request, and
# a failed commit is answered as an error rather than after a success was already sent.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]


#: The key of the login token in the signed session cookie.
LOGIN_TOKEN_KEY = "login"


def optional_user(request: Request, session: Session) -> User | None:
    """The user whose login the request's cookie names, or None."""
    settings: Settings = request.app.state.settings
    return session_user(
        session=session,
        token=request.session.get(LOGIN_TOKEN_KEY),
        idle_s=settings.session_idle_s,
        max_age_s=settings.session_max_age_s,
    )


def get_current_user(request: Request, session: SessionDep) -> User:
    user = optional_user(request, session)
    if user is None:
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


def get_job_user(session: SessionDep, settings: SettingsDep, user: CurrentUser) -> User:
    check_job_quota(session=session, user=user, default_limit=settings.max_active_jobs)
    return user


#: The logged-in user, who may start one more job (429 at their quota).
JobUser = Annotated[User, Depends(get_job_user)]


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

    The path parameter is declared in the dependency's signature (an integer from 1 to
    2**63 - 1, else 422), so the OpenAPI schema lists it. ``may_edit(user, row)`` is asked
    only when given; a False answer is a 403 naming the action (the error code ``refusal``).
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
        self.param = f"{what.replace(' ', '_')}_id"
        P = inspect.Parameter
        self.__signature__ = inspect.Signature(
            [
                P("request", P.POSITIONAL_OR_KEYWORD, annotation=Request),
                P("session", P.POSITIONAL_OR_KEYWORD, annotation=SessionDep),
                P("user", P.POSITIONAL_OR_KEYWORD, annotation=CurrentUser),
                P(self.param, P.KEYWORD_ONLY, annotation=IdPath),
            ]
        )

    def __call__(self, request: Request, session: Session, user: User, **ids: int) -> Row:
        row_id = ids[self.param]
        row = session.get(self.model, row_id)
        if row is None:
            raise AppError("not_found", what=self.what, id=row_id)
        if self.may_edit is not None and not self.may_edit(user, row):
            raise AppError(self.refusal, what=self.what, id=row_id)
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
