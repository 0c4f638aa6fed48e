"""Sessions that cannot be forged and end when they should (issue: trust, item 1)."""

from __future__ import annotations

import base64
import datetime as dt
import json
import stat
from pathlib import Path

import itsdangerous
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from app.core.config import SECRET_KEY_FILE, Settings, resolve_secret_key
from app.core.security import CSRF_HEADER
from app.main import create_app
from app.models import UserSession
from tests.api.conftest import make_settings
from tests.factories import PASSWORD, login, make_user, sessions

PUBLISHED_KEY = "change-me-kvres-development-only"


def _signed_cookie(content: dict[str, object], key: str) -> str:
    data = base64.b64encode(json.dumps(content).encode())
    return itsdangerous.TimestampSigner(key).sign(data).decode()


@pytest.fixture
def keyless_client(tmp_path: Path) -> TestClient:
    settings = make_settings(tmp_path, secret_key=None, environment="development")
    with TestClient(create_app(settings)) as client:
        yield client  # type: ignore[misc]


def test_missing_secret_key_is_generated_once_with_mode_0600(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    settings = Settings(data_dir=tmp_path / "data")
    with caplog.at_level("WARNING"):
        key = resolve_secret_key(settings)
        again = resolve_secret_key(settings)
    path = tmp_path / "data" / SECRET_KEY_FILE
    assert key == again == path.read_text().strip()
    assert len(key) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert [r.getMessage() for r in caplog.records].count(
        f"KVRES_SECRET_KEY is not set: generated a random session key in {path}"
    ) == 1


def test_cookie_signed_with_the_published_key_is_not_admin(keyless_client: TestClient) -> None:
    admin = make_user(keyless_client, "ada", role="admin")
    forged = _signed_cookie({"user_id": admin.id}, PUBLISHED_KEY)
    keyless_client.cookies.set("kvres_session", forged)
    assert keyless_client.get("/api/v1/users/me").status_code == 401
    token = keyless_client.get("/api/v1/session").json()["csrf_token"]
    body = {"username": "mallory", "password": "long enough", "role": "admin"}
    response = keyless_client.post("/api/v1/users", json=body, headers={CSRF_HEADER: token})
    assert response.status_code == 401
    assert response.json()["detail"] == "not logged in"


def test_cookie_signed_with_the_real_key_but_no_login_is_refused(
    keyless_client: TestClient, tmp_path: Path
) -> None:
    admin = make_user(keyless_client, "ada", role="admin")
    key = (tmp_path / "data" / SECRET_KEY_FILE).read_text().strip()
    forged = _signed_cookie({"user_id": admin.id, "login": "guessed"}, key)
    keyless_client.cookies.set("kvres_session", forged)
    assert keyless_client.get("/api/v1/users/me").status_code == 401


def test_cookie_saved_before_logout_no_longer_works(client: TestClient) -> None:
    make_user(client, "ada")
    login(client, "ada")
    saved = client.cookies.get("kvres_session")
    assert client.get("/api/v1/users/me").status_code == 200
    assert client.post("/api/v1/logout").status_code == 200
    client.cookies.clear()
    client.cookies.set("kvres_session", saved)
    response = client.get("/api/v1/users/me")
    assert response.status_code == 401
    assert response.json()["detail"] == "not logged in"


def test_password_change_ends_other_sessions(client: TestClient, settings: Settings) -> None:
    make_user(client, "ada")
    other = TestClient(client.app)  # a second browser; the app's lifespan already runs
    login(other, "ada")
    login(client, "ada")
    response = client.post(
        "/api/v1/users/me/password",
        json={"current_password": PASSWORD, "new_password": "a brand new password"},
    )
    assert response.status_code == 200, response.text
    client.headers[CSRF_HEADER] = response.json()["csrf_token"]
    assert client.get("/api/v1/users/me").status_code == 200
    assert other.get("/api/v1/users/me").status_code == 401


def test_password_change_needs_the_current_password(client: TestClient) -> None:
    make_user(client, "ada")
    login(client, "ada")
    response = client.post(
        "/api/v1/users/me/password",
        json={"current_password": "not it at all", "new_password": "a brand new password"},
    )
    assert response.status_code == 403
    assert response.json()["detail"] == "the current password is wrong"
    assert client.get("/api/v1/users/me").status_code == 200


def test_admin_logs_a_user_out_everywhere(client: TestClient) -> None:
    make_user(client, "ada", role="admin")
    bea = make_user(client, "bea")
    one, two = TestClient(client.app), TestClient(client.app)
    login(one, "bea")
    login(two, "bea")
    login(client, "ada")
    response = client.post(f"/api/v1/users/{bea.id}/logout-everywhere")
    assert response.status_code == 200
    assert response.json() == {"ended": 2}
    assert one.get("/api/v1/users/me").status_code == 401
    assert two.get("/api/v1/users/me").status_code == 401
    assert client.get("/api/v1/users/me").status_code == 200


def test_idle_session_expires(client: TestClient, settings: Settings) -> None:
    make_user(client, "ada")
    login(client, "ada")
    long_ago = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=settings.session_idle_s + 5)
    with sessions(client)() as session:
        session.execute(update(UserSession).values(last_seen_at=long_ago))
        session.commit()
    assert client.get("/api/v1/users/me").status_code == 401


def test_session_cookie_is_secure_over_https(settings: Settings) -> None:
    with TestClient(create_app(settings), base_url="https://testserver") as client:
        make_user(client, "ada")
        login(client, "ada")
        cookie = client.get("/api/v1/session").headers.get("set-cookie", "")
        cookie = cookie or client.post("/api/v1/logout").headers["set-cookie"]
        assert "secure" in [p.strip().lower() for p in cookie.split(";")]


def test_session_cookie_is_not_secure_over_plain_http(client: TestClient) -> None:
    response = client.get("/api/v1/session")
    cookie = response.headers["set-cookie"]
    assert "secure" not in [p.strip().lower() for p in cookie.split(";")]
