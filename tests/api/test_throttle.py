"""Login throttling per account and address, and bounded password-hash work (item 2)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.core import security
from app.core.security import CSRF_HEADER, HASH_SLOTS
from app.core.throttle import LoginThrottle
from tests.factories import PASSWORD, make_user


def _try(client: TestClient, username: str, password: str) -> Any:
    token = client.get("/api/v1/session").json()["csrf_token"]
    return client.post(
        "/api/v1/login",
        json={"username": username, "password": password},
        headers={CSRF_HEADER: token},
    )


def test_login_is_locked_after_repeated_failures_even_with_the_right_password(
    client: TestClient,
) -> None:
    make_user(client, "ada")
    codes = [_try(client, "ada", f"wrong guess {i}").status_code for i in range(6)]
    assert codes == [401] * 6
    response = _try(client, "ada", PASSWORD)
    assert response.status_code == 429
    assert int(response.headers["Retry-After"]) >= 1
    assert response.json()["detail"].startswith("too many failed logins for this account")


def test_lock_grows_exponentially_and_clears_on_success() -> None:
    now = [0.0]
    throttle = LoginThrottle(free_failures=2, base_s=1.0, max_lock_s=8.0, clock=lambda: now[0])
    waits = []
    for _ in range(7):
        throttle.failed(["k"])
        waits.append(throttle.retry_after(["k"]))
    assert waits == [0.0, 0.0, 1.0, 2.0, 4.0, 8.0, 8.0]
    throttle.succeeded(["k"])
    assert throttle.retry_after(["k"]) == 0.0


def test_one_address_guessing_many_accounts_is_locked(client: TestClient) -> None:
    make_user(client, "ada")
    codes = [_try(client, f"user{i}", "wrong guess").status_code for i in range(21)]
    assert codes == [401] * 21
    response = _try(client, "ada", PASSWORD)
    assert response.status_code == 429
    assert response.json()["detail"].startswith("too many failed logins for this address")


def test_throttle_table_is_bounded() -> None:
    throttle = LoginThrottle(max_keys=100)
    for i in range(1000):
        throttle.failed([f"account:{i}"])
    assert len(throttle._entries) == 100


def test_parallel_failed_logins_hash_at_most_the_slot_count(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    make_user(client, "ada")
    inner = security._hasher
    active, peak, lock = [0], [0], threading.Lock()

    class CountingHasher:
        def verify(self, password_hash: str, password: str) -> bool:
            with lock:
                active[0] += 1
                peak[0] = max(peak[0], active[0])
            try:
                time.sleep(0.05)
                return bool(inner.verify(password_hash, password))
            finally:
                with lock:
                    active[0] -= 1

        def hash(self, password: str) -> str:
            return str(inner.hash(password))

    monkeypatch.setattr(security, "_hasher", CountingHasher())
    token = client.get("/api/v1/session").json()["csrf_token"]

    def attempt(i: int) -> int:
        response = client.post(
            "/api/v1/login",
            json={"username": f"ada{i}", "password": "wrong"},
            headers={CSRF_HEADER: token},
        )
        return response.status_code

    with ThreadPoolExecutor(12) as pool:
        codes = list(pool.map(attempt, range(12)))
    assert set(codes) == {401}
    assert 1 <= peak[0] <= HASH_SLOTS
