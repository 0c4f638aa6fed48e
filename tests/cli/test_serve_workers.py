"""``kvres serve --workers 2`` as real processes: two web workers answer, one ``kvres jobs``
process beside them runs each job once, and stopping the server leaves no process behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import psutil
import pytest

from tests.factories import PASSWORD, write_browser_dataset
from tests.processes import free_port, http_login, http_wait_job, serving

SECRET = "workers-test-secret-key-of-32-characters-or-more"
CONNECTIONS = 40
KVRES = [sys.executable, "-m", "app.cli"]


def _env(data_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("KVRES_")}
    return env | {
        "KVRES_ENVIRONMENT": "test",
        "KVRES_DATA_DIR": str(data_dir),
        "KVRES_SECRET_KEY": SECRET,
        "KVRES_EXECUTOR": "thread",
        "KVRES_WORKERS": "2",
        "KVRES_JOB_POLL_INTERVAL_S": "0.05",
    }


def _login(client: httpx.Client, username: str) -> None:
    http_login(client, username, PASSWORD)


def _wait_job(client: httpx.Client, job_id: int, timeout_s: float = 90.0) -> Any:
    return http_wait_job(client, job_id, timeout_s=timeout_s)


def _server_process(port: int) -> psutil.Process:
    """The ``kvres serve`` this test started on ``port`` (uvicorn's supervisor)."""
    (server,) = [p for p in psutil.Process().children() if str(port) in p.cmdline()]
    return server


def _wait_started(log_path: Path, *, workers: int, timeout_s: float = 60.0) -> None:
    """Until each web worker has said its start-up is complete (the first answers sooner)."""
    deadline = time.monotonic() + timeout_s
    while log_path.read_text().count("Application startup complete.") < workers:
        if time.monotonic() > deadline:
            raise TimeoutError(f"not {workers} workers started:\n{log_path.read_text()}")
        time.sleep(0.1)


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, int, list[psutil.Process]]]:
    env = _env(tmp_path / "data")
    # A fresh data folder: the server, not ``user add``, makes the database.
    port = free_port()
    command = [*KVRES, "serve", "--workers", "2", "--port", str(port)]
    seen: list[psutil.Process] = []
    with serving(
        command, port=port, env=env, log_path=tmp_path / "server.log", timeout_s=60
    ) as url:
        subprocess.run(
            [*KVRES, "user", "add", "admin", "--role", "admin", "--password-stdin"],
            input=PASSWORD + "\n",
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
        _wait_started(tmp_path / "server.log", workers=2)
        yield url, port, seen
        # Every process the server started, remembered before it stops.
        seen.extend(_server_process(port).children(recursive=True))
    # After the server stopped, none of them is left.
    _, alive = psutil.wait_procs(seen, timeout=10)
    log = (tmp_path / "server.log").read_text()
    assert alive == [], (alive, log)
    # The job process stopped on its SIGTERM (not killed), and was expected to.
    assert "stopping: a running job stays running" in log
    assert "the job process exited" not in log and "did not stop" not in log


def _holding_workers(port: int, server: psutil.Process, client_ports: set[int]) -> Counter[int]:
    """How many of ``client_ports``' connections each child of ``server`` holds open."""
    held: Counter[int] = Counter()
    for child in server.children(recursive=True):
        for c in child.net_connections(kind="tcp"):
            if c.laddr and c.laddr.port == port and c.raddr and c.raddr.port in client_ports:
                held[child.pid] += 1
    return held


def test_serve_two_workers_answer_and_run_each_job_once(
    served: tuple[str, int, list[psutil.Process]], tmp_path: Path
) -> None:
    url, port, _ = served
    server = _server_process(port)
    children = server.children(recursive=True)
    jobs = [p for p in children if p.cmdline()[-1:] == ["jobs"]]
    assert len(jobs) == 1, [p.cmdline() for p in children]

    # Forty connections at once, each left open after its answer, so the worker that holds
    # it can be read from the process table.
    clients = [httpx.Client(base_url=url, timeout=30.0) for _ in range(CONNECTIONS)]
    try:
        with ThreadPoolExecutor(CONNECTIONS) as pool:
            answers = list(pool.map(lambda c: c.get("/api/v1/health"), clients))
        assert [a.status_code for a in answers] == [200] * CONNECTIONS
        # A web worker runs no jobs and says so, healthy.
        assert {(a.json()["status"], a.json()["job_runner"]) for a in answers} == {("ok", False)}
        client_ports = {
            c.laddr.port
            for c in psutil.Process().net_connections(kind="tcp")
            if c.raddr and c.raddr.port == port and c.status == psutil.CONN_ESTABLISHED
        }
        assert len(client_ports) == CONNECTIONS
        held = _holding_workers(port, server, client_ports)
    finally:
        for c in clients:
            c.close()
    assert sum(held.values()) == CONNECTIONS
    assert len(held) == 2, held
    assert jobs[0].pid not in held

    dataset = write_browser_dataset(tmp_path / "dataset")
    with httpx.Client(base_url=url, timeout=30.0) as admin:
        _login(admin, "admin")
        job = admin.post("/api/v1/datasets/ingest", json={"path": str(dataset)}).json()
        ingested = _wait_job(admin, job["id"])
        assert (ingested["status"], ingested["attempts"]) == ("succeeded", 1), ingested
        dataset_id = ingested["result"]["dataset_id"]
        model_set_id = ingested["result"]["model_sets"][0]["id"]
        job = admin.post(
            f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
        ).json()
        detected = _wait_job(admin, job["id"])
        assert (detected["status"], detected["attempts"]) == ("succeeded", 1), detected
        assert detected["progress_done"] == detected["progress_total"] == 4
        rows = admin.get("/api/v1/detections", params={"dataset_id": dataset_id}).json()
        assert sorted(r["pose_key"] for r in rows) == sorted({r["pose_key"] for r in rows})
        assert len(rows) == 4


def test_jobs_alone_runs_the_queue_and_stops_on_sigterm(tmp_path: Path) -> None:
    from app.core.config import Settings
    from app.core.db import make_engine, make_session_factory, session_scope, upgrade_database
    from app.jobs.kinds import JOB_KINDS
    from app.models import Job
    from app.services.jobs import create_job

    env = _env(tmp_path / "data")
    settings = Settings(data_dir=tmp_path / "data", secret_key=SECRET, environment="test")
    url = settings.resolved_database_url
    upgrade_database(url)
    dataset = write_browser_dataset(tmp_path / "dataset")
    engine = make_engine(url)
    try:
        sessions = make_session_factory(engine)
        with session_scope(sessions) as session:
            params = {"path": str(dataset.resolve())}
            job = create_job(
                session=session, kind="ingest", params=params, user=None, kinds=list(JOB_KINDS)
            )
            job_id = job.id
        log_path = tmp_path / "jobs.log"
        with log_path.open("w") as log:
            process = subprocess.Popen(
                [*KVRES, "jobs"], env=env, stdout=log, stderr=subprocess.STDOUT
            )
            try:
                deadline = time.monotonic() + 90
                status = "queued"
                while status in ("queued", "running") and time.monotonic() < deadline:
                    time.sleep(0.1)
                    with session_scope(sessions) as session:
                        found = session.get(Job, job_id)
                        assert found is not None
                        status = found.status
                process.send_signal(signal.SIGTERM)
                returncode = process.wait(timeout=30)
            finally:
                if process.poll() is None:
                    process.kill()
                    process.wait()
    finally:
        engine.dispose()
    assert status == "succeeded", log_path.read_text()
    assert returncode == 0, log_path.read_text()
    assert "stopping: a running job stays running" in log_path.read_text()
