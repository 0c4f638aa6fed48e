"""The job runner on its own, with trivial work functions, on threads and on a Dask cluster."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.jobs.base import JobContext, JobKind, Plan, StoreOutcome
from app.jobs.runner import JobRunner
from app.models import Job, JobLog, Rig
from app.services.jobs import create_job


def square(item: int) -> int:
    return item * item


def _plan(session: Session, job: Job, context: JobContext) -> Plan:
    done = {r.name for r in session.scalars(select(Rig))}
    items = [i for i in range(job.params["n"]) if f"r{i}" not in done]
    return Plan(items=items, total=job.params["n"], done=job.params["n"] - len(items))


def _store(session: Session, job: Job, item: int, result: int, context: JobContext) -> StoreOutcome:
    if result == job.params.get("explode_at"):
        raise ValueError(f"store broke at {item}")
    session.add(Rig(name=f"r{item}", description=str(result)))
    return StoreOutcome(log=[f"{item}^2 = {result}"])


def _finish(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    return {"sum": sum(int(r.description) for r in session.scalars(select(Rig)))}


KINDS = {"squares": JobKind("squares", _plan, square, _store, _finish)}


@pytest.fixture
def factory(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


@pytest.fixture(params=["thread", "dask"])
def make_pool(request: pytest.FixtureRequest) -> Callable[[int], Executor]:
    """Pools of n threads, or clients of the shared Dask cluster (its two workers)."""
    if request.param == "thread":
        return ThreadPoolExecutor
    from distributed import Client

    from app.jobs.cluster import DaskExecutor

    address = request.getfixturevalue("dask_scheduler")
    return lambda n: DaskExecutor(Client(address, set_as_default=False))


def _runner(factory: sessionmaker[Session], pool: Executor) -> JobRunner:
    context = JobContext(data_dir=Path("."), pipeline="unused:unused")
    return JobRunner(
        session_factory=factory, executor=pool, kinds=KINDS, context=context, poll_interval_s=0.01
    )


def _queue(factory: sessionmaker[Session], **params: Any) -> int:
    with factory() as session:
        job = create_job(
            session=session, kind="squares", params=params, user=None, kinds=["squares"]
        )
        session.commit()
        return job.id


def test_run_next_runs_every_item_and_sums_up(
    factory: sessionmaker[Session], make_pool: Callable[[int], Executor]
) -> None:
    job_id = _queue(factory, n=5)
    with make_pool(2) as pool:
        assert _runner(factory, pool).run_next() == job_id
        assert _runner(factory, pool).run_next() is None
    with factory() as session:
        job = session.get_one(Job, job_id)
        assert (job.status, job.progress_done, job.progress_total) == ("succeeded", 5, 5)
        assert job.result == {"sum": 0 + 1 + 4 + 9 + 16}
        lines = list(session.scalars(select(JobLog.message).where(JobLog.job_id == job_id)))
    assert "3^2 = 9" in lines
    assert lines[-1] == "succeeded"


def test_store_error_fails_the_job_and_leaves_the_database_usable(
    factory: sessionmaker[Session], make_pool: Callable[[int], Executor]
) -> None:
    job_id = _queue(factory, n=4, explode_at=9)
    with make_pool(1) as pool:
        _runner(factory, pool).run_next()
    with factory() as session:
        job = session.get_one(Job, job_id)
        assert job.status == "failed"
        assert job.error == "ValueError: store broke at 3"
        session.add(Rig(name="after"))
        session.commit()  # not locked
        stored = {r.name for r in session.scalars(select(Rig))}
    if isinstance(pool, ThreadPoolExecutor):  # one thread: items finish in order
        assert stored == {"after", "r0", "r1", "r2"}
    else:  # the cluster's two workers may finish item 3 before item 2
        assert "after" in stored and stored - {"after"} <= {"r0", "r1", "r2"}


def test_resume_interrupted_requeues_running_jobs(
    factory: sessionmaker[Session], make_pool: Callable[[int], Executor]
) -> None:
    job_id = _queue(factory, n=3)
    with factory() as session:
        session.get_one(Job, job_id).status = "running"
        session.add(Rig(name="r0", description="0"))
        session.commit()
    with make_pool(1) as pool:
        runner = _runner(factory, pool)
        assert runner.resume_interrupted() == [job_id]
        runner.run_next()
    with factory() as session:
        job = session.get_one(Job, job_id)
        assert (job.status, job.progress_done, job.result) == ("succeeded", 3, {"sum": 5})
        assert len(list(session.scalars(select(Rig)))) == 3


def test_unknown_kind_fails_the_job(
    factory: sessionmaker[Session], make_pool: Callable[[int], Executor]
) -> None:
    with factory() as session:
        job = Job(kind="nothing", params={})
        session.add(job)
        session.commit()
        job_id = job.id
    with make_pool(1) as pool:
        _runner(factory, pool).run_next()
    with factory() as session:
        failed = session.get_one(Job, job_id)
        assert failed.status == "failed"
        assert failed.error == "LookupError: no job kind 'nothing' in this runner"
