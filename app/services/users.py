"""User accounts: create, authenticate."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import AppError
from app.core.security import hash_password, verify_password
from app.models import User
from app.services.audit import record_event

__all__ = ["ROLES", "authenticate", "create_user", "get_user_by_name", "set_role"]

ROLES = ("reviewer", "lead", "admin")


def get_user_by_name(*, session: Session, username: str) -> User | None:
    """The user called ``username``, or None."""
    return session.scalar(select(User).where(User.username == username))


def create_user(*, session: Session, username: str, password: str, role: str) -> User:
    """Add an account; raises ``AppError("user_exists")`` when the name is taken.

    Raises ValueError for an empty name, a password under 8 characters or an unknown role.
    """
    if not username or len(username) > 64 or not username.isprintable():
        raise ValueError(f"username must be 1-64 printable characters, got {username!r}")
    if len(password) < 8:
        raise ValueError("password must have at least 8 characters")
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if get_user_by_name(session=session, username=username) is not None:
        raise AppError("user_exists", username=username)
    user = User(username=username, password_hash=hash_password(password), role=role)
    session.add(user)
    session.flush()
    return user


def set_role(*, session: Session, user: User, role: str, by: User) -> User:
    """Give ``user`` another role (e.g. ``lead``, who adjudicates); kept in the history."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    before, user.role = user.role, role
    session.flush()
    record_event(
        session=session,
        user=by,
        action="role",
        dataset_id=None,
        detail={"user": user.username, "before": before, "after": role},
    )
    return user


def authenticate(*, session: Session, username: str, password: str) -> User | None:
    """The active user with this name and password, or None."""
    user = get_user_by_name(session=session, username=username)
    if user is None or not user.is_active:
        # Same cost as a real check, so that timing does not tell which names exist.
        verify_password(_DUMMY_HASH, password)
        return None
    return user if verify_password(user.password_hash, password) else None


_DUMMY_HASH = hash_password("not-a-real-password")
