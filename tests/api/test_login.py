from __future__ import annotations

from fastapi.testclient import TestClient
from starlette.types import Message, Receive, Scope, Send

from app.core.config import Settings
from app.core.security import CSRF_HEADER
from tests.factories import PASSWORD, login, make_user


def test_login_without_csrf_token_is_refused(client: TestClient) -> None:
    make_user(client, "ada")
    response = client.post("/api/v1/login", json={"username": "ada", "password": PASSWORD})
    assert response.status_code == 403
    assert response.json()["detail"] == "missing or wrong CSRF token"


def test_login_wrong_password_is_refused(client: TestClient) -> None:
    make_user(client, "ada")
    token = client.get("/api/v1/session").json()["csrf_token"]
    response = client.post(
        "/api/v1/login",
        json={"username": "ada", "password": "not the password"},
        headers={CSRF_HEADER: token},
    )
    assert response.status_code == 401
    assert response.json()["detail"] == "wrong username or password"


def test_login_then_me_then_logout(client: TestClient) -> None:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    me = client.get("/api/v1/users/me")
    assert me.status_code == 200
    assert me.json()["username"] == "ada"
    assert me.json()["role"] == "admin"
    assert client.post("/api/v1/logout").status_code == 200
    response = client.get("/api/v1/users/me")
    assert response.status_code == 401
    assert response.json()["detail"] == "not logged in"


def test_post_with_another_sessions_token_is_refused(client: TestClient) -> None:
    make_user(client, "ada")
    login(client, "ada")
    client.headers[CSRF_HEADER] = "forged"
    response = client.post("/api/v1/logout")
    assert response.status_code == 403
    assert response.json()["detail"] == "missing or wrong CSRF token"


def test_add_user_needs_admin(client: TestClient) -> None:
    make_user(client, "rev")
    login(client, "rev")
    response = client.post(
        "/api/v1/users", json={"username": "x", "password": "long enough", "role": "reviewer"}
    )
    assert response.status_code == 403
    assert response.json()["detail"] == "POST /api/v1/users needs the admin role"


def test_add_user_twice_conflicts(client: TestClient) -> None:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    body = {"username": "bea", "password": "long enough", "role": "reviewer"}
    assert client.post("/api/v1/users", json=body).status_code == 201
    response = client.post("/api/v1/users", json=body)
    assert response.status_code == 409
    assert response.json()["detail"] == "user 'bea' already exists"


def test_session_cookie_is_signed(client: TestClient) -> None:
    make_user(client, "ada")
    login(client, "ada")
    cookie = client.cookies.get("kvres_session")
    assert cookie
    client.cookies.clear()
    client.cookies.set("kvres_session", cookie[:-4] + "AAAA")
    assert client.get("/api/v1/users/me").status_code == 401


def test_login_is_committed_before_its_response_is_sent(settings: Settings) -> None:
    """A client that has the login's answer may send the next request at once: the login row
    must be in the database by then, not written after the response went out."""
    from sqlalchemy import func, select

    from app.core.db import make_engine, session_scope
    from app.main import create_app
    from app.models import UserSession
    from app.services.users import create_user

    app = create_app(settings)
    engine = make_engine(settings.resolved_database_url)
    logins_at_answer: list[int] = []

    async def probe(scope: Scope, receive: Receive, send: Send) -> None:
        async def send_after_looking(message: Message) -> None:
            if message["type"] == "http.response.start" and scope["path"] == "/api/v1/login":
                with engine.connect() as connection:
                    count = connection.scalar(select(func.count()).select_from(UserSession))
                logins_at_answer.append(int(count or 0))
            await send(message)

        await app(scope, receive, send_after_looking)

    try:
        with TestClient(probe) as client:
            with session_scope(app.state.sessions) as session:
                create_user(session=session, username="ada", password=PASSWORD, role="reviewer")
            login(client, "ada")
    finally:
        engine.dispose()
    assert logins_at_answer == [1]
