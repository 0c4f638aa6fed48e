"""The job runner: claims queued jobs and runs their items in a ``concurrent.futures.Executor``.

The runner is written against the ``Executor`` interface only (``submit`` and futures), so a
``ProcessPoolExecutor`` (the default) or a ``ThreadPoolExecutor`` (the tests) can run the
work. Results are stored by the runner, one transaction per item that also advances the
job's progress: a job interrupted at any moment has its stored items and a matching count.

Statuses: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``cancelled``. When the
runner stops (the server shuts down) a running job stays ``running``; the next runner puts it
back in the queue (:meth:`JobRunner.resume_interrupted`) and its plan skips the stored items.

Items that fail are listed (:class:`~app.models.JobFailure`, one row per item with the reason)
and counted in ``Job.failure_count``: a job where some items failed ``succeeded`` with that
count (and a summary in ``error``); one where every item failed ``failed``.

A worker process that dies (killed, out of memory) breaks a ``ProcessPoolExecutor``: every
future of that pool fails with ``BrokenProcessPool``. Given ``replace_executor``, the runner
then makes a new pool and submits the items that were in flight again, each at most
``max_item_attempts`` times in all.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, Executor, Future, wait
from dataclasses import dataclass
from typing import Any

from pydantic import JsonValue
from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import session_scope, upsert
from app.jobs.base import JobContext, JobKind
from app.jobs.results import check_job_result
from app.models import Job, JobFailure, JobLog, utcnow

__all__ = ["JobRunner", "RunnerState", "add_log"]

log = logging.getLogger(__name__)


def add_log(session: Session, job_id: int, message: str, level: str = "info") -> None:
    """Append one log line to a job."""
    session.add(JobLog(job_id=job_id, message=message, level=level))


@dataclass(frozen=True)
class RunnerState:
    """What ``/health`` says of the runner."""

    running: bool
    pool_ok: bool
    pool_restarts: int


@dataclass
class _InFlight:
    item: Any
    attempt: int
    generation: int


class JobRunner:
    """Runs queued jobs, one at a time, each item of a job in ``executor``.

    Parameters
    ----------
    session_factory : sessionmaker
    executor : concurrent.futures.Executor
        Not shut down by the runner: whoever made it owns it.
    kinds : mapping of str to JobKind
    context : JobContext
    poll_interval_s : float
        How often the queue and the cancel flag are looked at.
    max_in_flight : int
        Items submitted at once (enough to keep every worker busy).
    replace_executor : callable () -> Executor, optional
        Makes a new pool when the current one is broken; the runner then owns the pools it
        made and the caller shuts down :attr:`executor` (the current one) at the end.
    max_item_attempts : int
        Times an item is submitted when its worker keeps dying.
    """

    def __init__(
        self,
        *,
        session_factory: sessionmaker[Session],
        executor: Executor,
        kinds: Mapping[str, JobKind],
        context: JobContext,
        poll_interval_s: float = 0.5,
        max_in_flight: int = 4,
        replace_executor: Callable[[], Executor] | None = None,
        max_item_attempts: int = 3,
    ) -> None:
        if max_in_flight < 1:
            raise ValueError(f"max_in_flight must be at least 1, got {max_in_flight!r}")
        if max_item_attempts < 1:
            raise ValueError(f"max_item_attempts must be at least 1, got {max_item_attempts!r}")
        self._replace_executor = replace_executor
        self._max_item_attempts = max_item_attempts
        self._generation = 0
        self._pool_broken = False
        self._sessions = session_factory
        self._executor = executor
        self._kinds = dict(kinds)
        self._context = context
        self._poll_s = poll_interval_s
        self._max_in_flight = max_in_flight
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    # -- life cycle ----------------------------------------------------------------------

    def start(self) -> None:
        """Resume interrupted jobs, then run the queue in a background thread."""
        if self._thread is not None:
            raise RuntimeError("the job runner is already started")
        self.resume_interrupted()
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="kvres-jobs", daemon=True)
        self._thread.start()

    def stop(self, *, timeout_s: float = 30.0) -> None:
        """Stop after the item results already in; a running job stays ``running``."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def wake(self) -> None:
        """Look at the queue now (a job was just created)."""
        self._wake.set()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def executor(self) -> Executor:
        """The pool in use now (a replacement after a worker died)."""
        return self._executor

    def state(self) -> RunnerState:
        """Whether the loop runs, whether the pool works, how often it was replaced."""
        # ProcessPoolExecutor marks itself broken when a worker dies, even while idle.
        broken = self._pool_broken or bool(getattr(self._executor, "_broken", False))
        return RunnerState(running=self.running, pool_ok=not broken, pool_restarts=self._generation)

    def _renew_pool(self, generation: int) -> bool:
        """Replace the pool of ``generation`` (once); False when it cannot be replaced."""
        if generation != self._generation:
            return True  # already replaced
        if self._replace_executor is None:
            self._pool_broken = True
            return False
        old = self._executor
        self._executor = self._replace_executor()
        self._generation += 1
        self._pool_broken = False
        old.shutdown(wait=False, cancel_futures=True)
        log.warning("a worker of the job pool died; replaced the pool (%d)", self._generation)
        return True

    def resume_interrupted(self) -> list[int]:
        """Put back in the queue the jobs left ``running`` by a runner that stopped."""
        with session_scope(self._sessions) as session:
            ids = list(session.scalars(select(Job.id).where(Job.status == "running")))
            for job_id in ids:
                session.execute(
                    update(Job).where(Job.id == job_id).values(status="queued", updated_at=utcnow())
                )
                add_log(session, job_id, "the server stopped while this job ran; resuming")
        return ids

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                ran = self.run_next()
            except Exception:  # the runner must survive a bug in one job
                log.exception("job runner error")
                ran = None
            if ran is None:
                self._wake.wait(self._poll_s)
                self._wake.clear()

    # -- one job -------------------------------------------------------------------------

    def _claim(self) -> int | None:
        with session_scope(self._sessions) as session:
            job_id = session.scalar(
                select(Job.id).where(Job.status == "queued").order_by(Job.id).limit(1)
            )
            if job_id is None:
                return None
            claimed = session.execute(
                update(Job)
                .where(Job.id == job_id, Job.status == "queued")
                .values(
                    status="running",
                    attempts=Job.attempts + 1,
                    started_at=utcnow(),
                    updated_at=utcnow(),
                    error=None,
                )
            )
            return job_id if getattr(claimed, "rowcount", 0) == 1 else None

    def run_next(self) -> int | None:
        """Claim the oldest queued job and run it; its id, or None when the queue is empty."""
        job_id = self._claim()
        if job_id is None:
            return None
        try:
            self._run(job_id)
        except Exception as exc:
            log.exception("job %s failed", job_id)
            self._finish(job_id, status="failed", error=f"{type(exc).__name__}: {exc}")
        return job_id

    def _cancel_requested(self, job_id: int) -> bool:
        with self._sessions() as session:
            return bool(session.scalar(select(Job.cancel_requested).where(Job.id == job_id)))

    def _finish(
        self,
        job_id: int,
        *,
        status: str,
        error: str | None = None,
        result: dict[str, JsonValue] | None = None,
    ) -> None:
        with session_scope(self._sessions) as session:
            job = session.get_one(Job, job_id)
            job.status = status
            job.error = error
            if result is not None:
                job.result = result
            job.finished_at = job.updated_at = utcnow()
            add_log(
                session,
                job_id,
                f"{status}" + (f": {error}" if error else ""),
                "error" if status == "failed" else "info",
            )

    def _run(self, job_id: int) -> None:
        with session_scope(self._sessions) as session:
            job = session.get_one(Job, job_id)
            kind = self._kinds.get(job.kind)
            if kind is None:
                raise LookupError(f"no job kind {job.kind!r} in this runner")
            plan = kind.plan(session, job, self._context)
            # The plan redoes every item not stored, the failed ones too: list them anew.
            session.execute(delete(JobFailure).where(JobFailure.job_id == job_id))
            job.failure_count = 0
            job.progress_total = plan.total
            job.progress_done = plan.done
            job.updated_at = utcnow()
            for line in plan.log:
                add_log(session, job_id, line)
            add_log(
                session,
                job_id,
                f"attempt {job.attempts}: {len(plan.items)} of {plan.total} items to do",
            )

        items = iter(plan.items)
        in_flight: dict[Future[Any], _InFlight] = {}
        retry: list[tuple[Any, int]] = []
        failures: list[str] = []

        def submit(item: Any, attempt: int) -> None:
            try:
                future = self._executor.submit(kind.work, item)
            except BrokenExecutor:
                if not self._renew_pool(self._generation):
                    raise
                future = self._executor.submit(kind.work, item)
            in_flight[future] = _InFlight(item, attempt, self._generation)

        def submit_more() -> None:
            while len(in_flight) < self._max_in_flight:
                if retry:
                    submit(*retry.pop(0))
                    continue
                item = next(items, _END)
                if item is _END:
                    return
                submit(item, 1)

        submit_more()
        while in_flight:
            done, _ = wait(list(in_flight), timeout=self._poll_s, return_when=FIRST_COMPLETED)
            if self._stop.is_set():
                for future in in_flight:
                    future.cancel()
                return  # stays "running": the next runner resumes it
            if self._cancel_requested(job_id):
                for future in in_flight:
                    future.cancel()
                self._finish(job_id, status="cancelled")
                return
            for future in [f for f in in_flight if f in done]:  # in submission order
                entry = in_flight.pop(future)
                if self._worker_died(job_id, future, entry, retry):
                    continue
                self._store(job_id, kind, entry.item, future, failures)
            submit_more()

        with session_scope(self._sessions) as session:
            job = session.get_one(Job, job_id)
            result = check_job_result(kind.name, kind.finish(session, job, self._context))
        if failures:
            error = f"{len(failures)} of {plan.total} items failed; first: {failures[0]}"
            every = len(failures) >= len(plan.items)
            self._finish(
                job_id, status="failed" if every else "succeeded", error=error, result=result
            )
        else:
            self._finish(job_id, status="succeeded", result=result)

    def _worker_died(
        self, job_id: int, future: Future[Any], entry: _InFlight, retry: list[tuple[Any, int]]
    ) -> bool:
        """Whether the item's worker died; if so, renew the pool and queue the item again."""
        if future.cancelled():  # by the shutdown of a pool already replaced
            died = entry.generation != self._generation
        else:
            died = isinstance(future.exception(), BrokenExecutor)
        if not died:
            return False
        if entry.attempt >= self._max_item_attempts or not self._renew_pool(entry.generation):
            return False  # stored as a failure with the BrokenProcessPool reason
        retry.append((entry.item, entry.attempt + 1))
        with session_scope(self._sessions) as session:
            add_log(
                session,
                job_id,
                f"a worker died; item submitted again (attempt {entry.attempt + 1} of "
                f"{self._max_item_attempts})",
                "warning",
            )
        return True

    def _store(
        self, job_id: int, kind: JobKind, item: Any, future: Future[Any], failures: list[str]
    ) -> None:
        with session_scope(self._sessions) as session:
            job = session.get_one(Job, job_id)
            reason = None
            try:
                result = future.result()
            except Exception as exc:
                reason = f"{type(exc).__name__}: {exc}"
                add_log(session, job_id, f"item failed: {reason}", "error")
            else:
                outcome = kind.store(session, job, item, result, self._context)
                for line in outcome.log:
                    add_log(session, job_id, line, "warning" if outcome.failed else "info")
                if outcome.failed:
                    reason = outcome.log[0] if outcome.log else "item failed"
            if reason is not None:
                failures.append(reason)
                _record_failure(session, job, kind.describe(item), reason)
            job.progress_done += 1
            job.updated_at = utcnow()


def _record_failure(session: Session, job: Job, item: str, reason: str) -> None:
    row = {"job_id": job.id, "item": item[:200], "reason": reason, "created_at": utcnow()}
    upsert(session, JobFailure, [row], keys=("job_id", "item"), update=("reason",))
    count = session.scalar(select(func.count(JobFailure.id)).where(JobFailure.job_id == job.id))
    job.failure_count = int(count or 0)


_END = object()
