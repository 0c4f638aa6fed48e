"""The job runner: claims queued jobs and runs their items in a ``concurrent.futures.Executor``.

The runner is written against the ``Executor`` interface only (``submit`` and futures), so a
``ProcessPoolExecutor`` (the default) or a ``ThreadPoolExecutor`` (the tests) can run the
work. Results are stored by the runner, one transaction per item that also advances the
job's progress: a job interrupted at any moment has its stored items and a matching count.

Statuses: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``cancelled``. When the
runner stops (the server shuts down) a running job stays ``running``; the next runner puts it
back in the queue (:meth:`JobRunner.resume_interrupted`) and its plan skips the stored items.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import session_scope
from app.jobs.base import JobContext, JobKind
from app.models import Job, JobLog, utcnow

__all__ = ["JobRunner", "add_log"]

log = logging.getLogger(__name__)


def add_log(session: Session, job_id: int, message: str, level: str = "info") -> None:
    """Append one log line to a job."""
    session.add(JobLog(job_id=job_id, message=message, level=level))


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
    ) -> None:
        if max_in_flight < 1:
            raise ValueError(f"max_in_flight must be at least 1, got {max_in_flight!r}")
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
        result: dict[str, Any] | None = None,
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
        in_flight: dict[Future[Any], Any] = {}
        failures: list[str] = []

        def submit_more() -> None:
            while len(in_flight) < self._max_in_flight:
                item = next(items, _END)
                if item is _END:
                    return
                in_flight[self._executor.submit(kind.work, item)] = item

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
                item = in_flight.pop(future)
                self._store(job_id, kind, item, future, failures)
            submit_more()

        with session_scope(self._sessions) as session:
            job = session.get_one(Job, job_id)
            result = kind.finish(session, job, self._context)
        if failures:
            error = f"{len(failures)} of {plan.total} items failed; first: {failures[0]}"
            self._finish(job_id, status="failed", error=error, result=result)
        else:
            self._finish(job_id, status="succeeded", result=result)

    def _store(
        self, job_id: int, kind: JobKind, item: Any, future: Future[Any], failures: list[str]
    ) -> None:
        with session_scope(self._sessions) as session:
            job = session.get_one(Job, job_id)
            try:
                result = future.result()
            except Exception as exc:
                message = f"{type(exc).__name__}: {exc}"
                failures.append(message)
                add_log(session, job_id, f"item failed: {message}", "error")
            else:
                outcome = kind.store(session, job, item, result, self._context)
                for line in outcome.log:
                    add_log(session, job_id, line, "warning" if outcome.failed else "info")
                if outcome.failed:
                    failures.append(outcome.log[0] if outcome.log else "item failed")
            job.progress_done += 1
            job.updated_at = utcnow()


_END = object()
