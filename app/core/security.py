"""Passwords (argon2) and CSRF tokens.

The session itself is Starlette's signed cookie (``SessionMiddleware`` with the secret key);
it holds the user id and a random CSRF token. Every state-changing request must send that
token back, in the ``X-CSRF-Token`` header or a ``csrf_token`` form field.
"""

from __future__ import annotations

import hmac
import secrets
from collections.abc import MutableMapping
from typing import Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError

__all__ = [
    "CSRF_FORM_FIELD",
    "CSRF_HEADER",
    "hash_password",
    "new_csrf_token",
    "session_csrf_token",
    "tokens_match",
    "verify_password",
]

CSRF_HEADER = "X-CSRF-Token"
CSRF_FORM_FIELD = "csrf_token"

_hasher = PasswordHasher()


def hash_password(password: str) -> str:
    """The argon2id hash of ``password``."""
    return _hasher.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    """Whether ``password`` matches ``password_hash`` (False for a malformed hash)."""
    try:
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
