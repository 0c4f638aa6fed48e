"""How long the demo's first start takes, by step, and what that predicts for the default size.

    .venv/bin/python benchmarks/bench_demo.py [--poses 20] [--rigs mera merb] [--workers 2]

Seeds a fresh data folder as ``kvres demo`` does (a simulate job, then ingest, detect, refit
hips and hips2, each refit detected), with the app's own job runner and process pool, and
prints one table: per job kind the jobs, their wall seconds (started to finished, summed), the
CPU seconds (user + system) of this process and its pool workers while a job of that kind ran,
and the CPU seconds per pose; then the whole chain, and its CPU seconds divided by the cores
(``--workers``): what the chain takes on an idle machine, a fair measure on a shared one, where
wall times grow with the others' load. The baseline of the ratio column is the simulate step of
the same run. The estimate at ``--scale-to`` poses per rover (the demo's default) scales each
step's CPU seconds linearly in the poses; the background renders of the simulation (a few
terrains per mission) do not grow with them, so it is a little pessimistic. Linux only (it
reads ``/proc``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, session_scope
from app.demo import DEMO_POSES, follow_up, seed_demo
from app.main import create_app
from app.models import Job

JOB_ORDER = ("simulate", "ingest", "detect", "refit", "diagnose")


def _settings(root: Path, workers: int) -> Settings:
    return Settings(
        secret_key="benchmark-secret-key-of-32-characters-or-more",
        environment="test",
        data_dir=root / "data",
        workers=workers,
        job_poll_interval_s=0.05,
    )


_TICK = os.sysconf("SC_CLK_TCK")


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (the job pool's workers)."""
    out = [pid]
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                for child in f.read().split():
                    out += _tree(int(child))
    except OSError:
        pass
    return out


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of one process (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _TICK


class CpuByKind:
    """Samples the CPU seconds of this process and its workers, and books each interval's to
    the kinds of the jobs running then ("+"-joined; "none" between jobs)."""

    def __init__(self, settings: Settings, period_s: float = 0.25) -> None:
        self.settings = settings
        self.period_s = period_s
        self.seconds: dict[str, float] = defaultdict(float)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> CpuByKind:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _running(self, sessions: Any) -> str:
        with session_scope(sessions) as session:
            kinds = sorted(set(session.scalars(select(Job.kind).where(Job.status == "running"))))
        return "+".join(kinds) or "none"

    def _run(self) -> None:
        engine = make_engine(self.settings.resolved_database_url)
        sessions = make_session_factory(engine)
        seen: dict[int, float] = {}
        try:
            while not self._stop.is_set():
                kind = self._running(sessions)
                now = {pid: _cpu_s(pid) for pid in _tree(os.getpid())}
                # a process that ended since the last sample takes its last interval with it
                self.seconds[kind] += sum(v - seen.get(pid, 0.0) for pid, v in now.items())
                seen.update(now)
                self._stop.wait(self.period_s)
        finally:
            engine.dispose()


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
        with TestClient(create_app(settings)), CpuByKind(settings) as cpu:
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
    base_cpu = cpu.seconds.get("simulate", 0.0) or 1.0
    total_cpu = sum(cpu.seconds.values())
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"demo chain: {len(args.rigs)} rovers x {args.poses} poses, {args.workers} workers")
    print(f"load average at the end (1, 5, 15 min): {load}")
    head = f"{'step':<12}{'jobs':>28}{'wall s':>9}{'CPU s':>9}{'CPU s/pose':>12}{'vs simulate':>13}"
    print(head)
    for kind in ("simulate", "ingest", "detect", "refit", "diagnose"):
        jobs = ", ".join(f"{n} {k.split(' ')[1]}" for k, n in counts.items() if k.startswith(kind))
        s, c = seconds.get(kind, 0.0), cpu.seconds.get(kind, 0.0)
        print(f"{kind:<12}{jobs:>28}{s:>9.1f}{c:>9.1f}{c / poses:>12.3f}{c / base_cpu:>13.2f}")
    other = sum(v for k, v in cpu.seconds.items() if k not in JOB_ORDER)
    print(f"{'other':<12}{'(between jobs, overlaps)':>28}{'':>9}{other:>9.1f}")
    idle = total_cpu / args.workers
    print(f"{'whole chain':<12}{'':>28}{total:>9.1f}{total_cpu:>9.1f}{total_cpu / poses:>12.3f}")
    print(f"CPU s / {args.workers} cores: {idle:.0f} s on an idle machine (wall {total:.0f} s)")
    scaled = total_cpu / poses * args.scale_to * len(args.rigs) / args.workers
    print(f"at {args.scale_to} poses per rover: about {scaled:.0f} s on an idle machine")


if __name__ == "__main__":
    main()
