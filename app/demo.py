"""``kvres demo``: the review web app with a simulated mission for each rover.

The story of the seed paper, told by the demo's data: each rover's mission spans sols 0-900,
at half resolution before sol 160, with the right hazcam shifted after landing (which the
``atlo`` models do not know) and a shoulder joint that slips late in the mission
(:data:`DEMO_EFFECTS`), so that some residuals exceed the 10 mm spec, and glints and shadows
that fool the detector now and then (false positives worth triaging). Two refits follow:
``hips`` from the training sol's accepted detections only, ``hips2`` from every sol below 600.
The trend and compare pages then show ATLO worst, HIPS better and HIPS2 best on the sols
neither was fitted on; the diagnosis of ``atlo`` names the camera shift and (on mera) the
joint's slip.

When the data folder holds no dataset, :func:`seed_demo` adds the demo accounts and queues a
``simulate`` job (both missions rendered in the job runner's pool, progress on the dashboard);
:func:`follow_up` then queues, as each step finishes, the ingest, detect, refit and diagnose
jobs. A later start finds the demo's simulate job and :func:`follow_up` finishes whatever is
missing (a restart at any step); once everything is done it queues nothing.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, session_scope, upgrade_database
from app.core.errors import AppError
from app.demo_curation import seed_demo_verdicts
from app.jobs.kinds import JOB_KINDS
from app.models import CameraModelSet, Dataset, Job
from app.services.jobs import create_job
from app.services.refit import start_refit
from app.services.users import create_user, get_user_by_name

__all__ = [
    "DEMO_ACCOUNTS",
    "DEMO_EFFECTS",
    "DEMO_NUISANCES",
    "DEMO_POSES",
    "DEMO_REFITS",
    "DEMO_RIGS",
    "DemoJobs",
    "DemoSeed",
    "follow_up",
    "seed_demo",
    "start_follow_up",
]

log = logging.getLogger("kvres")

DEMO_RIGS: tuple[str, ...] = ("mera", "merb")
DEMO_POSES = 210
"""Poses per rover: about a fifth on the training sol, the rest spread over sols 0-900."""
DEMO_NUISANCES: dict[str, float] = {"specular": 0.4, "shadow": 0.3, "occlusion": 0.4}
"""Per-pose rates of the nuisances that fool the detector (a glint, a shadow edge or the arm
near the predicted plate), above the other nuisances' 1.5 times their default rates: enough
false accepted detections per model set for the review queue to have some worth triaging."""
DEMO_REFITS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("hips", {"data_sets": ["training"]}),
    ("hips2", {"sol_max": 599}),
)
"""(name, data window) of the refits of ``atlo`` the demo queues once ``atlo`` is detected."""
DEMO_EFFECTS: dict[str, tuple[str, ...]] = {
    "mera": ("joint_offset:joint=2,offset_rad=0.025,onset_sol=620",),
    "merb": ("joint_offset:joint=1,offset_rad=0.022,onset_sol=700",),
}
"""Hidden effects besides the landing shift, per rover: a shoulder encoder that slips late in
the mission, after both refits' data (so no camera refit absorbs it). Its poses exceed the
10 mm spec with every model set, and the diagnosis of ``atlo`` names mera's with its onset
(merb's only once its review queue is worked: docs/demo.md)."""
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
    """What :func:`seed_demo` did: the mission folders and the simulate job it queued."""

    folders: tuple[Path, ...]
    simulate_job_id: int


@dataclass
class DemoJobs:
    """The jobs :func:`follow_up` waited for or queued, by kind (ids in order)."""

    ingest: list[int] = field(default_factory=list)
    detect: list[int] = field(default_factory=list)
    refit: list[int] = field(default_factory=list)
    diagnose: list[int] = field(default_factory=list)


def _demo_simulate_job(session: Session) -> Job | None:
    """The latest simulate job :func:`seed_demo` queued (also one of an older data folder, told
    by its ``<rig>-demo-seed<N>`` folders), unless it failed or was cancelled."""
    for job in session.scalars(select(Job).where(Job.kind == "simulate").order_by(Job.id.desc())):
        folders = [str(m.get("folder", "")) for m in job.params.get("missions", [])]
        is_demo = job.params.get("demo") or (
            folders and all("-demo-seed" in Path(f).name for f in folders)
        )
        if is_demo:
            return None if job.status in ("failed", "cancelled") else job
    return None


def _add_accounts(sessions: sessionmaker[Session]) -> None:
    with session_scope(sessions) as session:
        for username, password, role in DEMO_ACCOUNTS:
            if get_user_by_name(session=session, username=username) is None:
                create_user(session=session, username=username, password=password, role=role)


def seed_demo(
    settings: Settings,
    *,
    n_poses: int = DEMO_POSES,
    seed: int = 2004,
    rigs: Sequence[str] = DEMO_RIGS,
    nuisance_scale: float = 1.5,
    nuisance_rates: dict[str, float] | None = None,
) -> DemoSeed | None:
    """Queue the simulation of an empty data folder's missions, or find the one queued before.

    Returns the demo's simulate job (new, or of an earlier start: :func:`follow_up` then
    finishes whatever that start left undone); None when the folder holds datasets that no
    demo simulated. The demo accounts are added in either case (when missing). The nuisances
    are at ``nuisance_scale`` times their default rates but for ``nuisance_rates``
    (default :data:`DEMO_NUISANCES`).
    """
    url = settings.resolved_database_url
    upgrade_database(url)
    engine = make_engine(url)
    try:
        sessions = make_session_factory(engine)
        _add_accounts(sessions)
        with session_scope(sessions) as session:
            earlier = _demo_simulate_job(session)
            if earlier is not None:
                folders = tuple(Path(m["folder"]) for m in earlier.params["missions"])
                return DemoSeed(folders, earlier.id)
            if session.scalar(select(func.count(Dataset.id))):
                return None
        root = (settings.data_dir / "datasets").resolve()
        folders = tuple(root / f"{rig}-demo-seed{seed + i}" for i, rig in enumerate(rigs))
        missions = [
            {
                "rig": rig,
                "folder": str(folder),
                "n_poses": n_poses,
                "seed": seed + i,
                "effects": list(DEMO_EFFECTS.get(rig, ())),
            }
            for i, (rig, folder) in enumerate(zip(rigs, folders, strict=True))
        ]
        with session_scope(sessions) as session:
            admin = get_user_by_name(session=session, username=DEMO_ACCOUNTS[1][0])
            job = create_job(
                session=session,
                kind="simulate",
                params={
                    "missions": missions,
                    "nuisance_scale": nuisance_scale,
                    "nuisance_rates": dict(
                        DEMO_NUISANCES if nuisance_rates is None else nuisance_rates
                    ),
                    "demo": True,
                },
                user=admin,
                kinds=list(JOB_KINDS),
            )
            session.flush()
            job_id = job.id
        log.info("queued the simulation of %d poses for each of %s", n_poses, ", ".join(rigs))
        return DemoSeed(folders, job_id)
    finally:
        engine.dispose()


class _Waiter:
    """Polls the job table until the given jobs end (or the deadline passes)."""

    def __init__(self, sessions: sessionmaker[Session], poll_s: float, timeout_s: float) -> None:
        self.sessions = sessions
        self.poll_s = poll_s
        self.deadline = time.monotonic() + timeout_s

    def wait(self, ids: Sequence[int]) -> dict[int, dict[str, Any]]:
        """The result of each job that succeeded, in the order of ``ids`` (however the database
        returns them); failures are logged and left out."""
        pending, results = set(ids), {}
        while pending and time.monotonic() < self.deadline:
            with session_scope(self.sessions) as session:
                for job in session.scalars(select(Job).where(Job.id.in_(pending))):
                    if job.status in ("failed", "cancelled"):
                        log.warning("demo: %s job %d %s", job.kind, job.id, job.status)
                        pending.discard(job.id)
                    elif job.status == "succeeded":
                        results[job.id] = dict(job.result or {})
                        pending.discard(job.id)
            if pending:
                time.sleep(self.poll_s)
        return {job_id: results[job_id] for job_id in ids if job_id in results}


def _earlier_job(session: Session, kind: str, **params: Any) -> Job | None:
    """A job of ``kind`` with these params queued before (by an earlier start), unless it
    failed or was cancelled: a restarted demo waits for it instead of queueing it again."""
    for job in session.scalars(select(Job).where(Job.kind == kind).order_by(Job.id)):
        same = all(job.params.get(k) == v for k, v in params.items())
        if same and job.status not in ("failed", "cancelled"):
            return job
    return None


def _ensure_job(session: Session, kind: str, params: dict[str, Any], user: Any = None) -> int:
    earlier = _earlier_job(session, kind, **params)
    if earlier is not None:
        return earlier.id
    job = create_job(session=session, kind=kind, params=params, user=user, kinds=list(JOB_KINDS))
    session.flush()
    return job.id


def _queue_detects(
    sessions: sessionmaker[Session], ingested: Sequence[dict[str, Any]]
) -> list[int]:
    ids: list[int] = []
    with session_scope(sessions) as session:
        for result in ingested:
            for model_set in result.get("model_sets", []):
                params = {"dataset_id": result["dataset_id"], "model_set_id": model_set["id"]}
                ids.append(_ensure_job(session, "detect", params))
    return ids


def _queue_diagnoses(
    sessions: sessionmaker[Session], ingested: Sequence[dict[str, Any]]
) -> list[int]:
    """A diagnosis of each dataset with ``atlo``: it names what the ``atlo`` models miss."""
    ids: list[int] = []
    with session_scope(sessions) as session:
        admin = get_user_by_name(session=session, username=DEMO_ACCOUNTS[1][0])
        for result in ingested:
            atlo = next((m for m in result.get("model_sets", []) if m["name"] == "atlo"), None)
            if atlo is not None:
                params = {"dataset_id": result["dataset_id"], "model_set_id": atlo["id"]}
                ids.append(_ensure_job(session, "diagnose", params, admin))
    return ids


def _queue_refits(
    sessions: sessionmaker[Session], ingested: Sequence[dict[str, Any]], subset: str
) -> list[int]:
    ids: list[int] = []
    with session_scope(sessions) as session:
        admin = get_user_by_name(session=session, username=DEMO_ACCOUNTS[1][0])
        if admin is None:
            return ids
        for result in ingested:
            dataset = session.get(Dataset, result["dataset_id"])
            atlo = next((m for m in result.get("model_sets", []) if m["name"] == "atlo"), None)
            model_set = None if atlo is None else session.get(CameraModelSet, atlo["id"])
            if dataset is None or model_set is None:
                continue
            for name, window in DEMO_REFITS:
                earlier = _earlier_job(
                    session, "refit", dataset_id=dataset.id, model_set_id=model_set.id, name=name
                )
                if earlier is not None:
                    ids.append(earlier.id)
                    continue
                params: dict[str, Any] = {"subset": subset, "name": name, **window}
                try:
                    job = start_refit(
                        session=session,
                        user=admin,
                        dataset=dataset,
                        model_set=model_set,
                        params=params,
                        kinds=list(JOB_KINDS),
                    )
                except AppError as exc:
                    log.warning("demo: no %s refit of %s: %s", name, dataset.name, exc.detail)
                    continue
                session.flush()
                ids.append(job.id)
    return ids


def follow_up(
    settings: Settings,
    simulate_job_id: int,
    *,
    subset: str = "pose+intrinsics",
    poll_s: float = 0.5,
    timeout_s: float = 3600.0,
) -> DemoJobs:
    """Wait for each step of the demo and queue the next: ingest, detect, the demo reviewers'
    verdicts (:func:`app.demo_curation.seed_demo_verdicts`), the refits, the diagnosis with
    ``atlo``.

    Every step can be resumed: a job an earlier start queued (and the runner resumed) is waited
    for, not queued again, and verdicts are seeded once, so a restart at any point finishes
    what is missing. A refit's own detect job is queued by the refit
    (:func:`app.services.refit.store_refit`); its id is in ``detect`` too.
    """
    engine = make_engine(settings.resolved_database_url)
    jobs = DemoJobs()
    try:
        sessions = make_session_factory(engine)
        waiter = _Waiter(sessions, poll_s, timeout_s)
        simulated = waiter.wait([simulate_job_id]).get(simulate_job_id, {})
        jobs.ingest = [int(i) for i in simulated.get("ingest_jobs", {}).values()]
        ingested = list(waiter.wait(jobs.ingest).values())
        jobs.detect = _queue_detects(sessions, ingested)
        waiter.wait(jobs.detect)
        seed_demo_verdicts(settings, jobs.detect, poll_s=poll_s, timeout_s=timeout_s)
        jobs.refit = _queue_refits(sessions, ingested, subset)
        jobs.diagnose = _queue_diagnoses(sessions, ingested)
        refitted = waiter.wait(jobs.refit)
        jobs.detect += [int(r["detect_job_id"]) for r in refitted.values() if "detect_job_id" in r]
        waiter.wait(jobs.detect + jobs.diagnose)
    finally:
        engine.dispose()
    return jobs


def start_follow_up(settings: Settings, seed: DemoSeed) -> threading.Thread:
    """Run :func:`follow_up` in a daemon thread (the server runs meanwhile)."""
    thread = threading.Thread(
        target=follow_up,
        args=(settings, seed.simulate_job_id),
        name="kvres-demo-seed",
        daemon=True,
    )
    thread.start()
    return thread
