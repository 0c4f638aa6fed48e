"""The demo's seeded curation: verdicts of both demo reviewers, so that the scoring page's
agreement, the adjudication queue and the curated export show something real on first start.

Once the demo's detect jobs are done, :func:`seed_demo_verdicts` takes, for each demo dataset,
the detections of its first model set, most suspect first, and has both demo reviewers judge
the first ``shared`` of them: each gives what the detector's data say (``found`` when it found
and accepted the plate, ``not_found`` when it rejected it), except on a few detections chosen
with a fixed seed where the second reviewer disagrees (disputes for the lead) and one that both
call ``unsure``. The verdicts go through :func:`app.services.reviews.review_detection`, so they
are in the history like any other.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, session_scope
from app.models import Detection, Job, Review
from app.services.detections import QueueFilter, list_detections
from app.services.reviews import review_detection
from app.services.users import get_user_by_name

__all__ = ["DEMO_REVIEWERS", "SeededVerdicts", "seed_demo_verdicts"]

log = logging.getLogger("kvres")

DEMO_REVIEWERS = ("demo", "demo2")


@dataclass(frozen=True)
class SeededVerdicts:
    """What :func:`seed_demo_verdicts` did: shared detections, disputes and unsure ones."""

    shared: int
    disputed: int
    unsure: int


def _wait_for_jobs(
    settings: Settings, job_ids: Sequence[int], *, poll_s: float, timeout_s: float
) -> list[tuple[int, int]]:
    """Wait for the detect jobs; (dataset id, model set id) of those that succeeded."""
    engine = make_engine(settings.resolved_database_url)
    deadline = time.monotonic() + timeout_s
    try:
        sessions = make_session_factory(engine)
        while True:
            with session_scope(sessions) as session:
                jobs = list(session.scalars(select(Job).where(Job.id.in_(list(job_ids)))))
                done = all(j.status in ("succeeded", "failed", "cancelled") for j in jobs)
                if done or time.monotonic() > deadline:
                    return [
                        (int(j.params["dataset_id"]), int(j.params["model_set_id"]))
                        for j in jobs
                        if j.status == "succeeded"
                    ]
            time.sleep(poll_s)
    finally:
        engine.dispose()


def _truthful(detection: Detection) -> str:
    if detection.ok and detection.auto_verdict == "accepted":
        return "found"
    return "not_found" if detection.auto_verdict == "rejected" else "unsure"


def _seed_dataset(
    session: Session,
    dataset_id: int,
    model_set_id: int,
    *,
    shared: int,
    disputes: int,
    rng: np.random.Generator,
) -> SeededVerdicts:
    first, second = (get_user_by_name(session=session, username=n) for n in DEMO_REVIEWERS)
    if first is None or second is None:
        return SeededVerdicts(0, 0, 0)
    filters = QueueFilter(dataset_id=dataset_id, model_set_id=model_set_id)
    chosen = list_detections(session=session, filters=filters, limit=shared)
    ids = [d.id for d in chosen]
    if session.scalar(select(Review.id).where(Review.detection_id.in_(ids or [-1]))) is not None:
        return SeededVerdicts(0, 0, 0)  # seeded before
    picks = rng.permutation(len(chosen))
    flipped = set(picks[:disputes].tolist())
    unsure = set(picks[disputes : disputes + 1].tolist())
    n_disputed = 0
    for k, detection in enumerate(chosen):
        verdict = "unsure" if k in unsure else _truthful(detection)
        other = verdict
        if k in flipped:
            other = "not_found" if verdict == "found" else "found"
            n_disputed += verdict != "unsure"
        review_detection(session=session, detection=detection, user=first, verdict=verdict)
        comment = "the rings do not line up" if other != verdict else ""
        review_detection(
            session=session, detection=detection, user=second, verdict=other, comment=comment
        )
    return SeededVerdicts(len(chosen), n_disputed, len(unsure))


def seed_demo_verdicts(
    settings: Settings,
    detect_job_ids: Sequence[int],
    *,
    shared: int = 8,
    disputes: int = 3,
    seed: int = 2004,
    poll_s: float = 0.5,
    timeout_s: float = 3600.0,
) -> SeededVerdicts:
    """Wait for the demo's detect jobs, then seed both reviewers' verdicts (module docstring)."""
    pairs = _wait_for_jobs(settings, detect_job_ids, poll_s=poll_s, timeout_s=timeout_s)
    first_set: dict[int, int] = {}
    for dataset_id, model_set_id in sorted(pairs):
        first_set.setdefault(dataset_id, model_set_id)
    engine = make_engine(settings.resolved_database_url)
    rng = np.random.default_rng(seed)
    total = SeededVerdicts(0, 0, 0)
    try:
        sessions = make_session_factory(engine)
        with session_scope(sessions) as session:
            for dataset_id, model_set_id in first_set.items():
                done = _seed_dataset(
                    session, dataset_id, model_set_id, shared=shared, disputes=disputes, rng=rng
                )
                total = SeededVerdicts(
                    total.shared + done.shared,
                    total.disputed + done.disputed,
                    total.unsure + done.unsure,
                )
    finally:
        engine.dispose()
    log.info(
        "demo: %d detections judged by both reviewers, %d disputed, %d unsure",
        total.shared,
        total.disputed,
        total.unsure,
    )
    return total
