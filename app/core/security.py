"""Passwords (argon2) and CSRF tokens.

The session cookie is Starlette's signed cookie (``SessionMiddleware`` with the secret key);
it holds a random login token (see app.services.sessions) and a random CSRF token. Every
state-changing request must send that token back, in the ``X-CSRF-Token`` header or a
``csrf_token`` form field.
"""

from __future__ import annotations

import hmac
import secrets
import threading
from collections.abc import Iterator, MutableMapping
from contextlib import contextmanager
from typing import Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError

__all__ = [
    "CSRF_FORM_FIELD",
    "CSRF_HEADER",
    "HASH_SLOTS",
    "HashBusyError",
    "hash_password",
    "new_csrf_token",
    "session_csrf_token",
    "tokens_match",
    "verify_password",
]

CSRF_HEADER = "X-CSRF-Token"
CSRF_FORM_FIELD = "csrf_token"

_hasher = PasswordHasher()

#: Argon2 computations at once (each takes the hasher's memory, 64 MiB by default).
HASH_SLOTS = 2
_hash_slots = threading.BoundedSemaphore(HASH_SLOTS)
_HASH_WAIT_S = 2.0


class HashBusyError(RuntimeError):
    """Every hashing slot stayed taken for the whole wait."""


@contextmanager
def _hash_slot() -> Iterator[None]:
    if not _hash_slots.acquire(timeout=_HASH_WAIT_S):
        raise HashBusyError(f"no password hashing slot free within {_HASH_WAIT_S} s")
    try:
        yield
    finally:
        _hash_slots.release()


def hash_password(password: str) -> str:
    """The argon2id hash of ``password`` (at most :data:`HASH_SLOTS` at once)."""
    with _hash_slot():
        return _hasher.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    """Whether ``password`` matches ``password_hash`` (False for a malformed hash)."""
    try:
        with _hash_slot():
            return _hasher.verify(password_hash, password)
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        return False


def new_csrf_token() -> str:
    """A fresh random token for one session."""
    return secrets.token_urlsafe(32)


def session_csrf_token(session: MutableMapping[str, Any]) -> str:
    """The session's CSRF token, made (and kept in the session) on first use."""
    token = session.get("csrf_token")
    if not isinstance(token, str):
        token = new_csrf_token()
        session["csrf_token"] = token
    return token


def tokens_match(expected: str | None, given: str | None) -> bool:
    """Constant-time comparison; False when either is missing."""
    if not expected or not given:
        return False
    return hmac.compare_digest(expected.encode(), given.encode())
