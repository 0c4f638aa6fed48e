"""The diagnose job, its document and the saving of the extended model, through the API."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from kvres_core.io.dataset import DatasetMeta, Measurement, ModelSet, write_dataset
from kvres_core.io.dataset import Pose as CorePose
from kvres_core.sim import mer_rig
from tests.diagnose_scenes import make_scene
from tests.factories import ingest, login, make_user, wait_for_job

EFFECTS = [
    "joint_offset:joint=2,offset_rad=0.003",
    "camera_rotation:camera=right,rotation_rad=[0,0.004,0]",
]


def _measured_dataset(root: Path, effects: list[str], seed: int) -> Path:
    """A v1 folder whose measurements.csv holds noisy true projections under ``effects``."""
    scene = make_scene(effects, seed=seed, n_poses=120, pose_seed=0)
    rig = mer_rig("merb")
    m = scene.measurements
    assert m.uv_left is not None and m.uv_right is not None and m.attitude_rad is not None
    assert m.pose_id is not None and m.lmst_h is not None and m.temperature_c is not None
    poses, measurements = [], []
    for i, key in enumerate(m.pose_id):
        poses.append(
            CorePose(
                key,
                int(m.sol[i]),
                "full",
                m.joint_angles[i],
                lmst_h=float(m.lmst_h[i]),
                temperature_c=float(m.temperature_c[i]),
                roll_rad=float(m.attitude_rad[i, 0]),
                pitch_rad=float(m.attitude_rad[i, 1]),
            )
        )
        for camera, uv in (("left", m.uv_left[i]), ("right", m.uv_right[i])):
            measurements.append(Measurement(key, camera, "mbcp", float(uv[0]), float(uv[1])))
    return write_dataset(
        root,
        meta=DatasetMeta(name=f"diagnose{seed}", rig="merb"),
        fiducials=rig.fiducials,
        arm=rig.arm,
        model_sets=[ModelSet("atlo", rig.left, rig.right)],
        poses=poses,
        measurements=measurements,
    )


def _detected(client: TestClient, path: Path) -> tuple[int, int]:
    job = ingest(client, path)
    dataset_id, model_set_id = job["result"]["dataset_id"], job["result"]["model_sets"][0]["id"]
    response = client.post(
        f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    )
    assert wait_for_job(client, response.json()["id"], timeout_s=120)["status"] == "succeeded"
    return dataset_id, model_set_id


def _diagnosed(client: TestClient, dataset_id: int, model_set_id: int) -> dict[str, Any]:
    response = client.post(
        f"/api/v1/datasets/{dataset_id}/diagnose", json={"model_set_id": model_set_id}
    )
    assert response.status_code == 202, response.text
    job = wait_for_job(client, response.json()["id"], timeout_s=120)
    assert job["status"] == "succeeded", job
    return job


@pytest.fixture
def admin(client: TestClient) -> TestClient:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    return client


def test_diagnose_job_names_the_hidden_causes_and_saves_the_extended_model(
    admin: TestClient, tmp_path: Path
) -> None:
    client = admin
    dataset_id, model_set_id = _detected(client, _measured_dataset(tmp_path / "ds", EFFECTS, 51))
    job = _diagnosed(client, dataset_id, model_set_id)
    assert {f["cause"] for f in job["result"]["findings"]} >= {"joint_offset", "camera_rotation"}
    document = client.get(f"/api/v1/diagnoses/{job['id']}").json()
    section = document["diagnosis"]
    assert section["model_set"] == "atlo" and document["rows"] == 120
    by_cause = {f["cause"]: f for f in section["findings"]}
    offset = by_cause["joint_offset"]
    assert offset["params"] == {"joint": 2}
    assert offset["estimate"]["offset_rad"] == pytest.approx(0.003, rel=0.15)
    rotation = np.array(by_cause["camera_rotation"]["estimate"]["rotation_rad"])
    assert np.linalg.norm(rotation - [0, 0.004, 0]) < 0.15 * 0.004
    # with 0.2 px of noise the held-out 3D residual keeps a noise floor: over split seeds 0-5 the
    # gain of both causes lies between 0.40 and 0.52 (half or more of the error is noise here)
    assert section["findings"][-1]["gain"] > 0.3
    assert section["findings"][-1]["gain"] > section["findings"][0]["gain"] > 0.2
    # the plots' data: factors, quiver fields and 3D components per accepted detection
    structure = document["structure"]
    assert len(structure["nominal"]["factors"]["joint2"]) == 120
    assert len(structure["extended"]["residuals"]["left_du_px"]) == 120
    assert len(document["detection_id"]) == 120 and None not in document["detection_id"]
    residual = np.array(structure["nominal"]["residuals"]["residual_mm"])
    after = np.array(structure["extended"]["residuals"]["residual_mm"])
    assert np.mean(after) < 0.7 * np.mean(residual)  # down to the 3D noise floor of 0.2 px

    saved = client.post(f"/api/v1/diagnoses/{job['id']}/save", json={}).json()
    assert saved["arm_model_id"] is not None and saved["model_set_id"] is not None
    detail = client.get(f"/api/v1/datasets/{dataset_id}").json()
    assert saved["model_set_id"] in detail["model_set_ids"]
    again = client.post(f"/api/v1/diagnoses/{job['id']}/save", json={}).json()
    assert again == saved  # saving twice stores one model
    # the new model set is usable where a model set is chosen: detect with it, then diagnose
    redo = client.post(
        f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": saved["model_set_id"]}
    )
    assert wait_for_job(client, redo.json()["id"], timeout_s=120)["status"] == "succeeded"
    second = _diagnosed(client, dataset_id, saved["model_set_id"])
    assert second["result"]["findings"] == []  # the extended model explains the data


def test_diagnose_with_a_model_set_of_another_dataset_is_refused(
    admin: TestClient, tmp_path: Path
) -> None:
    client = admin
    dataset_id, model_set_id = _detected(client, _measured_dataset(tmp_path / "ds", [], 6))
    response = client.post(
        f"/api/v1/datasets/{dataset_id}/diagnose", json={"model_set_id": model_set_id + 99}
    )
    assert response.status_code == 422
    detail = f"model set {model_set_id + 99} does not belong to dataset {dataset_id}"
    assert response.json()["detail"] == detail
    job = _diagnosed(client, dataset_id, model_set_id)
    assert job["result"]["ok"] is True and job["result"]["findings"] == []
    missing = client.get("/api/v1/diagnoses/999")
    assert missing.status_code == 404 and missing.json()["detail"] == "job 999 not found"


def test_diagnosis_page_renders_for_a_logged_in_user(admin: TestClient) -> None:
    page = admin.get("/diagnosis")
    assert page.status_code == 200
    assert 'src="/static/js/diagnosis.js"' in page.text and 'href="/diagnosis"' in page.text


def test_a_detection_rejected_in_review_leaves_the_diagnose_jobs_input(
    admin: TestClient, tmp_path: Path
) -> None:
    """The demo's walk-through: a reviewer's ``not_found`` on an automatically accepted detection
    takes it out of the next diagnosis (its measurements are no longer diagnosed)."""
    client = admin
    dataset_id, model_set_id = _detected(client, _measured_dataset(tmp_path / "ds", [], 7))
    first = _diagnosed(client, dataset_id, model_set_id)
    document = client.get(f"/api/v1/diagnoses/{first['id']}").json()
    assert document["rows"] == 120 and len(set(document["detection_id"])) == 120
    rejected = document["detection_id"][17]
    pose = document["pose_db_id"][17]
    make_user(client, "rex", role="reviewer")
    login(client, "rex")
    response = client.post(
        f"/api/v1/detections/{rejected}/reviews", json={"verdict": "not_found", "comment": ""}
    )
    assert response.status_code in (200, 201), response.text
    login(client, "ada")
    second = _diagnosed(client, dataset_id, model_set_id)
    assert second["result"]["detections"] == 119
    again = client.get(f"/api/v1/diagnoses/{second['id']}").json()
    assert again["rows"] == 119
    assert set(again["detection_id"]) == set(document["detection_id"]) - {rejected}
    assert pose not in again["pose_db_id"]  # one fiducial per pose: the pose's data is gone
    assert len(again["structure"]["nominal"]["residuals"]["residual_mm"]) == 119
