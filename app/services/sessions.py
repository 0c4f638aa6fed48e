"""Logins kept on the server: a cookie names a :class:`~app.models.UserSession` by a random token.

Only the SHA-256 of the token is stored, so a copy of the database logs nobody in. A login
ends when its row is deleted (logout, a password change, an admin's "log out everywhere"),
after ``idle_s`` without a request, or ``max_age_s`` after it began.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import secrets

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.models import User, UserSession, utcnow

__all__ = ["end_session", "end_user_sessions", "session_user", "start_session"]

#: A login's ``last_seen_at`` is written at most this often (not on every request).
_TOUCH_EVERY = dt.timedelta(seconds=60)


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _aware(value: dt.datetime) -> dt.datetime:
    return value if value.tzinfo is not None else value.replace(tzinfo=dt.UTC)


def start_session(*, session: Session, user: User) -> str:
    """A new login of ``user``; the token to keep in the cookie."""
    token = secrets.token_urlsafe(32)
    session.add(UserSession(token_hash=_digest(token), user_id=user.id))
    session.flush()
    return token


def session_user(
    *, session: Session, token: object, idle_s: float, max_age_s: float
) -> User | None:
    """The active user logged in by ``token``, or None (unknown, ended or expired)."""
    if not isinstance(token, str) or not token:
        return None
    row = session.scalar(select(UserSession).where(UserSession.token_hash == _digest(token)))
    if row is None:
        return None
    now = utcnow()
    if now - _aware(row.last_seen_at) > dt.timedelta(seconds=idle_s) or now - _aware(
        row.created_at
    ) > dt.timedelta(seconds=max_age_s):
        session.delete(row)
        return None
    user = session.get(User, row.user_id)
    if user is None or not user.is_active:
        return None
    if now - _aware(row.last_seen_at) > _TOUCH_EVERY:
        row.last_seen_at = now
    return user


def end_session(*, session: Session, token: object) -> None:
    """End the login named by ``token`` (nothing when there is none)."""
    if isinstance(token, str) and token:
        session.execute(delete(UserSession).where(UserSession.token_hash == _digest(token)))


def end_user_sessions(*, session: Session, user: User) -> int:
    """End every login of ``user``; how many there were."""
    result = session.execute(delete(UserSession).where(UserSession.user_id == user.id))
    return int(getattr(result, "rowcount", 0) or 0)
