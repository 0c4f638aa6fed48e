"""Each API test gets its own data folder and database, migrated at app start-up.

The database is an SQLite file in the data folder, or, with ``KVRES_TEST_DATABASE=postgresql``,
a new database on a throw-away PostgreSQL server started for the session (tests/pg_server.py).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.main import create_app
from tests.pg_server import create_database, find_server_binaries, postgres_server

BACKEND = os.environ.get("KVRES_TEST_DATABASE", "sqlite")
_POSTGRES_ADMIN_URL: list[str] = []


def make_settings(tmp_path: Path, **changes: object) -> Settings:
    values: dict[str, object] = {
        "environment": "test",
        "data_dir": tmp_path / "data",
        "secret_key": "test-secret-key-of-at-least-32-characters",
        "executor": "thread",
        "workers": 2,
        "job_poll_interval_s": 0.02,
    }
    if BACKEND == "postgresql" and "database_url" not in changes:
        values["database_url"] = create_database(_POSTGRES_ADMIN_URL[0])
    values.update(changes)
    return Settings(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="session", autouse=True)
def database_backend() -> Iterator[str]:
    """Start the PostgreSQL server when the tests run against it."""
    if BACKEND == "sqlite":
        yield BACKEND
        return
    if BACKEND != "postgresql":
        pytest.fail(f"KVRES_TEST_DATABASE must be sqlite or postgresql, got {BACKEND!r}")
    bin_dir = find_server_binaries()
    if bin_dir is None:
        message = "KVRES_TEST_DATABASE=postgresql but no PostgreSQL server (initdb) is installed"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    with postgres_server(bin_dir) as url:
        _POSTGRES_ADMIN_URL.append(url)
        yield BACKEND
        _POSTGRES_ADMIN_URL.clear()


@pytest.fixture(scope="module")
def dask_scheduler() -> Iterator[str]:
    """The address of an in-process LocalCluster of two one-thread workers, shared by a test
    module's tests and closed after it (its threads draw from ``random``, which hypothesis,
    in later modules, takes for a strategy's own use)."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        dashboard_address="127.0.0.1:0",
        host="127.0.0.1",
    ) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(params=["thread", "dask"])
def executor_changes(request: pytest.FixtureRequest) -> dict[str, object]:
    """Settings that run job items in threads, or on the Dask cluster (one test each)."""
    if request.param == "dask":
        return {"executor": "dask", "dask_scheduler": request.getfixturevalue("dask_scheduler")}
    return {"executor": "thread"}


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as test_client:
        yield test_client


@pytest.fixture(autouse=True)
def cheap_password_hashes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Argon2 at its smallest cost: the tests check the logic, not the hash's strength."""
    from argon2 import PasswordHasher

    from app.core import security

    monkeypatch.setattr(
        security, "_hasher", PasswordHasher(time_cost=1, memory_cost=8, parallelism=1)
    )
