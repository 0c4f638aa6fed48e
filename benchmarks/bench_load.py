"""Load test of a real server on loopback: bursts that used to stall it, answered now.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_load.py [--burst 100] [--logins 30]
        [--verdicts 25] [--database-url URL]

Starts ``uvicorn app.main:app`` on 127.0.0.1 (the first free port of 8180-8189) with a fresh
data folder, seeds two reviewers and ``--verdicts`` detections, and runs three bursts with
httpx: ``--burst`` parallel unauthenticated ``GET /api/v1/health``; ``--logins`` parallel
wrong logins (real argon2 cost; the server's peak memory is read from /proc); two reviewers
sending ``--verdicts`` verdicts each at once. Each burst runs against two configurations in
the same run: ``bounded`` (the defaults: 8 requests at once, 5 s queue) and ``unbounded``
(``KVRES_MAX_CONCURRENT_REQUESTS=1000``, the limit out of the way). The baseline of the
ratio column is the median latency of the same request sent alone, first. After the verdict
burst the database is checked: every acknowledged verdict stored, no duplicate version.
``--postgres`` runs it all on a throw-away PostgreSQL server instead of SQLite (Debian's
binaries, as the tests use them: tests/pg_server.py).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import secrets
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import httpx
from sqlalchemy import func, select

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.models import CameraModelSet, Dataset, DatasetModelSet, Detection, Pose, ReviewEvent, Rig
from app.services.users import create_user

PASSWORD = "load test password"


@dataclass
class Burst:
    name: str
    codes: Counter[int]
    latencies_s: list[float]
    alone_s: float
    extra: str = ""


def _free_port() -> int:
    for port in range(8180, 8190):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise SystemExit("no free port in 8180-8189")


def _seed(url: str, n_detections: int) -> list[int]:
    upgrade_database(url)
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        for name in ("rev1", "rev2"):
            create_user(session=session, username=name, password=PASSWORD, role="reviewer")
        rig = Rig(name="load")
        session.add(rig)
        session.flush()
        model_set = CameraModelSet(rig_id=rig.id, name="atlo", digest="load")
        dataset = Dataset(
            name="load", rig_id=rig.id, source_format="v1", source_path="-",
            image_width=1024, image_height=1024,
        )  # fmt: skip
        session.add_all([model_set, dataset])
        session.flush()
        session.add(DatasetModelSet(dataset_id=dataset.id, model_set_id=model_set.id))
        ids = []
        for i in range(n_detections):
            pose = Pose(
                dataset_id=dataset.id, pose_key=f"p{i}", sol=i, resolution="full",
                joint_angles_rad=[0.0] * 5, extra={},
            )  # fmt: skip
            session.add(pose)
            session.flush()
            detection = Detection(
                pose_id=pose.id, model_set_id=model_set.id, fiducial="mbcp", ok=True
            )
            session.add(detection)
            session.flush()
            ids.append(detection.id)
        session.commit()
    engine.dispose()
    return ids


def _rss_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field):
            return int(line.split()[1])
    return 0


async def _timed(
    client: httpx.AsyncClient, method: str, url: str, **kw: object
) -> tuple[int, float]:
    started = time.perf_counter()
    try:
        response = await client.request(method, url, **kw)  # type: ignore[arg-type]
        code = response.status_code
    except httpx.HTTPError:
        code = 0  # no answer at all
    return code, time.perf_counter() - started


async def _login(client: httpx.AsyncClient, username: str) -> None:
    token = (await client.get("/api/v1/session")).json()["csrf_token"]
    response = await client.post(
        "/api/v1/login",
        json={"username": username, "password": PASSWORD},
        headers={"X-CSRF-Token": token},
    )
    response.raise_for_status()
    client.headers["X-CSRF-Token"] = response.json()["csrf_token"]


async def _bursts(base: str, pid: int, args: argparse.Namespace, ids: list[int]) -> list[Burst]:
    limits = httpx.Limits(max_connections=400, max_keepalive_connections=400)
    out = []
    async with httpx.AsyncClient(base_url=base, timeout=120, limits=limits) as client:
        alone = statistics.median(
            [(await _timed(client, "GET", "/api/v1/health"))[1] for _ in range(5)]
        )
        answers = await asyncio.gather(
            *(_timed(client, "GET", "/api/v1/health") for _ in range(args.burst))
        )
        out.append(Burst("health", Counter(c for c, _ in answers), [t for _, t in answers], alone))

        token = (await client.get("/api/v1/session")).json()["csrf_token"]
        wrong = {
            "json": {"username": "rev1", "password": "wrong"},
            "headers": {"X-CSRF-Token": token},
        }
        alone = (await _timed(client, "POST", "/api/v1/login", **wrong))[1]
        before = _rss_kib(pid, "VmRSS")
        answers = await asyncio.gather(
            *(
                _timed(client, "POST", "/api/v1/login", json={"username": f"u{i}", "password": "x"},
                       headers={"X-CSRF-Token": token})
                for i in range(args.logins)
            )
        )  # fmt: skip
        peak = _rss_kib(pid, "VmHWM")
        extra = f"RSS {before // 1024} MB before, peak {peak // 1024} MB"
        out.append(
            Burst("logins", Counter(c for c, _ in answers), [t for _, t in answers], alone, extra)
        )

    reviewers = [httpx.AsyncClient(base_url=base, timeout=120, limits=limits) for _ in range(2)]
    try:
        for client, name in zip(reviewers, ("rev1", "rev2"), strict=True):
            await _login(client, name)
        body = {"verdict": "found", "comment": ""}
        alone = (
            await _timed(reviewers[0], "POST", f"/api/v1/detections/{ids[0]}/reviews", json=body)
        )[1]
        answers = await asyncio.gather(
            *(
                _timed(client, "POST", f"/api/v1/detections/{d}/reviews", json=body)
                for client in reviewers
                for d in ids
            )
        )
    finally:
        for client in reviewers:
            await client.aclose()
    out.append(Burst("verdicts", Counter(c for c, _ in answers), [t for _, t in answers], alone))
    return out


def _check_verdicts(url: str, acknowledged: int) -> str:
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        events = session.scalar(select(func.count(ReviewEvent.id))) or 0
        duplicates = session.execute(
            select(ReviewEvent.review_id, ReviewEvent.version)
            .group_by(ReviewEvent.review_id, ReviewEvent.version)
            .having(func.count() > 1)
        ).all()
    engine.dispose()
    # +1: the verdict sent alone before the burst
    stored = f"{events} of {acknowledged + 1} acknowledged verdicts stored"
    return f"{stored}, {len(duplicates)} duplicate versions"


def _run(config: str, env_extra: dict[str, str], args: argparse.Namespace) -> list[Burst]:
    with tempfile.TemporaryDirectory(prefix="kvres-load-") as tmp:
        url = args.database_url or f"sqlite:///{Path(tmp) / 'kvres.sqlite3'}"
        ids = _seed(url, args.verdicts)
        port = _free_port()
        env = {
            **os.environ,
            "KVRES_DATA_DIR": tmp,
            "KVRES_DATABASE_URL": url,
            "KVRES_SECRET_KEY": secrets.token_urlsafe(48),
            "KVRES_WORKERS": "1",
            "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
            **env_extra,
        }
        cmd = [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1",
               "--port", str(port), "--log-level", "warning"]  # fmt: skip
        server = subprocess.Popen(cmd, env=env)
        try:
            base = f"http://127.0.0.1:{port}"
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                try:
                    if httpx.get(f"{base}/api/v1/health", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.2)
            bursts = asyncio.run(_bursts(base, server.pid, args, ids))
        finally:
            server.terminate()
            server.wait(30)
        bursts[-1].extra = _check_verdicts(url, bursts[-1].codes[201])
        for b in bursts:
            b.name = f"{config:9s} {b.name}"
        return bursts


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burst", type=int, default=100)
    parser.add_argument("--logins", type=int, default=30)
    parser.add_argument("--verdicts", type=int, default=25)
    parser.add_argument("--postgres", action="store_true", help="PostgreSQL instead of SQLite")
    args = parser.parse_args()
    args.database_url = None
    if args.postgres:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.pg_server import create_database, find_server_binaries, postgres_server

        bin_dir = find_server_binaries()
        if bin_dir is None:
            raise SystemExit("--postgres: no PostgreSQL server binaries (initdb) found")
        with postgres_server(bin_dir) as admin_url:
            args.database_url = create_database(admin_url)
            rows = _run("bounded", {}, args)
            args.database_url = create_database(admin_url)
            rows += _run("unbounded", {"KVRES_MAX_CONCURRENT_REQUESTS": "1000"}, args)
    else:
        rows = _run("bounded", {}, args)
        rows += _run("unbounded", {"KVRES_MAX_CONCURRENT_REQUESTS": "1000"}, args)
    print(f"{'configuration / burst':26s} {'n':>4s} {'2xx':>4s} {'4xx':>4s} {'503':>4s} "
          f"{'5xx':>4s} {'none':>4s} {'alone s':>8s} {'p50 s':>7s} {'p95 s':>7s} {'max s':>7s} "
          f"{'p95/alone':>9s}  notes")  # fmt: skip
    for b in rows:
        n = sum(b.codes.values())
        ok = sum(v for k, v in b.codes.items() if 200 <= k < 300)
        client = sum(v for k, v in b.codes.items() if 400 <= k < 500)
        server = sum(v for k, v in b.codes.items() if k >= 500 and k != 503)
        p95 = _pct(b.latencies_s, 0.95)
        print(f"{b.name:26s} {n:4d} {ok:4d} {client:4d} {b.codes[503]:4d} {server:4d} "
              f"{b.codes[0]:4d} {b.alone_s:8.3f} {_pct(b.latencies_s, 0.5):7.3f} {p95:7.3f} "
              f"{max(b.latencies_s):7.3f} {p95 / b.alone_s:9.1f}  {b.extra}")  # fmt: skip


if __name__ == "__main__":
    main()
