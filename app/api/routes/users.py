"""Accounts (admins only)."""

from __future__ import annotations

from fastapi import APIRouter, status

from app.api.deps import AdminUser, SessionDep
from app.core.errors import AppError
from app.models import User
from app.schemas import RoleIn, UserIn, UserOut
from app.services.users import create_user, set_role

router = APIRouter(prefix="/users", tags=["users"])


@router.post("", status_code=status.HTTP_201_CREATED)
def add_user(session: SessionDep, admin: AdminUser, body: UserIn) -> UserOut:
    user = create_user(
        session=session, username=body.username, password=body.password, role=body.role
    )
    return UserOut.model_validate(user)


@router.put("/{user_id}/role")
def change_role(session: SessionDep, admin: AdminUser, user_id: int, body: RoleIn) -> UserOut:
    """Give a user another role, e.g. ``lead`` to adjudicate (admins only)."""
    user = session.get(User, user_id)
    if user is None:
        raise AppError("not_found", what="user", id=user_id)
    return UserOut.model_validate(set_role(session=session, user=user, role=body.role, by=admin))
