"""What a job kind is: plan the items, work on one item, store its result, sum up."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.jobs.cluster import PathMap
from app.models import Job

__all__ = ["JobContext", "JobKind", "Plan", "StoreOutcome"]


@dataclass(frozen=True)
class JobContext:
    """What plan/store functions may use besides the session: the data folder and options.

    ``worker_paths`` maps the server's paths to the workers' (a plan puts the workers' paths
    in the items it makes).
    """

    data_dir: Path
    pipeline: str
    max_image_pixels: int = 40_000_000
    worker_paths: PathMap = field(default_factory=PathMap)


@dataclass(frozen=True)
class Plan:
    """The items still to do, how many the job has in all, and how many are already done."""

    items: Sequence[Any]
    total: int
    done: int = 0
    log: Sequence[str] = ()


@dataclass(frozen=True)
class StoreOutcome:
    """What storing one item's result gave: log lines, and whether the item failed."""

    log: Sequence[str] = ()
    failed: bool = False


@dataclass(frozen=True)
class JobKind:
    """One kind of job.

    Attributes
    ----------
    name : str
    plan : callable (session, job, context) -> Plan
        Runs in the runner. Must leave out the items whose results are already stored.
    work : callable (item) -> result
        Runs in the executor: a module-level function of plain, picklable data; it must not
        touch the database.
    store : callable (session, job, item, result, context) -> StoreOutcome
        Runs in the runner, in the transaction that also counts the item as done; must be
        idempotent (unique constraints and upserts).
    finish : callable (session, job, context) -> dict
        The job's result JSON, once every item is done.
    describe : callable (item) -> str
        A short name of one item for the list of failures (``pose 0042``).
    """

    name: str
    plan: Callable[[Session, Job, JobContext], Plan]
    work: Callable[[Any], Any]
    store: Callable[[Session, Job, Any, Any, JobContext], StoreOutcome]
    finish: Callable[[Session, Job, JobContext], dict[str, Any]]
    describe: Callable[[Any], str] = lambda item: str(item)[:200]
