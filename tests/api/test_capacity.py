"""A burst is queued briefly or answered 503 with Retry-After at once, never 500 (item 3)."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core import security
from app.core.config import Settings
from app.core.security import CSRF_HEADER
from app.main import create_app
from tests.api.conftest import make_settings


class _SlowHasher:
    """Every verification takes 0.3 s, as a real argon2 under load would."""

    def verify(self, password_hash: str, password: str) -> bool:
        time.sleep(0.3)
        return False

    def hash(self, password: str) -> str:
        return "$argon2id$v=19$m=8,t=1,p=1$c2FsdHNhbHQ$aGFzaGhhc2hoYXNoaGFzaA"


def test_pool_has_a_connection_for_every_concurrent_request(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, max_concurrent_requests=6)
    with TestClient(create_app(settings)) as client:
        pool = client.app.state.sessions.kw["bind"].pool  # type: ignore[attr-defined]
        assert pool.size() == settings.database_pool_size == 6 + 4


def test_burst_gets_503_with_retry_after_quickly_never_500(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings: Settings = make_settings(
        tmp_path, max_concurrent_requests=2, request_queue_timeout_s=0.2
    )
    monkeypatch.setattr(security, "_hasher", _SlowHasher())
    with TestClient(create_app(settings)) as client:
        token = client.get("/api/v1/session").json()["csrf_token"]

        def attempt(i: int) -> tuple[int, float, str | None]:
            started = time.monotonic()
            response = client.post(
                "/api/v1/login",
                json={"username": f"u{i}", "password": "wrong"},
                headers={CSRF_HEADER: token},
            )
            return (
                response.status_code,
                time.monotonic() - started,
                response.headers.get("retry-after"),
            )

        with ThreadPoolExecutor(30) as pool:
            answers = list(pool.map(attempt, range(30)))
    codes = [code for code, _, _ in answers]
    assert set(codes) <= {401, 503}, codes
    assert codes.count(503) >= 15
    assert codes.count(401) >= 2
    busy = [(elapsed, retry) for code, elapsed, retry in answers if code == 503]
    assert all(retry == "1" for _, retry in busy)
    assert max(elapsed for elapsed, _ in busy) < 5.0
