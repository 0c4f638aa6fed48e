"""The wheel serves: built, installed into a fresh virtualenv outside the checkout, migrated,
started, and asked for a page, a vendored static file and the health check.

The wheel is built from a copy of the packaging inputs alone (``pyproject.toml``, the README,
``app/``, ``kvres_core/``), so nothing else of the checkout can leak into it. The virtualenv is
made without pip and filled by this interpreter's pip (``pip --python``), from the configured
package index, with the dependency versions constrained to the ones this test run uses: the
installed KVRes is checked against the same libraries as the rest of the suite, and pip finds
them in its cache rather than fetching newer releases. Every command then runs with no
``PYTHONPATH`` and from a folder outside the checkout, so only the installed package is seen.
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import httpx
import pytest

from app.core.db import alembic_config
from app.core.security import CSRF_HEADER
from kvres_core import __version__
from tests.processes import free_port, serving

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
#: What the wheel is built from; anything else in the checkout must not matter.
PACKAGING_INPUTS = ("pyproject.toml", "README.md", "app", "kvres_core")
#: A vendored browser library, served from the package's static folder.
VENDORED = "vendor/uplot/uPlot.iife.min.js"
PASSWORD = "wheel-test-password"


@dataclass(frozen=True)
class Installed:
    """A virtualenv with the wheel installed, and the environment to run it in."""

    root: Path  # the temporary folder: sources, wheel, venv, data (outside the checkout)
    venv: Path
    env: dict[str, str]

    def kvres(self, *args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(self.venv / "bin" / "kvres"), *args],
            cwd=self.root,
            env=self.env,
            input=stdin,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )


def _run(command: list[str], cwd: Path) -> None:
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=1800)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr}")


def _constraints() -> str:
    """``name==version`` of every distribution this interpreter has, KVRes excepted."""
    pins: dict[str, str] = {}
    for dist in metadata.distributions():
        name = re.sub(r"[-_.]+", "-", dist.metadata["Name"] or "").lower()
        if name and name != "kvres":
            pins.setdefault(name, dist.version)
    return "".join(f"{name}=={version}\n" for name, version in sorted(pins.items()))


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    root = tmp_path_factory.mktemp("wheel").resolve()
    assert not root.is_relative_to(REPO)
    source = root / "source"
    source.mkdir()
    for name in PACKAGING_INPUTS:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, source / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, source / name)
    _run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", "dist", str(source)],
        root,
    )
    (wheel,) = (root / "dist").glob("kvres-*.whl")

    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], root)
    (root / "constraints.txt").write_text(_constraints())
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install"]
    _run([*pip, "--quiet", "-c", "constraints.txt", str(wheel)], root)

    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("KVRES_", "PYTHON")) and k != "VIRTUAL_ENV"
    }
    env |= {
        "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
        "VIRTUAL_ENV": str(venv),
        "KVRES_DATA_DIR": str(root / "data"),
        "KVRES_SECRET_KEY": "wheel-test-" + "k" * 32,
        "KVRES_WORKERS": "1",
    }
    return Installed(root=root, venv=venv, env=env)


@pytest.fixture(scope="module")
def migrated(installed: Installed) -> Installed:
    done = installed.kvres("db", "upgrade")
    assert done.returncode == 0, done.stderr
    done = installed.kvres(
        "user", "add", "lead", "--role", "lead", "--password-stdin", stdin=PASSWORD
    )
    assert done.returncode == 0, done.stderr
    return installed


@pytest.fixture(scope="module")
def server(migrated: Installed) -> Iterator[str]:
    """``kvres serve`` of the installed wheel on a free loopback port: its base URL."""
    port = free_port()
    command = [str(migrated.venv / "bin" / "kvres"), "serve", "--port", str(port)]
    with serving(
        command,
        port=port,
        env=migrated.env,
        log_path=migrated.root / "server.log",
        cwd=migrated.root,
        timeout_s=60.0,
    ) as url:
        yield url


def test_the_installed_package_is_the_wheel_not_the_checkout(installed: Installed) -> None:
    code = (
        "import app.web.pages as p, app.core.db as d; print(p.STATIC_DIR); print(d.MIGRATIONS_DIR)"
    )
    done = subprocess.run(
        [str(installed.venv / "bin" / "python"), "-c", code],
        cwd=installed.root,
        env=installed.env,
        capture_output=True,
        text=True,
        check=True,
    )
    static, migrations = (Path(line) for line in done.stdout.split())
    site = installed.venv / "lib"
    assert static.is_relative_to(site) and static.name == "static", static
    assert migrations.is_relative_to(site) and migrations.name == "migrations", migrations
    assert (static / VENDORED).read_bytes() == (REPO / "app/web/static" / VENDORED).read_bytes()


def test_db_upgrade_from_the_wheel_reaches_the_checkouts_head(migrated: Installed) -> None:
    from alembic.script import ScriptDirectory

    head = ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
    database = migrated.root / "data" / "kvres.sqlite3"
    with sqlite3.connect(database) as connection:
        (version,) = connection.execute("SELECT version_num FROM alembic_version").fetchone()
        users = connection.execute("SELECT username, role FROM user").fetchall()
    connection.close()
    assert version == head
    assert users == [("lead", "lead")]


def test_served_pages_need_a_login_then_render(server: str) -> None:
    with httpx.Client(base_url=server, timeout=30.0) as client:
        first = client.get("/")
        assert first.status_code == 303 and first.headers["location"] == "/login?next=/"
        page = client.get("/login")
        assert page.status_code == 200
        assert "<h1>Log in to KVRes</h1>" in page.text and "/static/js/login.js" in page.text
        token = client.get("/api/v1/session").json()["csrf_token"]
        answer = client.post(
            "/api/v1/login",
            json={"username": "lead", "password": PASSWORD},
            headers={CSRF_HEADER: token},
        )
        assert answer.status_code == 200, answer.text
        dashboard = client.get("/")
    assert dashboard.status_code == 200, (dashboard.headers, dict(client.cookies))
    assert "<h1>Dashboard</h1>" in dashboard.text
    assert f'<meta name="csrf-token" content="{answer.json()["csrf_token"]}">' in dashboard.text


def test_served_static_file_is_the_vendored_library(server: str) -> None:
    response = httpx.get(f"{server}/static/{VENDORED}", timeout=30.0)
    assert response.status_code == 200
    assert response.headers["content-type"].startswith(
        ("text/javascript", "application/javascript")
    )
    assert response.content == (REPO / "app/web/static" / VENDORED).read_bytes()
    assert httpx.get(f"{server}/static/js/no-such-file.js", timeout=30.0).status_code == 404


def test_served_health_is_ok(server: str) -> None:
    response = httpx.get(f"{server}/api/v1/health", timeout=30.0)
    assert response.status_code == 200
    health = response.json()
    assert health["status"] == "ok" and health["database"] == "ok"
    assert health["version"] == __version__ and health["job_runner"] is True
