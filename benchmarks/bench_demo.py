"""How long the demo's first start takes, by step, and what that predicts for the default size.

    .venv/bin/python benchmarks/bench_demo.py [--poses 20] [--rigs mera merb] [--workers 2]

Seeds a fresh data folder as ``kvres demo`` does (a simulate job, then ingest, detect, refit
hips and hips2, each refit detected), with the app's own job runner and process pool, and
prints one table: per job kind the jobs, their wall seconds (started to finished, summed) and
the seconds per pose; then the whole chain, and the same per-pose rates scaled to
``--scale-to`` poses per rover (the demo's default). The baseline of the ratio column is the
simulate step of the same run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, session_scope
from app.demo import DEMO_POSES, follow_up, seed_demo
from app.main import create_app
from app.models import Job


def _settings(root: Path, workers: int) -> Settings:
    return Settings(
        secret_key="benchmark-secret-key-of-32-characters-or-more",
        environment="test",
        data_dir=root / "data",
        workers=workers,
        job_poll_interval_s=0.05,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=20, help="poses per rover (20)")
    parser.add_argument("--rigs", nargs="+", default=["mera", "merb"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scale-to", type=int, default=DEMO_POSES)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        settings = _settings(Path(tmp), args.workers)
        started = time.perf_counter()
        seeded = seed_demo(settings, n_poses=args.poses, rigs=tuple(args.rigs))
        assert seeded is not None
        with TestClient(create_app(settings)):
            follow_up(settings, seeded.simulate_job_id, poll_s=0.1)
            while True:  # the refits' detect jobs
                engine = make_engine(settings.resolved_database_url)
                with session_scope(make_session_factory(engine)) as session:
                    jobs = list(session.scalars(select(Job)))
                    rows = [(j.kind, j.status, j.started_at, j.finished_at) for j in jobs]
                engine.dispose()
                if all(status in ("succeeded", "failed", "cancelled") for _, status, _, _ in rows):
                    break
                time.sleep(0.2)
        total = time.perf_counter() - started
    seconds: dict[str, float] = defaultdict(float)
    counts: dict[str, int] = defaultdict(int)
    for kind, status, start, end in rows:
        counts[f"{kind} ({status})"] += 1
        if start is not None and end is not None:
            seconds[kind] += (end - start).total_seconds()
    poses = args.poses * len(args.rigs)
    base = seconds.get("simulate", 0.0) or 1.0
    print(f"demo chain: {len(args.rigs)} rovers x {args.poses} poses, {args.workers} workers")
    print(f"{'step':<12}{'jobs':>28}{'wall s':>10}{'s/pose':>10}{'vs simulate':>13}")
    for kind in ("simulate", "ingest", "detect", "refit"):
        jobs = ", ".join(f"{n} {k.split(' ')[1]}" for k, n in counts.items() if k.startswith(kind))
        s = seconds.get(kind, 0.0)
        print(f"{kind:<12}{jobs:>28}{s:>10.1f}{s / poses:>10.3f}{s / base:>13.2f}")
    scaled = total / poses * args.scale_to * len(args.rigs)
    print(f"{'whole chain':<12}{'':>28}{total:>10.1f}{total / poses:>10.3f}")
    print(f"at {args.scale_to} poses per rover: about {scaled:.0f} s (linear in the poses)")


if __name__ == "__main__":
    main()
