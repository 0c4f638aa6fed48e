from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.core.config import Settings
from app.main import create_app
from app.models import Detection, Residual
from tests.api.conftest import make_settings
from tests.factories import ingest, login, make_user, sessions, wait_for_job, write_v1_dataset

FAKE = "tests.api.fake_pipeline:process_pose"


@pytest.fixture
def settings(tmp_path: Path, executor_changes: dict[str, object]) -> Settings:
    return make_settings(tmp_path, pipeline=FAKE, workers=1, **executor_changes)


@pytest.fixture
def admin(client: TestClient) -> TestClient:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    return client


def _dataset(client: TestClient, tmp_path: Path, poses: int = 6) -> dict[str, Any]:
    job = ingest(client, write_v1_dataset(tmp_path / "ds", poses=poses))
    return client.get(f"/api/v1/datasets/{job['result']['dataset_id']}").json()


def _detect(client: TestClient, dataset: dict[str, Any]) -> dict[str, Any]:
    response = client.post(
        f"/api/v1/datasets/{dataset['id']}/detect",
        json={"model_set_id": dataset["model_set_ids"][0]},
    )
    assert response.status_code == 202, response.text
    body: dict[str, Any] = response.json()
    return body


def _detection_rows(client: TestClient) -> tuple[int, int, int]:
    with sessions(client)() as session:
        rows = session.scalar(select(func.count(Detection.id))) or 0
        distinct = session.scalar(select(func.count(func.distinct(Detection.pose_id)))) or 0
        residuals = session.scalar(select(func.count(Residual.id))) or 0
    return rows, distinct, residuals


def test_detect_job_stores_one_detection_per_pose(admin: TestClient, tmp_path: Path) -> None:
    dataset = _dataset(admin, tmp_path, poses=4)
    job = wait_for_job(admin, _detect(admin, dataset)["id"])
    assert job["status"] == "succeeded", job
    assert (job["progress_done"], job["progress_total"]) == (4, 4)
    assert job["result"]["detections"] == job["result"]["found"] == 4
    assert job["result"]["summary"]["count"] == 4
    assert _detection_rows(admin) == (4, 4, 4)


def test_detect_job_resumes_after_restart_without_duplicates(
    settings: Settings, tmp_path: Path
) -> None:
    with TestClient(create_app(settings)) as client:
        make_user(client, "ada", role="admin")
        login(client, "ada")
        dataset = _dataset(client, tmp_path, poses=8)
        job_id = _detect(client, dataset)["id"]
        wait_for_job(client, job_id, done_at_least=2)
    # The server stopped mid-way: the job is still "running", part of it stored.
    with TestClient(create_app(settings.model_copy(update={"run_jobs": False}))) as client:
        login(client, "ada")
        stopped = client.get(f"/api/v1/jobs/{job_id}").json()
        assert stopped["status"] == "running"
        assert 2 <= stopped["progress_done"] < 8
        rows, distinct, _ = _detection_rows(client)
        assert rows == distinct == stopped["progress_done"]

    with TestClient(create_app(settings)) as client:
        login(client, "ada")
        job = wait_for_job(client, job_id)
        assert job["status"] == "succeeded", job
        assert job["attempts"] == 2
        assert (job["progress_done"], job["progress_total"]) == (8, 8)
        assert _detection_rows(client) == (8, 8, 8)
        log = [line["message"] for line in client.get(f"/api/v1/jobs/{job_id}/log").json()]
        assert "the server stopped while this job ran; resuming" in log
        assert f"attempt 2: {8 - stopped['progress_done']} of 8 items to do" in log


def test_cancel_running_job_then_retry_finishes_it(admin: TestClient, tmp_path: Path) -> None:
    dataset = _dataset(admin, tmp_path, poses=8)
    job_id = _detect(admin, dataset)["id"]
    wait_for_job(admin, job_id, done_at_least=1)
    response = admin.post(f"/api/v1/jobs/{job_id}/cancel")
    assert response.status_code == 200
    assert response.json()["cancel_requested"] is True
    job = wait_for_job(admin, job_id)
    assert job["status"] == "cancelled"
    assert job["progress_done"] < 8
    again = admin.post(f"/api/v1/jobs/{job_id}/cancel")
    assert again.status_code == 409
    assert again.json()["detail"] == (
        f"job {job_id} is cancelled, only queued or running jobs can be cancelled"
    )
    assert admin.post(f"/api/v1/jobs/{job_id}/retry").json()["status"] == "queued"
    job = wait_for_job(admin, job_id)
    assert job["status"] == "succeeded"
    assert _detection_rows(admin) == (8, 8, 8)


def test_retry_succeeded_job_conflicts(admin: TestClient, tmp_path: Path) -> None:
    job = ingest(admin, write_v1_dataset(tmp_path / "ds", poses=1))
    response = admin.post(f"/api/v1/jobs/{job['id']}/retry")
    assert response.status_code == 409
    assert response.json()["detail"] == (
        f"job {job['id']} is succeeded, only failed or cancelled jobs (or ones with failed "
        "items) can be retried"
    )


