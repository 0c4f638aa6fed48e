"""The session: who is logged in, the CSRF token, log in and out."""

from __future__ import annotations

from fastapi import APIRouter, Request

from app.api.deps import CurrentUser, SessionDep
from app.core.errors import AppError
from app.core.security import session_csrf_token
from app.schemas import LoginIn, SessionOut, UserOut
from app.services.users import authenticate

router = APIRouter(tags=["login"])


@router.get("/session")
def read_session(request: Request, session: SessionDep) -> SessionOut:
    """The logged-in user (or None) and the CSRF token every POST must send back."""
    from app.models import User

    user_id = request.session.get("user_id")
    user = None if user_id is None else session.get(User, user_id)
    return SessionOut(
        user=None if user is None else UserOut.model_validate(user),
        csrf_token=session_csrf_token(request.session),
    )


@router.post("/login")
def login(request: Request, session: SessionDep, body: LoginIn) -> SessionOut:
    """Log in; the session gets a fresh CSRF token."""
    user = authenticate(session=session, username=body.username, password=body.password)
    if user is None:
        raise AppError("bad_credentials")
    request.session.clear()
    request.session["user_id"] = user.id
    return SessionOut(
        user=UserOut.model_validate(user), csrf_token=session_csrf_token(request.session)
    )


@router.post("/logout")
def logout(request: Request) -> SessionOut:
    request.session.clear()
    return SessionOut(user=None, csrf_token=session_csrf_token(request.session))


@router.get("/users/me")
def read_me(user: CurrentUser) -> UserOut:
    return UserOut.model_validate(user)
