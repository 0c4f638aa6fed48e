"""The session: who is logged in, the CSRF token, log in and out, change one's password."""

from __future__ import annotations

from fastapi import APIRouter, Request

from app.api.deps import LOGIN_TOKEN_KEY, CurrentUser, SessionDep, optional_user
from app.core.errors import AppError
from app.core.security import session_csrf_token
from app.schemas import LoginIn, PasswordIn, SessionOut, UserOut
from app.services.sessions import end_session, start_session
from app.services.users import change_password, login

router = APIRouter(tags=["login"])


def _begin(request: Request, session: SessionDep, user: UserOut | None, token: str) -> SessionOut:
    request.session.clear()
    request.session[LOGIN_TOKEN_KEY] = token
    return SessionOut(user=user, csrf_token=session_csrf_token(request.session))


@router.get("/session")
def read_session(request: Request, session: SessionDep) -> SessionOut:
    """The logged-in user (or None) and the CSRF token every POST must send back."""
    user = optional_user(request, session)
    return SessionOut(
        user=None if user is None else UserOut.model_validate(user),
        csrf_token=session_csrf_token(request.session),
    )


@router.post("/login", responses={429: {"description": "too many failed logins"}})
def log_in(request: Request, session: SessionDep, body: LoginIn) -> SessionOut:
    """Log in; the session gets a new login token and a fresh CSRF token."""
    user = login(
        session=session,
        username=body.username,
        password=body.password,
        address=request.client.host if request.client else "unknown",
        accounts=request.app.state.account_throttle,
        addresses=request.app.state.address_throttle,
    )
    end_session(session=session, token=request.session.get(LOGIN_TOKEN_KEY))
    token = start_session(session=session, user=user)
    return _begin(request, session, UserOut.model_validate(user), token)


@router.post("/logout")
def logout(request: Request, session: SessionDep) -> SessionOut:
    """End this login on the server (a copy of the cookie no longer works)."""
    end_session(session=session, token=request.session.get(LOGIN_TOKEN_KEY))
    request.session.clear()
    return SessionOut(user=None, csrf_token=session_csrf_token(request.session))


@router.get("/users/me")
def read_me(user: CurrentUser) -> UserOut:
    return UserOut.model_validate(user)


@router.post("/users/me/password")
def set_my_password(
    request: Request, session: SessionDep, user: CurrentUser, body: PasswordIn
) -> SessionOut:
    """Change one's password: every login of the account ends, this one gets a new token."""
    try:
        change_password(
            session=session, user=user, current=body.current_password, new=body.new_password
        )
    except ValueError as exc:
        raise AppError("bad_input", reason=str(exc)) from exc
    token = start_session(session=session, user=user)
    return _begin(request, session, UserOut.model_validate(user), token)
