"""The review app's endpoints at scale: latency percentiles and server memory, two databases.

    python benchmarks/bench_app.py [--poses 100000] [--database sqlite|postgresql]
                                   [--requests 20] [--json FILE] [--endpoint NAME ...]
                                   [--server-workers 1]

For each database a fresh one is built in a temporary folder by bulk SQL through the models'
tables (one rig, model set and dataset; ``--poses`` poses with one detection and residual each;
a verdict by another reviewer on every fourth detection; every foreign key and constraint
valid; then ``ANALYZE``, and ``VACUUM`` on PostgreSQL, as after any bulk load), then the
server is started (uvicorn with ``--server-workers`` web worker processes, default 1, as
``kvres serve --workers N`` runs them; no job runner) and each endpoint is
requested ``--requests`` times one at a time (c1), then ``--requests`` times from 8 clients at
once (c8), logged in as a reviewer:

queue (``/detections?queue=true&mine_unreviewed=true&limit=N``, N the page size the review
page asks for, read from its script and printed), queue500 (the same with ``limit=500``),
detail, overlays, trend, summary, scoring, verdict (POST of a review). Detail, overlays and
verdict take a different detection each time. The server keeps the summary's, trend's and
scoring's figures until the next write (app/services/versions.py), so their first request
computes and the others read what was kept; ``--endpoint summary_after_verdict`` /
``scoring_after_verdict`` time them right after an (untimed) verdict instead, each request
computing again.

Printed per database: each endpoint's first request (timed apart: it computes what the
server keeps), then p50 / p95 / p99 in ms per endpoint and concurrency, and the server's peak
RSS (summed over the uvicorn process and its children: each worker keeps its own figures).
A request answered with an error, or not answered within ``--timeout`` seconds, is timed and
counted (``errors``), not retried. ``--json FILE`` writes the same figures (each cell also has
``errors``, each endpoint ``first_ms``):
``{"poses": N, "server_workers": N, "databases": {"sqlite": {"rss_mb": .., "endpoints":
{NAME: {"c1": {"p50_ms": .., "p95_ms": .., "p99_ms": ..}, "c8": {...}}}}, "postgresql": {...}}}``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psutil
from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.core.security import CSRF_HEADER
from app.models import (
    CameraModel,
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Detection,
    Pose,
    Residual,
    Review,
    Rig,
)
from app.services.suspicion import backfill_suspicion
from app.services.users import create_user

ROOT = Path(__file__).resolve().parents[1]
PASSWORD = "bench-password-123"
ENDPOINTS = ("queue", "queue500", "detail", "overlays", "trend", "summary", "scoring", "verdict")
REVIEW_SCRIPT = ROOT / "app" / "web" / "static" / "js" / "review.js"
AFTER_VERDICT = ("summary_after_verdict", "scoring_after_verdict")
"""Asked only with ``--endpoint``: the summary or scoring right after a verdict (not timed),
which makes the server compute again what it kept from the previous request."""
_CHUNK = 5000


def _bulk(session: Session, table: Any, rows: list[dict[str, Any]]) -> None:
    for start in range(0, len(rows), _CHUNK):
        session.execute(insert(table), rows[start : start + _CHUNK])


def build_database(url: str, poses: int) -> dict[str, Any]:
    """The schema by migration, then the rows by bulk inserts; ids the requests need."""
    upgrade_database(url)
    engine = make_engine(url, pool_size=2)
    with make_session_factory(engine)() as session:
        reviewer = create_user(
            session=session, username="bench", password=PASSWORD, role="reviewer"
        )
        other = create_user(session=session, username="other", password=PASSWORD, role="reviewer")
        rig = Rig(name="bench-rig")
        session.add(rig)
        session.flush()
        model_set = CameraModelSet(
            rig_id=rig.id,
            name="atlo",
            digest="bench",
            models=[
                CameraModel(resolution="full", camera=c, model_type="CAHV", model_text="")
                for c in ("left", "right")
            ],
        )
        dataset = Dataset(
            name="bench",
            rig_id=rig.id,
            source_format="v1",
            source_path="/bench",
            image_width=1024,
            image_height=1024,
        )
        session.add_all([model_set, dataset])
        session.flush()
        session.add(DatasetModelSet(dataset_id=dataset.id, model_set_id=model_set.id))
        rng = np.random.default_rng(17)
        _bulk(
            session,
            Pose,
            [
                {
                    "dataset_id": dataset.id,
                    "pose_key": f"p{i:06d}",
                    "sol": i // 40,
                    "resolution": "full",
                    "joint_angles_rad": [0.0, -0.5, 1.0, 0.2, 0.0],
                    "measurements": [],
                    "extra": {},
                }
                for i in range(poses)
            ],
        )
        pose_ids = list(session.scalars(select(Pose.id).order_by(Pose.id)))
        residual_mm = rng.gamma(2.0, 2.5, poses)
        _bulk(
            session,
            Detection,
            [_detection(p, model_set.id, i, rng) for i, p in enumerate(pose_ids)],
        )
        detection_ids = list(session.scalars(select(Detection.id).order_by(Detection.id)))
        _bulk(
            session,
            Residual,
            [
                {
                    "detection_id": d,
                    "vision_m": [1.0, 0.0, 0.5],
                    "kinematic_m": [1.0, 0.0, 0.5 - float(r) / 1e3],
                    "residual_m": [0.0, 0.0, float(r) / 1e3],
                    "residual_mm": float(r),
                    "ray_gap_m": 0.001,
                    "over_spec": bool(r > 10.0),
                }
                for d, r in zip(detection_ids, residual_mm, strict=True)
            ],
        )
        _bulk(
            session,
            Review,
            [
                {"detection_id": d, "user_id": other.id, "verdict": "found", "comment": ""}
                for d in detection_ids[::4]
            ],
        )
        backfill_suspicion(session.connection())
        session.commit()
        ids = {
            "dataset_id": dataset.id,
            "model_set_id": model_set.id,
            "detection_ids": detection_ids,
            "reviewer": reviewer.username,
        }
    # What autovacuum (PostgreSQL) or an analyst's `ANALYZE` does soon after a bulk load: the
    # planner's statistics and, on PostgreSQL, the visibility map its index-only scans read.
    with engine.connect() as c:
        c.execution_options(isolation_level="AUTOCOMMIT").exec_driver_sql(
            "VACUUM ANALYZE" if engine.dialect.name == "postgresql" else "ANALYZE"
        )
    engine.dispose()
    return ids


def _detection(pose_id: int, model_set_id: int, i: int, rng: np.random.Generator) -> dict[str, Any]:
    shift = rng.normal(0.0, 0.5, 2)
    return {
        "pose_id": pose_id,
        "model_set_id": model_set_id,
        "fiducial": "mbcp",
        "ok": True,
        "reason": "",
        "predicted_left_sample": 500.0,
        "predicted_left_line": 400.0,
        "predicted_right_sample": 480.0,
        "predicted_right_line": 400.0,
        "detected_left_sample": 500.0 + float(shift[0]),
        "detected_left_line": 400.0 + float(shift[1]),
        "detected_right_sample": 480.0 + float(shift[0]),
        "detected_right_line": 400.0,
        "score_left": float(rng.uniform(0.3, 1.0)),
        "score_right": float(rng.uniform(0.3, 1.0)),
        "metrics": {"peak_score": 0.9},
        "auto_verdict": "accepted" if i % 3 else "rejected",
        "detector_config": {},
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextlib.contextmanager
def server(url: str, data_dir: Path, workers: int) -> Iterator[tuple[str, psutil.Process]]:
    """uvicorn with ``workers`` web workers on a free local port, no job runner; stopped at the
    end."""
    port = _free_port()
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "KVRES_DATA_DIR": str(data_dir),
        "KVRES_DATABASE_URL": url,
        "KVRES_SECRET_KEY": "bench-secret-key-of-at-least-32-characters",
        "KVRES_RUN_JOBS": "false",
        "KVRES_REQUEST_QUEUE_TIMEOUT_S": "120",
    }
    command = [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1"]
    process = subprocess.Popen(
        [*command, "--port", str(port), "--log-level", "warning", "--workers", str(workers)],
        env=env,
        cwd=ROOT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{base}/api/v1/health", timeout=5).status_code == 200:
                    break
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the server did not start (exit code {process.poll()})")
            time.sleep(0.2)
        yield base, psutil.Process(process.pid)
    finally:
        process.terminate()
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class PeakRss:
    """Samples the resident memory of a process and its children, summed, every 50 ms in a
    thread; ``peak_mb`` at the end."""

    def __init__(self, process: psutil.Process) -> None:
        self.peak_mb = 0.0
        self._process = process
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while not self._stop.is_set():
            total = 0
            for process in (self._process, *self._children()):
                with contextlib.suppress(psutil.Error):
                    total += process.memory_info().rss
            self.peak_mb = max(self.peak_mb, total / 2**20)
            self._stop.wait(0.05)

    def _children(self) -> list[psutil.Process]:
        try:
            return self._process.children(recursive=True)
        except psutil.Error:
            return []

    def __enter__(self) -> PeakRss:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def review_page_size(script: Path = REVIEW_SCRIPT) -> int:
    """The number of rows the review page asks the queue for: its ``PAGE`` default."""
    text = script.read_text(encoding="utf-8")
    found = re.search(r"const PAGE = .*\|\|\s*(\d+)", text)
    if found is None:
        raise RuntimeError(f"{script.name}: no 'const PAGE = ... || <rows>' line to read")
    return int(found.group(1))


def _before(ids: dict[str, Any]) -> dict[str, Callable[[httpx.Client, int], httpx.Response]]:
    """What runs untimed before each request of an endpoint: a verdict for the
    ``*_after_verdict`` ones."""
    detections = ids["detection_ids"]

    def verdict(c: httpx.Client, k: int) -> httpx.Response:
        detection = int(detections[(k * 104729 + 17) % len(detections)])
        return c.post(f"/api/v1/detections/{detection}/reviews", json={"verdict": "unsure"})

    return {name: verdict for name in AFTER_VERDICT}


def _requests(ids: dict[str, Any]) -> dict[str, Callable[[httpx.Client, int], httpx.Response]]:
    detections = ids["detection_ids"]
    page = review_page_size()
    ms, ds = ids["model_set_id"], ids["dataset_id"]

    def pick(k: int) -> int:
        return int(detections[(k * 7919) % len(detections)])

    return {
        "queue": lambda c, k: c.get(
            "/api/v1/detections", params={"queue": "true", "mine_unreviewed": "true", "limit": page}
        ),
        "queue500": lambda c, k: c.get(
            "/api/v1/detections", params={"queue": "true", "mine_unreviewed": "true", "limit": 500}
        ),
        "detail": lambda c, k: c.get(f"/api/v1/detections/{pick(k)}"),
        "overlays": lambda c, k: c.get(f"/api/v1/detections/{pick(k)}/overlays"),
        "trend": lambda c, k: c.get("/api/v1/trend", params={"model_set_id": ms}),
        "summary": lambda c, k: c.get("/api/v1/summary"),
        "scoring": lambda c, k: c.get(
            f"/api/v1/datasets/{ds}/scoring", params={"model_set_id": ms}
        ),
        "verdict": lambda c, k: c.post(
            f"/api/v1/detections/{pick(k + 1_000_003)}/reviews", json={"verdict": "found"}
        ),
        "summary_after_verdict": lambda c, k: c.get("/api/v1/summary"),
        "scoring_after_verdict": lambda c, k: c.get(
            f"/api/v1/datasets/{ds}/scoring", params={"model_set_id": ms}
        ),
    }


def _percentiles(seconds: list[float]) -> dict[str, float]:
    ms = 1000.0 * np.asarray(seconds)
    return {f"p{q}_ms": round(float(np.percentile(ms, q)), 2) for q in (50, 95, 99)}


def _first(
    base: str,
    cookies: httpx.Cookies,
    headers: dict[str, str],
    timeout_s: float,
    call: Callable[[httpx.Client, int], httpx.Response],
    k: int,
) -> float | None:
    """The endpoint's first request, timed apart (ms; None when it failed): it computes what
    the server then keeps until the next write, so the c1 and c8 cells time the requests after
    it and the ``*_after_verdict`` endpoints the cost after a write."""
    with httpx.Client(base_url=base, cookies=cookies, headers=headers, timeout=timeout_s) as c:
        t0 = time.perf_counter()
        try:
            ok = call(c, k).status_code < 400
        except httpx.HTTPError:
            ok = False
        return round((time.perf_counter() - t0) * 1000.0, 2) if ok else None


def measure(
    base: str,
    ids: dict[str, Any],
    requests: int,
    timeout_s: float,
    endpoints: tuple[str, ...] = ENDPOINTS,
) -> dict[str, Any]:
    """Each endpoint ``requests`` times at concurrency 1, then 8."""
    with httpx.Client(base_url=base, timeout=timeout_s) as first:
        token = first.get("/api/v1/session").json()["csrf_token"]
        login = first.post(
            "/api/v1/login",
            json={"username": ids["reviewer"], "password": PASSWORD},
            headers={CSRF_HEADER: token},
        )
        login.raise_for_status()
        cookies = first.cookies
        headers = {CSRF_HEADER: login.json()["csrf_token"]}
    calls = _requests(ids)
    before = _before(ids)
    out: dict[str, Any] = {}
    counter = iter(range(10**9))
    lock = threading.Lock()
    for name in endpoints:
        first = _first(base, cookies, headers, timeout_s, calls[name], next(counter))
        out[name] = {"first_ms": first}
        print(f"  {name} first request: {out[name]['first_ms']} ms", flush=True)
        for level in (1, 8):
            clients = [
                httpx.Client(base_url=base, cookies=cookies, headers=headers, timeout=timeout_s)
                for _ in range(level)
            ]

            errors: list[str] = []

            def one(
                i: int,
                name: str = name,
                clients: list[httpx.Client] = clients,
                errors: list[str] = errors,
            ) -> float:
                with lock:
                    k = next(counter)
                if name in before:
                    with contextlib.suppress(httpx.HTTPError):
                        before[name](clients[i % len(clients)], k)
                t0 = time.perf_counter()
                try:
                    response = calls[name](clients[i % len(clients)], k)
                except httpx.HTTPError as exc:  # a timeout: timed and counted, not fatal
                    errors.append(f"{name}: {type(exc).__name__}: {exc}")
                    return time.perf_counter() - t0
                elapsed = time.perf_counter() - t0
                if response.status_code >= 400:
                    errors.append(f"{name}: HTTP {response.status_code}: {response.text[:120]}")
                return elapsed

            with ThreadPoolExecutor(level) as pool:
                seconds = list(pool.map(one, range(requests)))
            for client in clients:
                client.close()
            out[name][f"c{level}"] = {**_percentiles(seconds), "errors": len(errors)}
            if errors:
                print(f"  {name} c{level}: {len(errors)} failed, first: {errors[0]}", flush=True)
            print(f"  {name} c{level}: {out[name][f'c{level}']}", flush=True)
    return out


@contextlib.contextmanager
def database_url(kind: str, folder: Path) -> Iterator[str]:
    if kind == "sqlite":
        yield f"sqlite:///{folder / 'bench.sqlite3'}"
        return
    sys.path.insert(0, str(ROOT))
    from tests.pg_server import create_database, find_server_binaries, postgres_server

    bin_dir = find_server_binaries()
    if bin_dir is None:
        raise RuntimeError("no PostgreSQL server binaries (initdb) found")
    with postgres_server(bin_dir) as admin_url:
        yield create_database(admin_url)


def run(
    kind: str,
    poses: int,
    requests: int,
    timeout_s: float,
    endpoints: tuple[str, ...] = ENDPOINTS,
    *,
    server_workers: int = 1,
) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix=f"kvres-bench-app-{kind}-") as tmp:
        folder = Path(tmp)
        with database_url(kind, folder) as url:
            t0 = time.perf_counter()
            ids = build_database(url, poses)
            print(f"{kind}: built {poses} poses in {time.perf_counter() - t0:.1f} s", flush=True)
            with (
                server(url, folder / "data", server_workers) as (base, process),
                PeakRss(process) as rss,
            ):
                endpoints = measure(base, ids, requests, timeout_s, endpoints)
            return {"rss_mb": round(rss.peak_mb, 1), "endpoints": endpoints}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=100_000)
    parser.add_argument("--database", choices=("sqlite", "postgresql"), action="append")
    parser.add_argument("--requests", type=int, default=20, help="requests per endpoint and level")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per request")
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument(
        "--endpoint",
        choices=ENDPOINTS + AFTER_VERDICT,
        action="append",
        help="only these (default: the seven of the issue)",
    )
    parser.add_argument(
        "--server-workers", type=int, default=1, help="uvicorn web worker processes (1)"
    )
    args = parser.parse_args()
    names = tuple(args.endpoint or ENDPOINTS)
    kinds = args.database or ["sqlite", "postgresql"]
    page = review_page_size()
    print(f"queue: limit={page}, the review page's ({REVIEW_SCRIPT.name}); queue500: limit=500")
    if args.server_workers < 1:
        parser.error(f"--server-workers must be at least 1, got {args.server_workers!r}")
    result: dict[str, Any] = {
        "poses": args.poses,
        "server_workers": args.server_workers,
        "queue_limit": page,
        "databases": {},
    }
    for kind in kinds:
        result["databases"][kind] = run(
            kind, args.poses, args.requests, args.timeout, names, server_workers=args.server_workers
        )
    print(
        f"\n{args.poses} poses; {args.server_workers} server worker(s);"
        f" p50 / p95 / p99 ms; {args.requests} requests per cell;"
        f" queue limit={page} (the review page's), queue500 limit=500\n"
    )
    print("| database | endpoint | first request | c1 | c8 |")
    print("|---|---|---|---|---|")
    for kind, figures in result["databases"].items():
        for name in names:
            cell = figures["endpoints"][name]
            cells = [
                " / ".join(f"{cell[c][f'p{q}_ms']:.0f}" for q in (50, 95, 99)) for c in ("c1", "c8")
            ]
            first = "failed" if cell["first_ms"] is None else f"{cell['first_ms']:.0f}"
            print(f"| {kind} | {name} | {first} | {cells[0]} | {cells[1]} |")
        print(f"| {kind} | server peak RSS (all workers) | | {figures['rss_mb']:.0f} MB | |")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
