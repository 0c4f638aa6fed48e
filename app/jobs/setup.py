"""The job runner as the server and ``kvres jobs`` build it: one place for its pool, its
database and its life cycle.

:func:`running_jobs` opens the database (migrated to the latest schema), makes the pool of
``settings.workers`` and the :class:`~app.jobs.runner.JobRunner` over both, and on exit stops
the runner, shuts down the pool it made and closes the database. The caller starts the runner
(``runner.start()``) when this process is the one that runs jobs.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager

from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, upgrade_database
from app.jobs.base import JobContext
from app.jobs.cluster import DaskExecutor, PathMap
from app.jobs.kinds import JOB_KINDS
from app.jobs.runner import JobRunner

__all__ = ["make_executor", "running_jobs"]


def make_executor(settings: Settings) -> Executor:
    """The local pool of ``settings.workers`` processes (or threads), or a Dask client."""
    if settings.executor == "dask":
        from app.jobs.cluster import make_dask_executor

        return make_dask_executor(scheduler=settings.dask_scheduler, workers=settings.workers)
    if settings.executor == "thread":
        return ThreadPoolExecutor(settings.workers, thread_name_prefix="kvres-work")
    # Not fork: the server has threads, and forking a threaded process is unsafe.
    return ProcessPoolExecutor(settings.workers, mp_context=multiprocessing.get_context("spawn"))


def _make_runner(
    settings: Settings, *, sessions: sessionmaker[Session], executor: Executor | None
) -> tuple[JobRunner, bool]:
    """The runner and whether its pool is ours to shut down."""
    if executor is not None:
        pool, owned, heals = executor, False, True  # the caller's to replace and shut down
    elif not settings.run_jobs:
        # A process that runs no jobs (a web worker beside ``kvres jobs``) starts no pool and
        # joins no cluster; one idle thread stands in for the health check.
        pool, owned, heals = ThreadPoolExecutor(1, thread_name_prefix="kvres-idle"), True, True
    else:
        pool, owned = make_executor(settings), True
        # A Dask cluster heals itself (nannies restart workers, tasks run again elsewhere).
        heals = isinstance(pool, DaskExecutor)
    slots = pool.worker_slots() if isinstance(pool, DaskExecutor) else settings.workers
    runner = JobRunner(
        session_factory=sessions,
        executor=pool,
        kinds=JOB_KINDS,
        context=JobContext(
            data_dir=settings.data_dir.resolve(),
            pipeline=settings.pipeline,
            max_image_pixels=settings.max_image_pixels,
            worker_paths=PathMap.parse(settings.worker_paths),
        ),
        poll_interval_s=settings.job_poll_interval_s,
        max_in_flight=2 * max(slots, settings.workers),
        replace_executor=None if heals else lambda: make_executor(settings),
    )
    return runner, owned


@contextmanager
def running_jobs(
    settings: Settings, *, executor: Executor | None = None
) -> Iterator[tuple[sessionmaker[Session], JobRunner]]:
    """The database's session factory and a job runner over it, not yet started.

    ``executor`` replaces the local pool (any ``concurrent.futures.Executor``); only a pool
    made here is shut down on exit. On exit a running job stays ``running`` and resumes when a
    runner next starts.
    """
    url = settings.resolved_database_url
    upgrade_database(url)
    engine = make_engine(url, pool_size=settings.database_pool_size)
    try:
        sessions = make_session_factory(engine)
        runner, owned = _make_runner(settings, sessions=sessions, executor=executor)
        try:
            yield sessions, runner
        finally:
            runner.stop()
            if owned:
                # The current pool: a replacement, if a worker died, is the runner's own.
                runner.executor.shutdown(wait=True, cancel_futures=True)
    finally:
        engine.dispose()
