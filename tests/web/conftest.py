"""Browser tests: the app under uvicorn on a free localhost port, driven by headless Chromium.

The browser is the system's (Debian's ``chromium``; Playwright never downloads one). Without
it the tests skip, saying why, except under ``CI=true`` where a missing browser fails.
The server gets a fresh data folder with a small v1 dataset (four poses whose plate is in
view of both cameras, positions from measurements.csv), ingested and detected through the API
before the tests start, with a review policy that asks two verdicts of every detection.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import httpx
import pytest

from tests.factories import PASSWORD, write_browser_dataset
from tests.processes import free_port, http_login, http_wait_job, serving

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SECRET = "browser-test-secret-key-of-32-characters-or-more"


def chromium_path() -> str | None:
    for candidate in (
        "/usr/bin/chromium",
        shutil.which("chromium"),
        shutil.which("chromium-browser"),
    ):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


def _require_browser() -> str:
    path = chromium_path()
    reason = None
    if path is None:
        reason = "no system Chromium (apt-get install chromium; make test does it as root)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            reason = "Playwright for Python is not installed (pip install -e '.[test]')"
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests need a browser under CI: {reason}")
        pytest.skip(reason)
    assert path is not None
    return path


@contextmanager
def running_server(root: Path, env: dict[str, str]) -> Iterator[str]:
    """The app under uvicorn on a free loopback port, its log in ``root/server.log``: the
    base URL once ``/api/v1/health`` answers; stopped on exit."""
    port = free_port()
    command = [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1"]
    with serving(
        [*command, "--port", str(port)], port=port, env=env, log_path=root / "server.log"
    ) as url:
        yield url


@dataclass
class LiveServer:
    url: str
    dataset_id: int
    model_set_id: int
    admin: httpx.Client
    data_dir: Path | None = None

    def api(self, path: str, **params: Any) -> Any:
        response = self.admin.get(f"{self.url}/api/v1{path}", params=params)
        response.raise_for_status()
        return response.json()


def _login(client: httpx.Client, url: str, username: str) -> None:
    http_login(client, username, PASSWORD, url=url)


def _wait_job(client: httpx.Client, url: str, job_id: int, timeout_s: float = 60.0) -> Any:
    return http_wait_job(client, job_id, url=url, timeout_s=timeout_s)


@pytest.fixture(scope="session")
def browser_path() -> str:
    return _require_browser()


@pytest.fixture(scope="session")
def live_server(
    browser_path: str, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[LiveServer]:
    root = tmp_path_factory.mktemp("web")
    data_dir = root / "data"
    dataset = write_browser_dataset(root / "dataset")
    env = {
        **os.environ,
        "KVRES_ENVIRONMENT": "test",
        "KVRES_DATA_DIR": str(data_dir),
        "KVRES_SECRET_KEY": SECRET,
        "KVRES_EXECUTOR": "thread",
        "KVRES_WORKERS": "2",
        "KVRES_JOB_POLL_INTERVAL_S": "0.05",
    }
    for name, role in (("admin", "admin"), ("ann", "reviewer"), ("bob", "reviewer")):
        subprocess.run(
            [
                sys.executable,
                "-m",
                "app.cli",
                "user",
                "add",
                name,
                "--role",
                role,
                "--password-stdin",
            ],
            input=PASSWORD + "\n",
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
    with running_server(root, env) as url:
        admin = httpx.Client(timeout=30.0)
        try:
            _login(admin, url, "admin")
            job = admin.post(f"{url}/api/v1/datasets/ingest", json={"path": str(dataset)}).json()
            ingested = _wait_job(admin, url, job["id"])
            assert ingested["status"] == "succeeded", ingested
            dataset_id = ingested["result"]["dataset_id"]
            model_set_id = ingested["result"]["model_sets"][0]["id"]
            job = admin.post(
                f"{url}/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
            ).json()
            detected = _wait_job(admin, url, job["id"])
            assert detected["status"] == "succeeded", detected
            # Every detection needs two verdicts, so each reviewer's queue starts with all four.
            policy = admin.put(
                f"{url}/api/v1/datasets/{dataset_id}/review-policy",
                json={"required_verdicts": 2, "review_all": True},
            )
            policy.raise_for_status()
            yield LiveServer(url, dataset_id, model_set_id, admin, data_dir)
        finally:
            admin.close()


@pytest.fixture(scope="session")
def browser(browser_path: str) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=browser_path, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    # Playwright's string predicates (wait_for_function) are evaluated in the page, which the
    # app's CSP (no 'unsafe-eval') refuses; tests/web/test_security_browser.py runs without this.
    context = browser.new_context(viewport={"width": 1400, "height": 900}, bypass_csp=True)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield page
    context.close()
    assert errors == [], f"errors in the page's scripts: {errors}"


def log_in(page: Any, server: LiveServer, username: str, *, next_path: str = "/") -> None:
    page.goto(f"{server.url}/login?next={quote(next_path)}")
    page.fill("#login-username", username)
    page.fill("#login-password", PASSWORD)
    page.click("#login-submit")
    page.wait_for_url(f"{server.url}{next_path}*")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Browser tests wait on a real server, browser and job runner: on a loaded 2-core machine
    a wait can run out. Each gets two more tries (pytest-rerunfailures), reported as reruns;
    ``KVRES_BROWSER_RERUNS=0`` runs each once (to see a first failure)."""
    reruns = int(os.environ.get("KVRES_BROWSER_RERUNS", "2"))
    here = Path(__file__).parent
    if reruns <= 0:
        return
    for item in items:
        if Path(str(item.fspath)).parent == here:
            item.add_marker(pytest.mark.flaky(reruns=reruns))
