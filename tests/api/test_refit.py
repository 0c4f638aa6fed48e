"""Refit jobs, the model-set comparison and model sets as JPL files, through the API.

The dataset is measured, not imaged: its measurements.csv holds the projections of the
kinematic plate centres through a right camera turned by the landing shift that the ``atlo``
set does not know (plus 0.1 px of noise), so the built-in pipeline accepts every pose and the
refit has something to find.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from kvres_core.arm.kinematics import fiducial_in_rover
from kvres_core.camera import parse_model, rotate_model
from kvres_core.io.dataset import (
    DatasetMeta,
    Measurement,
    ModelSet,
    Pose,
    read_dataset,
    write_dataset,
)
from kvres_core.sim import mer_rig
from kvres_core.sim.poses import sample_poses
from tests.factories import ingest, login, make_user, wait_for_job

N_POSES = 30
LANDING_SHIFT_RAD = (0.0007, -0.0021, 0.0012)  # the simulator's merb landing shift


def write_measured_mission(root: Path) -> Path:
    rig = mer_rig("merb")
    rng = np.random.default_rng(3)
    angles = sample_poses(rig, {"placement": N_POSES}, rng).joint_angles
    fid = rig.fiducials[0]
    points, _ = fiducial_in_rover(rig.arm, angles, fid.xyz_m, fid.normal)
    true_right = rotate_model(rig.right, LANDING_SHIFT_RAD)
    measurements, poses = [], []
    for k in range(N_POSES):
        pose_id = f"p{k:03d}"
        poses.append(Pose(pose_id, 10 * k, "full", angles[k], data_set="alpha"))
        for camera, model in (("left", rig.left), ("right", true_right)):
            uv = model.project(points[k])[0] + rng.normal(0.0, 0.1, 2)
            measurements.append(Measurement(pose_id, camera, fid.name, *map(float, uv)))
    return write_dataset(
        root,
        meta=DatasetMeta(name="measured-merb", rig="merb"),
        fiducials=rig.fiducials,
        arm=rig.arm,
        model_sets=[ModelSet("atlo", rig.left, rig.right)],
        poses=poses,
        measurements=measurements,
    )


@pytest.fixture
def detected(client: TestClient, tmp_path: Path) -> dict[str, Any]:
    """An ingested, detected measured mission; the client logged in as an admin."""
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, write_measured_mission(tmp_path / "ds"))
    assert job["status"] == "succeeded", job
    dataset_id = job["result"]["dataset_id"]
    model_set_id = job["result"]["model_sets"][0]["id"]
    response = client.post(
        f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    )
    assert wait_for_job(client, response.json()["id"])["status"] == "succeeded"
    return {"dataset_id": dataset_id, "model_set_id": model_set_id}


def test_refit_job_stores_a_new_set_that_explains_the_data_better(
    client: TestClient, detected: dict[str, Any]
) -> None:
    dataset_id, atlo_id = detected["dataset_id"], detected["model_set_id"]
    body = {"model_set_id": atlo_id, "subset": "pose", "name": "hips", "sol_max": 190}
    response = client.post(f"/api/v1/datasets/{dataset_id}/refit", json=body)
    assert response.status_code == 202, response.text
    job = wait_for_job(client, response.json()["id"])
    assert job["status"] == "succeeded", job
    result = job["result"]
    assert result["model_set"]["name"] == "hips" and result["model_set"]["version"] == 1
    refit = result["refit"]
    assert refit["provenance"]["window"] == {"sol_max": 190}
    assert refit["provenance"]["job"] == job["id"] and refit["provenance"]["subset"] == "pose"
    assert refit["provenance"]["poses"] == 20
    assert refit["after"]["mean_mm"] < 0.5 * refit["before"]["mean_mm"]
    log = [line["message"] for line in client.get(f"/api/v1/jobs/{job['id']}/log").json()]
    assert any("20 accepted detections of 20 poses to refit" in line for line in log)

    # the new set belongs to the dataset and has its own detect job (for the trend)
    hips_id = result["model_set_id"]
    dataset = client.get(f"/api/v1/datasets/{dataset_id}").json()
    assert hips_id in dataset["model_set_ids"]
    assert wait_for_job(client, result["detect_job_id"])["status"] == "succeeded"
    trend = client.get(
        "/api/v1/trend",
        params={"dataset_id": dataset_id, "model_set_id": [atlo_id, hips_id]},
    )
    assert trend.status_code == 200, trend.text
    panels = trend.json()["panels"]
    assert [p["model_set"]["name"] for p in panels] == ["atlo", "hips"]
    assert panels[1]["summary"]["mean_mm"] < 0.5 * panels[0]["summary"]["mean_mm"]

    # the comparison: the same curated data, both sets, every window
    compare = client.get(
        f"/api/v1/datasets/{dataset_id}/compare",
        params={"model_set_id": [atlo_id, hips_id], "sols_per_bin": 100},
    )
    assert compare.status_code == 200, compare.text
    table = compare.json()["table"]
    assert set(table) == {"atlo v1", "hips v1"}
    recent_before = table["atlo v1"]["recent"]["mean_mm"]
    recent_after = table["hips v1"]["recent"]["mean_mm"]
    assert recent_after < 0.5 * recent_before  # held out: sols after 190
    panels = compare.json()["panels"]
    assert [len(p["bins"]) for p in panels] == [3, 3]


def test_model_set_export_is_a_zip_of_jpl_files_with_provenance(
    client: TestClient, detected: dict[str, Any]
) -> None:
    atlo_id = detected["model_set_id"]
    response = client.get(f"/api/v1/model-sets/{atlo_id}/files/models.zip")
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    names = sorted(archive.namelist())
    assert names == [
        "atlo-v1/half/left.cahvore",
        "atlo-v1/half/right.cahvore",
        "atlo-v1/left.cahvore",
        "atlo-v1/provenance.json",
        "atlo-v1/right.cahvore",
    ]
    rig = mer_rig("merb")
    left = parse_model(archive.read("atlo-v1/left.cahvore").decode())
    np.testing.assert_allclose(left.c, rig.left.c, atol=1e-9)
    provenance = json.loads(archive.read("atlo-v1/provenance.json"))
    assert (provenance["name"], provenance["version"]) == ("atlo", 1)
    missing = client.get("/api/v1/model-sets/999/files/models.zip")
    assert missing.status_code == 404
    assert missing.json()["detail"] == "model set 999 not found"


def test_refit_with_too_few_accepted_detections_is_409(
    client: TestClient, detected: dict[str, Any]
) -> None:
    body = {"model_set_id": detected["model_set_id"], "subset": "all", "sol_max": 20}
    response = client.post(f"/api/v1/datasets/{detected['dataset_id']}/refit", json=body)
    assert response.status_code == 409
    assert response.json()["detail"] == (
        "too few accepted detections to refit: 3 in the window, at least 18 needed for the "
        "18 parameters per camera of subset 'all'"
    )


def test_hips_refit_are_checked(client: TestClient, detected: dict[str, Any]) -> None:
    url = f"/api/v1/datasets/{detected['dataset_id']}/refit"
    body = {"model_set_id": detected["model_set_id"], "weights": "target"}
    response = client.post(url, json=body)
    assert response.status_code == 422
    assert response.json()["detail"] == "weights 'target' need target_m [x, y, z]"
    response = client.post(url, json={"model_set_id": 999})
    assert response.status_code == 404
    assert response.json()["detail"] == "model set 999 not found"
    response = client.post(url, json={**body, "weights": "unity", "subset": "everything"})
    assert response.status_code == 422


def test_refit_and_compare_pages_render_the_forms(
    client: TestClient, detected: dict[str, Any]
) -> None:
    page = client.get("/refit")
    assert page.status_code == 200
    assert 'id="refit-form"' in page.text and "measured-merb" in page.text
    assert "/static/js/refit.js" in page.text
    page = client.get("/compare")
    assert page.status_code == 200
    assert 'id="compare-table"' in page.text and "atlo v1" in page.text
    client.post("/api/v1/logout")
    assert client.get("/compare", follow_redirects=False).status_code == 303


def test_cleaned_dataset_export_carries_the_refit_model_set(
    client: TestClient, detected: dict[str, Any], settings: Any
) -> None:
    dataset_id, atlo_id = detected["dataset_id"], detected["model_set_id"]
    body = {"model_set_id": atlo_id, "subset": "pose", "name": "hips"}
    job = wait_for_job(
        client, client.post(f"/api/v1/datasets/{dataset_id}/refit", json=body).json()["id"]
    )
    hips_id = job["result"]["model_set_id"]
    export = wait_for_job(
        client,
        client.post(f"/api/v1/datasets/{dataset_id}/export", json={"model_set_id": atlo_id}).json()[
            "id"
        ],
    )
    assert export["status"] == "succeeded", export
    folder = read_dataset(Path(settings.data_dir) / export["result"]["folder"] / "dataset")
    assert sorted(folder.model_sets) == ["atlo", "hips"]
    archive = zipfile.ZipFile(
        io.BytesIO(client.get(f"/api/v1/model-sets/{hips_id}/files/models.zip").content)
    )
    stored = parse_model(archive.read("hips-v1/right.cahvore").decode())
    np.testing.assert_allclose(folder.model_sets["hips"].right.a, stored.a, atol=1e-9)
