"""Accounts (admins only): add, list, set a role or a job quota, log a user out everywhere."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, status
from pydantic import BaseModel

from app.api.deps import AdminUser, Loader, SessionDep
from app.core.errors import AppError
from app.models import User
from app.schemas import RoleIn, UserIn, UserOut, UserPatch
from app.services.sessions import end_user_sessions
from app.services.users import create_user, list_users, set_job_quota, set_role

router = APIRouter(prefix="/users", tags=["users"])

UserDep = Annotated[User, Depends(Loader(User, "user"))]


class SessionsEndedOut(BaseModel):
    ended: int


@router.get("")
def read_users(session: SessionDep, admin: AdminUser) -> list[UserOut]:
    return [UserOut.model_validate(u) for u in list_users(session=session)]


@router.post("", status_code=status.HTTP_201_CREATED)
def add_user(session: SessionDep, admin: AdminUser, body: UserIn) -> UserOut:
    try:
        user = create_user(
            session=session, username=body.username, password=body.password, role=body.role
        )
    except ValueError as exc:
        raise AppError("bad_input", reason=str(exc)) from exc
    return UserOut.model_validate(user)


@router.put("/{user_id}/role")
def change_role(session: SessionDep, admin: AdminUser, user: UserDep, body: RoleIn) -> UserOut:
    """Give a user another role, e.g. ``lead`` to adjudicate (admins only)."""
    return UserOut.model_validate(set_role(session=session, user=user, role=body.role, by=admin))


@router.patch("/{user_id}")
def update_user(session: SessionDep, admin: AdminUser, user: UserDep, body: UserPatch) -> UserOut:
    """Set the user's job quota (``max_active_jobs``; null: the server's default)."""
    return UserOut.model_validate(
        set_job_quota(session=session, user=user, max_active_jobs=body.max_active_jobs)
    )


@router.post("/{user_id}/logout-everywhere")
def logout_everywhere(session: SessionDep, admin: AdminUser, user: UserDep) -> SessionsEndedOut:
    """End every login of the user at once."""
    return SessionsEndedOut(ended=end_user_sessions(session=session, user=user))