def test_failing_items_are_counted_listed_and_keep_the_others(
    tmp_path: Path, executor_changes: dict[str, object]
) -> None:
    pipeline = "tests.api.fake_pipeline:broken"
    settings = make_settings(tmp_path, pipeline=pipeline, **executor_changes)
    with TestClient(create_app(settings)) as client:
        make_user(client, "ada", role="admin")
        login(client, "ada")
        dataset = _dataset(client, tmp_path, poses=4)
        job = wait_for_job(client, _detect(client, dataset)["id"])
        assert (job["status"], job["failure_count"]) == ("succeeded", 2)
        assert job["error"].startswith("2 of 4 items failed; first: RuntimeError: pose p")
        assert _detection_rows(client) == (2, 2, 2)
        log = client.get(f"/api/v1/jobs/{job['id']}/log").json()
        assert sum(line["level"] == "error" for line in log) == 2
        failures = client.get(f"/api/v1/jobs/{job['id']}/failures").json()
        assert [f["reason"].split(":")[0] for f in failures] == ["RuntimeError"] * 2
        assert all(f["item"].startswith("pose p") for f in failures)


def test_cancel_someone_elses_job_is_forbidden(admin: TestClient, tmp_path: Path) -> None:
    dataset = _dataset(admin, tmp_path, poses=1)
    job = wait_for_job(admin, _detect(admin, dataset)["id"])
    make_user(admin, "rev")
    login(admin, "rev")
    response = admin.post(f"/api/v1/jobs/{job['id']}/retry")
    assert response.status_code == 403
    assert response.json()["detail"] == f"only its creator or an admin may change job {job['id']}"


def test_detect_with_foreign_model_set_is_refused(admin: TestClient, tmp_path: Path) -> None:
    dataset = _dataset(admin, tmp_path, poses=1)
    response = admin.post(f"/api/v1/datasets/{dataset['id']}/detect", json={"model_set_id": 99})
    assert response.status_code == 422
    assert response.json()["detail"] == (f"model set 99 does not belong to dataset {dataset['id']}")


def test_jobs_list_newest_first(admin: TestClient, tmp_path: Path) -> None:
    dataset = _dataset(admin, tmp_path, poses=1)
    wait_for_job(admin, _detect(admin, dataset)["id"])
    kinds = [j["kind"] for j in admin.get("/api/v1/jobs").json()]
    assert kinds == ["detect", "ingest"]
    assert [j["kind"] for j in admin.get("/api/v1/jobs", params={"kind": "ingest"}).json()] == [
        "ingest"
    ]


def test_poses_with_bad_data_are_counted_as_failures_and_listed(
    tmp_path: Path, executor_changes: dict[str, object]
) -> None:
    pipeline = "tests.api.fake_pipeline:bad_data"
    settings = make_settings(tmp_path, pipeline=pipeline, **executor_changes)
    with TestClient(create_app(settings)) as client:
        make_user(client, "ada", role="admin")
        login(client, "ada")
        dataset = _dataset(client, tmp_path, poses=4)
        job = wait_for_job(client, _detect(client, dataset)["id"])
        assert (job["status"], job["failure_count"]) == ("succeeded", 2)
        failures = client.get(f"/api/v1/jobs/{job['id']}/failures").json()
        assert len(failures) == 2
        assert all(f["reason"].endswith("is unreadable") for f in failures)


def test_reviewer_job_quota_is_enforced_and_set_by_admins(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, pipeline=FAKE, run_jobs=False, max_active_jobs=2)
    with TestClient(create_app(settings)) as admin:
        rev = TestClient(admin.app)  # a second browser; the app's lifespan already runs
        make_user(admin, "ada", role="admin")
        bea = make_user(admin, "bea")
        login(admin, "ada")
        login(rev, "bea")
        dataset = _dataset_row(admin, tmp_path)
        codes = [_detect_response(rev, dataset).status_code for _ in range(3)]
        assert codes == [202, 202, 429]
        refused = _detect_response(rev, dataset)
        assert refused.json()["detail"] == (
            "'bea' already has 2 jobs queued or running, the limit is 2; wait for one to finish"
        )
        response = admin.patch(f"/api/v1/users/{bea.id}", json={"max_active_jobs": 3})
        assert response.status_code == 200, response.text
        assert _detect_response(rev, dataset).status_code == 202
        assert _detect_response(rev, dataset).status_code == 429
        assert _detect_response(admin, dataset).status_code == 202  # admins have no quota


def _dataset_row(client: TestClient, tmp_path: Path) -> dict[str, Any]:
    from app.services.ingest import read_v1_folder, store_payload

    payload = read_v1_folder(write_v1_dataset(tmp_path / "q", poses=1))
    with sessions(client)() as session:
        dataset_id = store_payload(session=session, payload=payload)["dataset_id"]
        session.commit()
    return client.get(f"/api/v1/datasets/{dataset_id}").json()


def _detect_response(client: TestClient, dataset: dict[str, Any]) -> Any:
    return client.post(
        f"/api/v1/datasets/{dataset['id']}/detect",
        json={"model_set_id": dataset["model_set_ids"][0]},
    )
