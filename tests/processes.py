"""Servers the tests start as processes: a free loopback port, a process that serves until its
health check answers, and the two calls every test of a live server makes (log in, wait for a
job)."""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx


def free_port() -> int:
    """A loopback port nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def serving(
    command: Sequence[str],
    *,
    port: int,
    env: Mapping[str, str],
    log_path: Path,
    cwd: Path | None = None,
    timeout_s: float = 30.0,
) -> Iterator[str]:
    """``command`` (a server on ``port``), its output in ``log_path``: the base URL once
    ``/api/v1/health`` answers 200; terminated (killed if it must be) on exit."""
    url = f"http://127.0.0.1:{port}"
    with log_path.open("w") as log:
        process = subprocess.Popen(
            list(command), cwd=cwd, env=dict(env), stdout=log, stderr=subprocess.STDOUT
        )
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                try:
                    if httpx.get(f"{url}/api/v1/health", timeout=5.0).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if process.poll() is not None or time.monotonic() > deadline:
                    log.flush()
                    raise RuntimeError(f"{command[0]} did not start:\n{log_path.read_text()}")
                time.sleep(0.1)
            yield url
        finally:
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def http_login(client: httpx.Client, username: str, password: str, *, url: str = "") -> None:
    """Log ``client`` in over HTTP (``url`` before each path, or the client's base URL) and keep
    the session's CSRF token in its headers."""
    token = client.get(f"{url}/api/v1/session").json()["csrf_token"]
    response = client.post(
        f"{url}/api/v1/login",
        json={"username": username, "password": password},
        headers={"X-CSRF-Token": token},
    )
    response.raise_for_status()
    client.headers["X-CSRF-Token"] = response.json()["csrf_token"]


def http_wait_job(
    client: httpx.Client, job_id: int, *, url: str = "", timeout_s: float = 60.0
) -> Any:
    """The job's JSON once it has ended (succeeded, failed or cancelled)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"{url}/api/v1/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.1)
    raise TimeoutError(f"job {job_id} did not finish")
