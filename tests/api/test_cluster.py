"""Job items on a Dask cluster: dead workers, health, worker paths and fsspec image URLs."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.jobs.base import JobContext
from app.jobs.cluster import DaskExecutor, PathMap, make_dask_executor
from app.jobs.runner import JobRunner
from app.main import create_app
from app.models import Job, Rig
from app.services.jobs import create_job
from app.services.pipeline import detect_pose_request
from kvres_core.arm.kinematics import arm_to_dict, mer_arm
from kvres_core.camera import format_model
from kvres_core.detection.fiducials import fiducial_to_json, mbcp
from kvres_core.io.dataset import read_image, write_image
from tests.api.conftest import make_settings
from tests.api.test_self_healing import KINDS
from tests.factories import hazcam_pair


@pytest.fixture(scope="module")
def local_cluster() -> Iterator[DaskExecutor]:
    """A LocalCluster of two worker processes, made as the server makes it (no address)."""
    executor = make_dask_executor(scheduler=None, workers=2, allowed_failures=2)
    try:
        yield executor
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


@pytest.fixture
def factory(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


def _run(factory: sessionmaker[Session], executor: DaskExecutor, **params: object) -> Job:
    with factory() as session:
        job = create_job(session=session, kind="squares", params=params, user=None, kinds=KINDS)
        session.commit()
        job_id = job.id
    runner = JobRunner(
        session_factory=factory,
        executor=executor,
        kinds=KINDS,
        context=JobContext(data_dir=Path("."), pipeline="unused:unused"),
        poll_interval_s=0.02,
        max_in_flight=2,
    )
    assert runner.run_next() == job_id
    assert runner.state().pool_ok
    with factory() as session:
        return session.get_one(Job, job_id)


def test_health_reports_a_scheduler_out_of_reach(tmp_path: Path, dask_scheduler: str) -> None:
    settings = make_settings(tmp_path, executor="dask", dask_scheduler=dask_scheduler)
    with TestClient(create_app(settings)) as client:
        body = client.get("/api/v1/health").json()
        assert (body["status"], body["job_pool_ok"]) == ("ok", True)
        client.app.state.runner.executor.client.close()  # type: ignore[attr-defined]
        body = client.get("/api/v1/health").json()
        assert (body["status"], body["job_pool_ok"]) == ("degraded", False)


def test_worker_paths_map_the_longest_prefix_and_refuse_bad_entries(tmp_path: Path) -> None:
    paths = PathMap.parse("/srv=/mnt, /srv/images=file:///data/images")
    assert paths.to_worker("/srv/images/a.png") == "file:///data/images/a.png"
    assert paths.to_worker("/srv/score_maps/x.npy") == "/mnt/score_maps/x.npy"
    assert paths.to_worker("/srvx/a.png") == "/srvx/a.png"
    with pytest.raises(ValidationError, match="entry '/srv' is not SERVER_PREFIX=WORKER_PREFIX"):
        make_settings(tmp_path, worker_paths="/a=/b,/srv")


def _request(left: str, right: str, tmp_path: Path) -> dict[str, object]:
    cameras = hazcam_pair()
    return {
        "pose_id": 1,
        "pose_key": "p1",
        "resolution": "full",
        "joint_angles_rad": [0.1, -0.5, 1.0, 0.2, 0.0],
        "left_image": left,
        "right_image": right,
        "measurements": [],
        "arm": arm_to_dict(mer_arm("merb")),
        "fiducials": [fiducial_to_json(mbcp())],
        "models": {"left": format_model(cameras[0]), "right": format_model(cameras[1])},
        "spec_mm": 10.0,
        "score_map_dir": str(tmp_path / "maps"),
        "score_map_prefix": "p1",
    }


def test_images_named_by_fsspec_urls_are_read_like_paths(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    files = [
        write_image(tmp_path / f"{side}.png", rng.integers(0, 255, (16, 12), dtype=np.uint8))
        for side in ("left", "right")
    ]
    by_path = detect_pose_request(_request(str(files[0]), str(files[1]), tmp_path))
    by_url = detect_pose_request(_request(f"file://{files[0]}", f"file://{files[1]}", tmp_path))
    assert by_url == by_path
    # The images were read: the pipeline measured their size against the camera model.
    assert "left image is 12 x 16 pixels" in str(by_path)
    assert read_image(files[0]).shape == (16, 12)
    missing = detect_pose_request(_request(f"file://{tmp_path}/none.png", str(files[1]), tmp_path))
    assert "none.png" in str(missing)


def test_killed_worker_task_runs_again_and_the_job_has_no_duplicates(
    factory: sessionmaker[Session], local_cluster: DaskExecutor, tmp_path: Path
) -> None:
    job = _run(factory, local_cluster, n=6, marker=str(tmp_path / "died"), die_at=2)
    assert (tmp_path / "died").exists()  # a worker process really was killed
    assert (job.status, job.progress_done, job.failure_count) == ("succeeded", 6, 0)
    with factory() as session:
        names = sorted(r.name for r in session.scalars(select(Rig)))
        assert names == [f"{job.id}-{i}" for i in range(6)]
        assert [r.description for r in session.scalars(select(Rig).order_by(Rig.name))] == [
            str(i * i) for i in range(6)
        ]
