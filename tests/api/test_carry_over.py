"""Verdicts follow the pose: they carry over to another model set's detection of the same
pose within 0.5 px in both images, and not beyond; after a refit, judged poses stay judged."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.models import Detection
from app.services.carry_over import CARRY_TOLERANCE_PX
from tests.api.test_refit import write_measured_mission
from tests.factories import (
    add_detection_rows,
    add_second_model_set,
    ingest,
    login,
    make_user,
    sessions,
    wait_for_job,
)


def _judge(client: TestClient, user: str, detection_id: int, verdict: str) -> None:
    login(client, user)
    response = client.post(f"/api/v1/detections/{detection_id}/reviews", json={"verdict": verdict})
    assert response.status_code == 201, response.text


def test_verdicts_carry_over_within_the_tolerance_only(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=2, residual_mm=(12.0, 14.0))
    make_user(client, "ann")
    make_user(client, "bob")
    for user in ("ann", "bob"):
        for detection_id in rows["detection_ids"]:
            _judge(client, user, detection_id, "found")
    assert CARRY_TOLERANCE_PX == 0.5
    near, far = add_second_model_set(client, rows["detection_ids"][:2], [0.45, 0.7])

    carried = client.get(f"/api/v1/detections/{near}").json()
    assert carried["consensus"] == "agreed_found"
    assert {(r["reviewer"], r["carried_from_detection_id"]) for r in carried["reviews"]} == {
        ("ann", rows["detection_ids"][0]),
        ("bob", rows["detection_ids"][0]),
    }
    assert carried["queue_reason"].endswith(
        f"verdicts carried over from detection {rows['detection_ids'][0]}"
    )
    new = client.get(f"/api/v1/detections/{far}").json()
    assert new["consensus"] == "unreviewed" and new["reviews"] is None
    queue = client.get("/api/v1/detections", params={"queue": True}).json()
    # Rejected (its margin unknown), and its pose's verdicts are 0.7 px off: new work.
    assert [d["id"] for d in queue] == [far]
    assert queue[0]["queue_reason"] == (
        "rejected near the boundary, unreviewed, new work: the judged detection "
        f"{rows['detection_ids'][1]} (atlo v1) of this pose is 0.70 px away, "
        "over the 0.5 px tolerance"
    )
    audit = client.get(f"/api/v1/detections/{near}/audit").json()
    assert [(e["action"], e["detail"]["distance_px"]) for e in audit] == [("carry_over", 0.45)]


def test_a_reviewers_own_verdict_replaces_the_carried_one(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=1, residual_mm=(12.0,))
    make_user(client, "ann")
    _judge(client, "ann", rows["detection_ids"][0], "found")
    (near,) = add_second_model_set(client, rows["detection_ids"][:1], [0.1])
    _judge(client, "ann", near, "not_found")
    review = client.get(f"/api/v1/detections/{near}/reviews").json()
    assert [(r["verdict"], r["carried_from_detection_id"]) for r in review] == [("not_found", None)]


def test_verdicts_carry_over_to_the_refit_sets_detections(
    client: TestClient, tmp_path: Path
) -> None:
    make_user(client, "ada", role="admin")
    make_user(client, "lea", role="lead")
    make_user(client, "ann")
    make_user(client, "bob")
    login(client, "ada")
    job = ingest(client, write_measured_mission(tmp_path / "ds"))
    dataset_id = job["result"]["dataset_id"]
    atlo = job["result"]["model_sets"][0]["id"]
    detect = client.post(f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": atlo})
    assert wait_for_job(client, detect.json()["id"])["status"] == "succeeded"
    judged = [
        d["id"]
        for d in client.get(
            "/api/v1/detections", params={"dataset_id": dataset_id, "limit": 3}
        ).json()
    ]
    for user, verdicts in (("ann", ["found", "found", "found"]), ("bob", ["found", "not_found"])):
        for detection_id, verdict in zip(judged, verdicts, strict=False):
            _judge(client, user, detection_id, verdict)
    login(client, "lea")
    client.post(
        f"/api/v1/detections/{judged[1]}/adjudication",
        json={"verdict": "found", "reason": "plate edge sharp"},
    )
    export = client.post(f"/api/v1/datasets/{dataset_id}/export", json={"model_set_id": atlo})
    export_job = wait_for_job(client, export.json()["id"])
    refit = client.post(
        f"/api/v1/datasets/{dataset_id}/refit",
        json={"model_set_id": atlo, "subset": "pose", "name": "hips"},
    )
    assert refit.status_code == 202, refit.text
    refit_job = wait_for_job(client, refit.json()["id"], timeout_s=120)
    assert refit_job["status"] == "succeeded", refit_job
    result = refit_job["result"]
    assert result["export_job_id"] == export_job["id"]
    assert result["manifest"]["selection_sha256"] == export_job["result"]["selection_sha256"]
    assert wait_for_job(client, result["detect_job_id"], timeout_s=120)["status"] == "succeeded"

    hips = result["model_set_id"]
    with sessions(client)() as session:
        twin_of = {
            old: session.scalar(
                select(Detection.id).where(
                    Detection.model_set_id == hips,
                    Detection.pose_id
                    == select(Detection.pose_id).where(Detection.id == old).scalar_subquery(),
                )
            )
            for old in judged
        }
    states = [client.get(f"/api/v1/detections/{twin_of[d]}").json() for d in judged]
    assert [s["consensus"] for s in states] == ["agreed_found", "adjudicated_found", "pending"]
    assert all(
        r["carried_from_detection_id"] == d
        for s, d in zip(states, judged, strict=True)
        for r in s["reviews"]
    )
    login(client, "bob")  # the pending one lacks bob's verdict: it stays in his queue
    queue = [
        d["id"]
        for d in client.get(
            "/api/v1/detections", params={"queue": True, "model_set_id": hips, "limit": 1000}
        ).json()
    ]
    assert twin_of[judged[2]] in queue
    assert twin_of[judged[0]] not in queue and twin_of[judged[1]] not in queue
