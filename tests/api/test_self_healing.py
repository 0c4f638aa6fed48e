"""A job pool that heals itself when a worker process dies (item 5), and lists failures (8)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.jobs.base import JobContext, JobKind, Plan, StoreOutcome
from app.jobs.runner import JobRunner
from app.main import create_app
from app.models import Job, JobFailure, JobLog, Rig
from app.services.jobs import create_job
from tests.api.conftest import make_settings
from tests.api.dying_work import square_or_die
from tests.factories import login, make_user, wait_for_job, write_v1_dataset


def _plan(session: Session, job: Job, context: JobContext) -> Plan:
    done = {r.name for r in session.scalars(select(Rig))}
    n = job.params["n"]
    items = [(i, job.params["marker"], job.params["die_at"]) for i in range(n)]
    todo = [it for it in items if f"{job.id}-{it[0]}" not in done]
    return Plan(items=todo, total=n, done=n - len(todo))


def _store(session: Session, job: Job, item: Any, result: int, context: JobContext) -> StoreOutcome:
    session.add(Rig(name=f"{job.id}-{item[0]}", description=str(result)))
    return StoreOutcome()


def _finish(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    return {"rigs": len(list(session.scalars(select(Rig))))}


KINDS = {"squares": JobKind("squares", _plan, square_or_die, _store, _finish, lambda i: f"n{i[0]}")}


def _pool() -> ProcessPoolExecutor:
    return ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))


@pytest.fixture
def factory(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


def _queue(factory: sessionmaker[Session], **params: Any) -> int:
    with factory() as session:
        job = create_job(session=session, kind="squares", params=params, user=None, kinds=KINDS)
        session.commit()
        return job.id


def _runner(factory: sessionmaker[Session], *, max_in_flight: int = 2) -> JobRunner:
    return JobRunner(
        session_factory=factory,
        executor=_pool(),
        kinds=KINDS,
        context=JobContext(data_dir=Path("."), pipeline="unused:unused"),
        poll_interval_s=0.02,
        max_in_flight=max_in_flight,
        replace_executor=_pool,
    )


def test_killed_worker_is_replaced_and_the_job_and_later_jobs_finish(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    runner = _runner(factory)
    try:
        first = _queue(factory, n=6, marker=str(tmp_path / "died"), die_at=2)
        second = _queue(factory, n=3, marker=str(tmp_path / "died"), die_at=-1)
        runner.run_next()
        runner.run_next()
        state = runner.state()
    finally:
        runner.executor.shutdown(wait=True)
    assert (tmp_path / "died").exists()  # a worker really was killed
    assert state.pool_ok and state.pool_restarts == 1
    with factory() as session:
        jobs = [session.get_one(Job, i) for i in (first, second)]
        assert [(j.status, j.progress_done, j.failure_count) for j in jobs] == [
            ("succeeded", 6, 0),
            ("succeeded", 3, 0),
        ]
        names = sorted(r.name for r in session.scalars(select(Rig)))
        assert len(names) == len(set(names)) == 9
        log = [line.message for line in session.scalars(select(JobLog))]
        assert any(m.startswith("a worker died; item submitted again (attempt 2") for m in log)


def test_an_item_that_always_kills_its_worker_fails_alone_after_bounded_attempts(
    factory: sessionmaker[Session], tmp_path: Path
) -> None:
    runner = _runner(factory, max_in_flight=1)
    try:
        job_id = _queue(factory, n=4, marker=str(tmp_path / "always"), die_at=1)
        runner.run_next()
        state = runner.state()
    finally:
        runner.executor.shutdown(wait=True)
    assert state.pool_restarts == 3
    with factory() as session:
        job = session.get_one(Job, job_id)
        assert (job.status, job.failure_count) == ("succeeded", 1)
        assert job.error is not None and job.error.startswith("1 of 4 items failed; first: Broken")
        failures = list(session.scalars(select(JobFailure)))
        assert [(f.item, f.reason.split(":")[0]) for f in failures] == [("n1", "BrokenProcessPool")]
        assert len(list(session.scalars(select(Rig)))) == 3


def test_health_reports_a_broken_pool(tmp_path: Path) -> None:
    pool = _pool()
    try:
        pool.submit(abs, -1).result()  # start the workers
        settings = make_settings(tmp_path)
        with TestClient(create_app(settings, executor=pool)) as client:
            assert client.get("/api/v1/health").json()["status"] == "ok"
            os.kill(next(iter(pool._processes)), signal.SIGKILL)
            deadline = time.monotonic() + 20
            while not pool._broken and time.monotonic() < deadline:
                time.sleep(0.05)
            body = client.get("/api/v1/health").json()
            assert (body["status"], body["job_pool_ok"]) == ("degraded", False)
    finally:
        pool.shutdown(wait=True)


@pytest.mark.slow
def test_server_detect_job_survives_a_killed_worker_and_later_jobs_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "died"
    monkeypatch.setenv("KVRES_TEST_DIE_MARKER", str(marker))
    settings = make_settings(
        tmp_path, executor="process", workers=2, pipeline="tests.api.dying_work:process_or_die"
    )
    with TestClient(create_app(settings)) as client:
        make_user(client, "ada", role="admin")
        login(client, "ada")
        job = _ingest(client, write_v1_dataset(tmp_path / "ds", poses=4))
        dataset = client.get(f"/api/v1/datasets/{job['result']['dataset_id']}").json()
        body = {"model_set_id": dataset["model_set_ids"][0]}
        detect = client.post(f"/api/v1/datasets/{dataset['id']}/detect", json=body).json()
        done = wait_for_job(client, detect["id"], timeout_s=180)
        assert marker.exists()  # a worker really was killed
        assert (done["status"], done["progress_done"], done["failure_count"]) == (
            "succeeded",
            4,
            0,
        )
        health = client.get("/api/v1/health").json()
        assert (health["status"], health["job_pool_ok"], health["job_pool_restarts"]) == (
            "ok",
            True,
            1,
        )
        again = _ingest(client, write_v1_dataset(tmp_path / "ds2", poses=1, name="second"))
        assert again["status"] == "succeeded"


def _ingest(client: TestClient, folder: Path) -> dict[str, Any]:
    response = client.post("/api/v1/datasets/ingest", json={"path": str(folder)})
    assert response.status_code == 202, response.text
    return wait_for_job(client, response.json()["id"], timeout_s=180)
