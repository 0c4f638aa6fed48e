"""The detect job on the local process pool and on a Dask cluster, side by side.

    python benchmarks/bench_executor.py [--poses 480] [--unique 24] [--workers 1 2] [--data DIR]

A simulated mission of ``--unique`` stereo pairs (``kvres_core.sim``, mixed resolution) is
rendered once into ``--data`` (a temporary folder by default; reused when it is there) and
ingested into a fresh SQLite database with its poses repeated to ``--poses`` poses (each a pose
of its own, the same images read again). For each executor and worker count the detect job runs
through the job runner, exactly as in the server: the built-in pipeline, results stored per
item. Each run starts from no detections.

Columns: **start s** = making the pool and running one trivial task (workers started);
**job s** = the detect job, claim to finish; **pairs/s** = poses over job seconds;
**x pool** = pairs/s over the process pool's with the same number of workers, this run.
"""

from __future__ import annotations

import argparse
import multiprocessing
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from sqlalchemy import delete, select

from app.core.db import make_engine, make_session_factory, session_scope, upgrade_database
from app.jobs.base import JobContext
from app.jobs.cluster import make_dask_executor
from app.jobs.kinds import JOB_KINDS
from app.jobs.runner import JobRunner
from app.models import CameraModelSet, Detection, Job, Pose
from app.services.ingest import read_v1_folder, store_payload
from app.services.jobs import create_job
from app.services.pipeline import DEFAULT_PIPELINE


def _mission(folder: Path, unique: int, seed: int) -> Path:
    if not (folder / "dataset.json").exists():
        from kvres_core.sim import simulate

        print(f"rendering {unique} stereo pairs into {folder} ...", flush=True)
        simulate("mission", seed=seed, out_dir=folder, n_poses=unique, rig="merb")
    return folder


def _database(root: Path, mission: Path, poses: int) -> tuple[Any, int, int]:
    url = f"sqlite:///{root / 'bench.sqlite3'}"
    upgrade_database(url)
    sessions = make_session_factory(make_engine(url, pool_size=4))
    payload = read_v1_folder(mission)
    base = payload["poses"]
    payload["poses"] = [
        {**base[i % len(base)], "pose_key": f"{base[i % len(base)]['pose_key']}-{i // len(base)}"}
        for i in range(poses)
    ]
    with session_scope(sessions) as session:
        dataset_id = store_payload(session=session, payload=payload)["dataset_id"]
    with sessions() as session:
        model_set_id = session.scalars(
            select(CameraModelSet.id).order_by(CameraModelSet.id)
        ).first()
    assert model_set_id is not None
    return sessions, dataset_id, model_set_id


def _process_pool(workers: int) -> Executor:
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def _dask(workers: int) -> Executor:
    return make_dask_executor(scheduler=None, workers=workers)


def _run(
    sessions: Any,
    dataset_id: int,
    model_set_id: int,
    data_dir: Path,
    make: Callable[[int], Executor],
    workers: int,
) -> tuple[float, float, str]:
    with session_scope(sessions) as session:
        pose_ids = select(Pose.id).where(Pose.dataset_id == dataset_id)
        session.execute(delete(Detection).where(Detection.pose_id.in_(pose_ids)))
        job = create_job(
            session=session,
            kind="detect",
            params={"dataset_id": dataset_id, "model_set_id": model_set_id},
            user=None,
            kinds=JOB_KINDS,
        )
        session.flush()
        job_id = job.id
    started = time.perf_counter()
    executor = make(workers)
    executor.submit(abs, -1).result()
    start_s = time.perf_counter() - started
    runner = JobRunner(
        session_factory=sessions,
        executor=executor,
        kinds=JOB_KINDS,
        context=JobContext(data_dir=data_dir, pipeline=DEFAULT_PIPELINE),
        poll_interval_s=0.05,
        max_in_flight=2 * workers,
    )
    try:
        began = time.perf_counter()
        runner.run_next()
        job_s = time.perf_counter() - began
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    with sessions() as session:
        done = session.get_one(Job, job_id)
        status = f"{done.status} {done.progress_done}/{done.progress_total}"
    return start_s, job_s, status


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=480, help="poses of the detect job")
    parser.add_argument("--unique", type=int, default=24, help="rendered stereo pairs")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--data", help="folder for the rendered mission (reused)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="kvres-bench-executor-") as tmp:
        root = Path(tmp)
        mission = _mission(
            Path(args.data) if args.data else root / "mission", args.unique, args.seed
        )
        sessions, dataset_id, model_set_id = _database(root, mission, args.poses)
        rows = []
        for workers in args.workers:
            pool_rate = None
            for name, make in (("process pool", _process_pool), ("dask LocalCluster", _dask)):
                start_s, job_s, status = _run(
                    sessions, dataset_id, model_set_id, root / "data", make, workers
                )
                rate = args.poses / job_s
                pool_rate = pool_rate or rate
                rows.append((name, workers, start_s, job_s, rate, rate / pool_rate, status))
                print(f"  {name}, {workers} worker(s): {job_s:.1f} s ({status})", flush=True)
    print(f"\ndetect job of {args.poses} poses ({args.unique} rendered pairs), SQLite\n")
    print("| executor | workers | start s | job s | pairs/s | x pool | job |")
    print("|---|---|---|---|---|---|---|")
    for name, workers, start_s, job_s, rate, ratio, status in rows:
        print(
            f"| {name} | {workers} | {start_s:.1f} | {job_s:.1f} | {rate:.1f} | {ratio:.2f} "
            f"| {status} |"
        )


if __name__ == "__main__":
    main()
