from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from kvres_core.io.dataset import read_dataset
from tests.api.conftest import make_settings
from tests.factories import ingest, login, make_user, wait_for_job, write_v1_dataset


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path, pipeline="tests.api.fake_pipeline:process_pose")


def test_export_writes_accepted_detections_with_provenance(
    client: TestClient, settings: Settings, tmp_path: Path
) -> None:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, write_v1_dataset(tmp_path / "ds", poses=3))
    dataset_id = job["result"]["dataset_id"]
    model_set_id = job["result"]["model_sets"][0]["id"]
    body = {"model_set_id": model_set_id}
    wait_for_job(
        client, client.post(f"/api/v1/datasets/{dataset_id}/detect", json=body).json()["id"]
    )
    detections = client.get("/api/v1/detections", params={"dataset_id": dataset_id}).json()
    assert len(detections) == 3
    # The fake pipeline accepts all three; a reviewer rejects one.
    rejected = detections[0]
    client.post(f"/api/v1/detections/{rejected['id']}/reviews", json={"verdict": "not_found"})

    export = wait_for_job(
        client, client.post(f"/api/v1/datasets/{dataset_id}/export", json=body).json()["id"]
    )
    assert export["status"] == "succeeded", export
    assert export["result"]["rows"] == 2
    assert export["result"]["files"] == [
        "detections.csv",
        "detections.json",
        "dataset/",
        "manifest.json",
    ]

    text = client.get(f"/api/v1/jobs/{export['id']}/files/detections.csv").text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 2
    assert {r["model_set"] for r in rows} == {"atlo v1"}
    assert all(r["auto_verdict"] == "accepted" and r["consensus"] == "unreviewed" for r in rows)
    assert {r["included_as"] for r in rows} == {"automatic"}
    document = client.get(f"/api/v1/jobs/{export['id']}/files/detections.json").json()
    assert document["provenance"]["model_set"]["name"] == "atlo"
    assert document["rows"][0]["detector_config"] == {"detector": "fake"}

    folder = read_dataset(Path(settings.data_dir) / export["result"]["folder"] / "dataset")
    assert len(folder.poses) == 2
    assert len(folder.measurements) == 4
    assert folder.problems == []
    # spec v1.1: the measured normals of the exported detections, with their residual
    exported = Path(settings.data_dir) / export["result"]["folder"] / "dataset"
    with (exported / "orientations.csv").open(encoding="utf-8") as handle:
        normals = list(csv.DictReader(handle))
    assert [tuple(r) for r in normals[:1]] == [
        ("pose_id", "fiducial", "nx", "ny", "nz", "angle_deg")
    ]
    kept = {r["pose_id"] for r in document["rows"]}
    assert {r["pose_id"] for r in normals} == kept
    for r in normals:
        n = [float(r[k]) for k in ("nx", "ny", "nz")]
        assert math.isclose(math.hypot(*n), 1.0)
        assert float(r["angle_deg"]) > 0.0

    missing = client.get(f"/api/v1/jobs/{export['id']}/files/secrets.txt")
    assert missing.status_code == 404
    assert missing.json()["detail"] == f"file 'secrets.txt' of job {export['id']} not found"
