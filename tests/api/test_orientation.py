"""The orientation API: a detection's measured normal with its arrows, and the trend panel."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from tests.api.conftest import make_settings
from tests.factories import ingest, login, make_user, wait_for_job, write_v1_dataset


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path, pipeline="tests.api.fake_pipeline:process_pose")


def _detected(client: TestClient, tmp_path: Path) -> tuple[int, int]:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, write_v1_dataset(tmp_path / "ds", poses=3))
    dataset_id = job["result"]["dataset_id"]
    model_set_id = job["result"]["model_sets"][0]["id"]
    done = wait_for_job(
        client,
        client.post(
            f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
        ).json()["id"],
    )
    assert done["status"] == "succeeded", done
    return dataset_id, model_set_id


def test_read_orientation_of_a_detection_has_its_residual_and_arrows(
    client: TestClient, tmp_path: Path
) -> None:
    dataset_id, _ = _detected(client, tmp_path)
    detections = client.get("/api/v1/detections", params={"dataset_id": dataset_id}).json()
    for d in detections:
        o = client.get(f"/api/v1/detections/{d['id']}/orientation").json()
        # the fake pipeline turns the normal by the pose's id, in degrees
        assert o["measured"] and o["observable"]
        assert o["angle_deg"] == pytest.approx(float(d["pose_id"]))
        assert o["stderr_deg"] == pytest.approx(0.2865, abs=1e-3)
        assert o["spec_deg"] == 5.0 and o["over_spec"] is False
        assert set(o["arrows"]) == {"left", "right"}
        for side in ("left", "right"):
            assert set(o["arrows"][side]) == {"measured", "kinematic"}


def test_read_orientation_of_a_missing_detection_is_404(client: TestClient, tmp_path: Path) -> None:
    _detected(client, tmp_path)
    response = client.get("/api/v1/detections/9999/orientation")
    assert response.status_code == 404
    assert response.json()["detail"] == "detection 9999 not found"


def test_orientation_trend_has_a_point_per_measured_detection(
    client: TestClient, tmp_path: Path
) -> None:
    dataset_id, model_set_id = _detected(client, tmp_path)
    trend = client.get(
        "/api/v1/trend/orientation",
        params={"model_set_id": model_set_id, "dataset_id": dataset_id},
    ).json()
    assert trend["spec_deg"] == 5.0
    (panel,) = trend["panels"]
    assert panel["model_set_id"] == model_set_id
    assert len(panel["points"]) == 3
    assert all(p["observable"] for p in panel["points"])
    assert panel["summary"]["measured"] == 3
    assert panel["summary"]["frac_over_spec"] == 0.0
    assert [p["sol"] for p in panel["points"]] == sorted(p["sol"] for p in panel["points"])
