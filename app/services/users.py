"""User accounts: create, authenticate (throttled), change a password, set a job quota."""

from __future__ import annotations

import functools
import math
import re

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import AppError
from app.core.security import HashBusyError, hash_password, verify_password
from app.core.throttle import LoginThrottle
from app.models import User
from app.schemas import USERNAME_PATTERN
from app.services.audit import record_event
from app.services.sessions import end_user_sessions

__all__ = [
    "ROLES",
    "USERNAME_PATTERN",
    "authenticate",
    "change_password",
    "check_username",
    "create_user",
    "get_user_by_name",
    "list_users",
    "login",
    "set_job_quota",
    "set_role",
]

ROLES = ("reviewer", "lead", "admin")

_USERNAME = re.compile(USERNAME_PATTERN)
_BUSY_RETRY_S = 5


def check_username(username: str) -> None:
    """Raise ValueError unless ``username`` matches :data:`USERNAME_PATTERN`."""
    if not _USERNAME.fullmatch(username):
        raise ValueError(
            "username must be 1-64 letters, digits or '._@-', starting with a letter or digit, "
            f"got {username!r}"
        )


def get_user_by_name(*, session: Session, username: str) -> User | None:
    """The user called ``username``, or None."""
    return session.scalar(select(User).where(User.username == username))


def list_users(*, session: Session) -> list[User]:
    """Every account, by name."""
    return list(session.scalars(select(User).order_by(User.username)))


def create_user(*, session: Session, username: str, password: str, role: str) -> User:
    """Add an account; raises ``AppError("user_exists")`` when the name is taken.

    Raises ValueError for a name not of :data:`USERNAME_PATTERN`, a password under 8
    characters or an unknown role.
    """
    check_username(username)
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
        verify_password(_dummy_hash(), password)
        return None
    return user if verify_password(user.password_hash, password) else None


def login(
    *,
    session: Session,
    username: str,
    password: str,
    address: str,
    accounts: LoginThrottle,
    addresses: LoginThrottle,
) -> User:
    """The user, or ``AppError``: 429 while the account or the address is locked, 401 wrong.

    A locked account or address is refused before any password is hashed.
    """
    account, place = [f"account:{username.casefold()}"], [f"address:{address}"]
    for what, throttle, keys in (("account", accounts, account), ("address", addresses, place)):
        wait_s = throttle.retry_after(keys)
        if wait_s > 0:
            raise AppError("login_throttled", what=what, retry_after_s=math.ceil(wait_s))
    try:
        user = authenticate(session=session, username=username, password=password)
    except HashBusyError as exc:
        raise AppError("server_busy", retry_after_s=_BUSY_RETRY_S) from exc
    if user is None:
        accounts.failed(account)
        addresses.failed(place)
        raise AppError("bad_credentials")
    accounts.succeeded(account)
    return user


def change_password(*, session: Session, user: User, current: str, new: str) -> int:
    """Set ``user``'s password and end all their logins; how many were ended.

    Raises ``AppError("bad_password")`` when ``current`` is wrong, ValueError when ``new``
    has under 8 characters.
    """
    if len(new) < 8:
        raise ValueError("password must have at least 8 characters")
    try:
        if not verify_password(user.password_hash, current):
            raise AppError("bad_password")
        user.password_hash = hash_password(new)
    except HashBusyError as exc:
        raise AppError("server_busy", retry_after_s=_BUSY_RETRY_S) from exc
    return end_user_sessions(session=session, user=user)


def set_job_quota(*, session: Session, user: User, max_active_jobs: int | None) -> User:
    """Jobs ``user`` may have queued or running at once (None: the server's default)."""
    if max_active_jobs is not None and max_active_jobs < 0:
        raise ValueError(f"max_active_jobs must be >= 0 or None, got {max_active_jobs!r}")
    user.max_active_jobs = max_active_jobs
    session.flush()
    return user


@functools.cache
def _dummy_hash() -> str:
    # Made on first use, with the hasher's parameters of that time.
    return hash_password("not-a-real-password")
