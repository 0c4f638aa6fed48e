"""``kvres demo``: the review web app with a simulated demo mission for both rovers.

When the data folder holds no dataset yet, :func:`seed_demo` renders a small simulated mission
for MER-A and MER-B (:func:`kvres_core.sim.simulate`, both at once in a process pool) into
``DATA_DIR/datasets/``, adds the demo accounts, and queues an ingest job per mission; once the
server's job runner has ingested a mission, :func:`queue_detections` queues its detect job for
each of its model sets. The dashboard shows those jobs' progress; the queue fills as they run.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, session_scope, upgrade_database
from app.demo_curation import seed_demo_verdicts
from app.jobs.kinds import JOB_KINDS
from app.models import Dataset, Job
from app.services.jobs import create_job
from app.services.users import create_user, get_user_by_name

__all__ = [
    "DEMO_ACCOUNTS",
    "DEMO_RIGS",
    "DemoSeed",
    "queue_detections",
    "seed_demo",
    "simulate_mission",
    "start_follow_up",
]

log = logging.getLogger("kvres")

DEMO_RIGS: tuple[str, ...] = ("mera", "merb")
DEMO_ACCOUNTS: tuple[tuple[str, str, str], ...] = (
    ("demo", "kvres-demo", "reviewer"),
    ("admin", "kvres-admin", "admin"),
    ("demo2", "kvres-demo2", "reviewer"),
    ("lead", "kvres-lead", "lead"),
)
"""(username, password, role) of the accounts the demo creates: two reviewers, so that the
scoring page's agreement section can be tried by reviewing as both, and a lead, who settles
their disagreements on the adjudication page."""


@dataclass(frozen=True)
class DemoSeed:
    """What :func:`seed_demo` did: the mission folders and the ingest jobs it queued."""

    folders: tuple[Path, ...]
    ingest_job_ids: tuple[int, ...]


def simulate_mission(rig: str, out_dir: str, n_poses: int, seed: int) -> str:
    """Work function (a pool process): render one rover's mission; returns its folder."""
    from kvres_core.sim import simulate

    return str(simulate("mission", seed=seed, out_dir=out_dir, n_poses=n_poses, rig=rig).path)


def _has_datasets(sessions: sessionmaker[Session]) -> bool:
    with session_scope(sessions) as session:
        return bool(session.scalar(select(func.count(Dataset.id))))


def _add_accounts(sessions: sessionmaker[Session]) -> None:
    with session_scope(sessions) as session:
        for username, password, role in DEMO_ACCOUNTS:
            if get_user_by_name(session=session, username=username) is None:
                create_user(session=session, username=username, password=password, role=role)


def seed_demo(
    settings: Settings,
    *,
    n_poses: int = 24,
    seed: int = 2004,
    rigs: Sequence[str] = DEMO_RIGS,
    workers: int = 2,
) -> DemoSeed | None:
    """Seed an empty data folder (module docstring); None when it already has datasets.

    The demo accounts are added in either case (when missing).
    """
    url = settings.resolved_database_url
    upgrade_database(url)
    engine = make_engine(url)
    try:
        sessions = make_session_factory(engine)
        _add_accounts(sessions)
        if _has_datasets(sessions):
            return None
        root = (settings.data_dir / "datasets").resolve()
        folders = [root / f"{rig}-demo-seed{seed + i}" for i, rig in enumerate(rigs)]
        started = time.perf_counter()
        log.info("simulating the demo mission: %d poses for each of %s", n_poses, ", ".join(rigs))
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(workers, len(rigs)), mp_context=context) as pool:
            done = list(
                pool.map(
                    simulate_mission,
                    rigs,
                    [str(f) for f in folders],
                    [n_poses] * len(rigs),
                    [seed + i for i in range(len(rigs))],
                )
            )
        log.info("simulated %d missions in %.0f s", len(done), time.perf_counter() - started)
        with session_scope(sessions) as session:
            admin = get_user_by_name(session=session, username=DEMO_ACCOUNTS[1][0])
            jobs = [
                create_job(
                    session=session,
                    kind="ingest",
                    params={"path": path, "name": Path(path).name},
                    user=admin,
                    kinds=list(JOB_KINDS),
                )
                for path in done
            ]
            session.flush()
            ids = tuple(j.id for j in jobs)
        return DemoSeed(tuple(Path(p) for p in done), ids)
    finally:
        engine.dispose()


def queue_detections(
    settings: Settings,
    ingest_job_ids: Sequence[int],
    *,
    poll_s: float = 0.5,
    timeout_s: float = 3600.0,
) -> list[int]:
    """Wait for the ingest jobs, then queue a detect job per ingested dataset and model set."""
    engine = make_engine(settings.resolved_database_url)
    queued: list[int] = []
    pending = set(ingest_job_ids)
    deadline = time.monotonic() + timeout_s
    try:
        sessions = make_session_factory(engine)
        while pending and time.monotonic() < deadline:
            with session_scope(sessions) as session:
                for job in session.scalars(select(Job).where(Job.id.in_(pending))):
                    if job.status in ("failed", "cancelled"):
                        log.warning("demo: ingest job %d %s", job.id, job.status)
                        pending.discard(job.id)
                    elif job.status == "succeeded" and job.result:
                        pending.discard(job.id)
                        for model_set in job.result.get("model_sets", []):
                            detect = create_job(
                                session=session,
                                kind="detect",
                                params={
                                    "dataset_id": job.result["dataset_id"],
                                    "model_set_id": model_set["id"],
                                },
                                user=None,
                                kinds=list(JOB_KINDS),
                            )
                            session.flush()
                            queued.append(detect.id)
            if pending:
                time.sleep(poll_s)
    finally:
        engine.dispose()
    return queued


def _queue_and_seed_verdicts(settings: Settings, ingest_job_ids: Sequence[int]) -> None:
    seed_demo_verdicts(settings, queue_detections(settings, ingest_job_ids))


def start_follow_up(settings: Settings, seed: DemoSeed) -> threading.Thread:
    """Run :func:`queue_detections`, then the demo reviewers' verdicts
    (:func:`app.demo_curation.seed_demo_verdicts`), in a daemon thread (the server runs
    meanwhile)."""
    thread = threading.Thread(
        target=_queue_and_seed_verdicts,
        args=(settings, seed.ingest_job_ids),
        name="kvres-demo-seed",
        daemon=True,
    )
    thread.start()
    return thread
