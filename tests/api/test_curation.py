"""The curation loop through the API: policy, consensus, adjudication, curated export, audit.

Two reviewers (ann, bob) judge blind, a lead (lea) settles what they disagree on; the export
holds only what they agreed on (or the lead settled) and says so in its manifest.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.core.config import Settings
from app.models import AuditEvent, User
from app.services.audit import AuditLocked
from app.services.consensus import consensus_state
from tests.api.conftest import make_settings
from tests.factories import ingest, login, make_user, sessions, wait_for_job, write_v1_dataset


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path, pipeline="tests.api.fake_pipeline:process_pose")


@pytest.fixture
def detected(client: TestClient, tmp_path: Path) -> dict[str, Any]:
    """Three auto-accepted detections (fake pipeline); users ada (admin), lea (lead), ann, bob."""
    make_user(client, "ada", role="admin")
    make_user(client, "lea", role="lead")
    make_user(client, "ann")
    make_user(client, "bob")
    login(client, "ada")
    job = ingest(client, write_v1_dataset(tmp_path / "ds", poses=3))
    dataset_id = job["result"]["dataset_id"]
    model_set_id = job["result"]["model_sets"][0]["id"]
    detect = client.post(
        f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    )
    assert wait_for_job(client, detect.json()["id"])["status"] == "succeeded"
    ids = [
        d["id"] for d in client.get("/api/v1/detections", params={"dataset_id": dataset_id}).json()
    ]
    return {"dataset_id": dataset_id, "model_set_id": model_set_id, "ids": sorted(ids)}


def _judge(
    client: TestClient, user: str, detection_id: int, verdict: str, comment: str = ""
) -> None:
    login(client, user)
    response = client.post(
        f"/api/v1/detections/{detection_id}/reviews", json={"verdict": verdict, "comment": comment}
    )
    assert response.status_code == 201, response.text


def _export(client: TestClient, detected: dict[str, Any]) -> dict[str, Any]:
    response = client.post(
        f"/api/v1/datasets/{detected['dataset_id']}/export",
        json={"model_set_id": detected["model_set_id"]},
    )
    job = wait_for_job(client, response.json()["id"])
    assert job["status"] == "succeeded", job
    return job


def _exported_ids(client: TestClient, job: dict[str, Any]) -> set[int]:
    document = client.get(f"/api/v1/jobs/{job['id']}/files/detections.json").json()
    return {int(r["detection_id"]) for r in document["rows"]}


@pytest.mark.parametrize(
    ("verdicts", "required", "adjudicated", "state"),
    [
        ([], 2, None, "unreviewed"),
        (["found"], 2, None, "pending"),
        (["found", "not_found"], 2, None, "disputed"),
        (["found", "not_found"], 3, None, "disputed"),
        (["found", "found"], 2, None, "agreed_found"),
        (["not_found", "not_found", "unsure"], 2, None, "agreed_not_found"),
        (["unsure", "unsure"], 2, None, "unsure"),
        (["found", "unsure"], 2, None, "unsure"),
        (["found"], 1, None, "agreed_found"),
        (["found", "not_found"], 2, "found", "adjudicated_found"),
    ],
)
def test_consensus_state_follows_its_definition(
    verdicts: list[str], required: int, adjudicated: str | None, state: str
) -> None:
    assert consensus_state(verdicts, required=required, adjudicated=adjudicated) == state


def test_disputed_detection_is_adjudicated_then_exported_as_adjudicated(
    client: TestClient, detected: dict[str, Any]
) -> None:
    agreed, disputed, untouched = detected["ids"]
    for user in ("ann", "bob"):
        _judge(client, user, agreed, "found")
    _judge(client, "ann", disputed, "found", "rings centred")
    _judge(client, "bob", disputed, "not_found", "that is the turret edge")
    assert client.get(f"/api/v1/detections/{disputed}").json()["consensus"] == "disputed"

    login(client, "lea")
    queue = client.get("/api/v1/adjudication", params={"dataset_id": detected["dataset_id"]}).json()
    assert [item["detection"]["id"] for item in queue] == [disputed]
    shown = {(r["reviewer"], r["verdict"], r["comment"]) for r in queue[0]["detection"]["reviews"]}
    assert shown == {
        ("ann", "found", "rings centred"),
        ("bob", "not_found", "that is the turret edge"),
    }
    assert [h["verdict"] for h in queue[0]["history"]] == ["found", "not_found"]

    before = _export(client, detected)
    assert _exported_ids(client, before) == {agreed, untouched}
    assert before["result"]["counts"]["disputed"] == {"included": 0, "excluded": 1}

    response = client.post(
        f"/api/v1/detections/{disputed}/adjudication",
        json={"verdict": "found", "reason": "both rings visible at 4x zoom"},
    )
    assert response.status_code == 201, response.text
    assert (response.json()["lead"], response.json()["active"]) == ("lea", True)
    assert client.get(f"/api/v1/detections/{disputed}").json()["consensus"] == "adjudicated_found"
    assert (
        client.get("/api/v1/adjudication", params={"dataset_id": detected["dataset_id"]}).json()
        == []
    )

    after = _export(client, detected)
    assert _exported_ids(client, after) == {agreed, disputed, untouched}
    manifest = client.get(f"/api/v1/jobs/{after['id']}/files/manifest.json").json()
    assert manifest["counts"]["adjudicated_found"] == {"included": 1, "excluded": 0}
    assert manifest["counts"]["agreed_found"] == {"included": 1, "excluded": 0}
    assert manifest["included_by"] == {"agreed_found": 1, "adjudicated_found": 1, "automatic": 1}
    assert manifest["reviewers"] == ["ann", "bob"] and manifest["leads"] == ["lea"]
    assert manifest["policy"]["required_verdicts"] == 2
    assert manifest["acceptance_rule"] == {"name": "mbcp-v1", "version": 1}
    assert manifest["model_set"]["id"] == detected["model_set_id"]
    rows = json.loads(client.get(f"/api/v1/jobs/{after['id']}/files/detections.json").text)["rows"]
    assert {r["detection_id"]: r["included_as"] for r in rows}[disputed] == "adjudicated_found"


def test_reviewer_cannot_adjudicate(client: TestClient, detected: dict[str, Any]) -> None:
    disputed = detected["ids"][0]
    _judge(client, "ann", disputed, "found")
    _judge(client, "bob", disputed, "not_found")
    response = client.post(
        f"/api/v1/detections/{disputed}/adjudication", json={"verdict": "found", "reason": "mine"}
    )
    assert response.status_code == 403
    assert response.json()["detail"] == (
        f"POST /api/v1/detections/{disputed}/adjudication needs the lead or admin role"
    )
    queue = client.get("/api/v1/adjudication")
    assert queue.status_code == 403
    assert queue.json()["detail"] == "GET /api/v1/adjudication needs the lead or admin role"


def test_adjudicating_an_agreed_detection_is_409(
    client: TestClient, detected: dict[str, Any]
) -> None:
    agreed = detected["ids"][0]
    for user in ("ann", "bob"):
        _judge(client, user, agreed, "found")
    login(client, "lea")
    response = client.post(
        f"/api/v1/detections/{agreed}/adjudication", json={"verdict": "not_found", "reason": "no"}
    )
    assert response.status_code == 409
    assert response.json()["detail"] == (
        f"detection {agreed} is agreed_found; only disputed or unsure detections (or adjudicated "
        "ones, again) can be adjudicated"
    )


def test_a_changed_verdict_reopens_the_adjudication(
    client: TestClient, detected: dict[str, Any]
) -> None:
    disputed = detected["ids"][1]
    _judge(client, "ann", disputed, "found")
    _judge(client, "bob", disputed, "not_found")
    login(client, "lea")
    client.post(
        f"/api/v1/detections/{disputed}/adjudication", json={"verdict": "found", "reason": "clear"}
    )
    _judge(client, "bob", disputed, "not_found", "same verdict, new comment")  # no change
    assert client.get(f"/api/v1/detections/{disputed}").json()["consensus"] == "adjudicated_found"
    _judge(client, "ann", disputed, "unsure")  # a change: open again, back to the lead
    detection = client.get(f"/api/v1/detections/{disputed}").json()
    assert detection["consensus"] == "unsure"
    login(client, "lea")
    queue = client.get("/api/v1/adjudication", params={"dataset_id": detected["dataset_id"]})
    assert [item["detection"]["id"] for item in queue.json()] == [disputed]
    history = client.get(f"/api/v1/detections/{disputed}/adjudication").json()
    assert [(a["verdict"], a["active"], a["reopened_at"] is not None) for a in history] == [
        ("found", False, True)
    ]
    actions = [e["action"] for e in client.get(f"/api/v1/detections/{disputed}/audit").json()]
    assert actions == ["review", "review", "adjudicate", "review", "review", "reopen"]


def test_policy_is_set_by_a_lead_recomputes_consensus_and_is_audited(
    client: TestClient, detected: dict[str, Any]
) -> None:
    one = detected["ids"][0]
    _judge(client, "ann", one, "found")
    assert client.get(f"/api/v1/detections/{one}").json()["consensus"] == "pending"
    url = f"/api/v1/datasets/{detected['dataset_id']}/review-policy"
    refused = client.put(url, json={"required_verdicts": 1})
    assert refused.status_code == 403
    assert refused.json()["detail"] == f"PUT {url} needs the lead or admin role"
    assert client.get(url).json()["required_verdicts"] == 2
    login(client, "lea")
    response = client.put(url, json={"required_verdicts": 1, "review_all": True})
    assert response.status_code == 200, response.text
    assert response.json()["review_all"] is True
    assert client.get(f"/api/v1/detections/{one}").json()["consensus"] == "agreed_found"
    bad = client.put(url, json={"required_verdicts": 0})
    assert bad.status_code == 422
    events = client.get(f"/api/v1/datasets/{detected['dataset_id']}/audit").json()
    policy = [e for e in events if e["action"] == "policy"]
    assert len(policy) == 1 and policy[0]["username"] == "lea"
    assert policy[0]["detail"]["before"]["required_verdicts"] == 2
    assert policy[0]["detail"]["after"]["required_verdicts"] == 1


def test_export_manifest_hashes_match_its_files(
    client: TestClient, detected: dict[str, Any], settings: Settings
) -> None:
    login(client, "ada")
    job = _export(client, detected)
    folder = Path(settings.data_dir) / job["result"]["folder"]
    manifest = json.loads((folder / "manifest.json").read_text())
    on_disk = sorted(
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if p.is_file() and p.name != "manifest.json"
    )
    assert sorted(manifest["files"]) == on_disk
    assert "detections.csv" in on_disk and "dataset/measurements.csv" in on_disk
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest
    served = client.get(f"/api/v1/jobs/{job['id']}/files/detections.csv").content
    assert hashlib.sha256(served).hexdigest() == manifest["files"]["detections.csv"]
    assert manifest["code_version"] and manifest["created_at"]
    audit = client.get(f"/api/v1/datasets/{detected['dataset_id']}/audit").json()
    assert [e["detail"]["job_id"] for e in audit if e["action"] == "export"] == [job["id"]]


def test_a_reviewers_export_does_not_reveal_another_reviewers_verdict(
    client: TestClient, detected: dict[str, Any]
) -> None:
    first, second, _ = detected["ids"]
    _judge(client, "ann", first, "found", "ann's secret")
    _judge(client, "ann", second, "found")
    _judge(client, "bob", second, "found")
    job = _export(client, detected)  # made by bob, who judged only the second
    rows = {r["detection_id"]: r for r in _rows_of(client, job)}
    assert rows[first]["reviews"] is None and rows[first]["consensus"] == "hidden"
    assert {r["reviewer"] for r in rows[second]["reviews"]} == {"ann", "bob"}
    text = client.get(f"/api/v1/jobs/{job['id']}/files/detections.csv").text
    by_pose = {r["pose_id"]: r for r in csv.DictReader(io.StringIO(text))}
    assert "ann's secret" not in text
    assert sorted(r["reviews"] for r in by_pose.values()).count("hidden") == 1
    login(client, "ann")  # another reviewer may not read bob's export's files
    refused = client.get(f"/api/v1/jobs/{job['id']}/files/detections.json")
    assert refused.status_code == 403
    assert refused.json()["detail"] == (
        f"the files of job {job['id']} are for its creator, leads and admins (blind review)"
    )
    login(client, "bob")
    assert client.get(f"/api/v1/detections/{first}/audit").json() == []


def _rows_of(client: TestClient, job: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = client.get(
        f"/api/v1/jobs/{job['id']}/files/detections.json"
    ).json()["rows"]
    return rows


def test_audit_history_is_append_only(client: TestClient, detected: dict[str, Any]) -> None:
    _judge(client, "ann", detected["ids"][0], "found")
    with sessions(client)() as session:
        event = session.scalars(select(AuditEvent)).first()
        assert event is not None and event.action == "review"
        event.detail = {"verdict": "not_found"}
        with pytest.raises(AuditLocked, match="append-only"):
            session.flush()
        session.rollback()
        event = session.scalars(select(AuditEvent)).one()
        session.delete(event)
        with pytest.raises(AuditLocked, match="append-only"):
            session.flush()


def test_scoring_counts_the_adjudication_as_the_manual_verdict(
    client: TestClient, detected: dict[str, Any]
) -> None:
    disputed = detected["ids"][0]
    _judge(client, "ann", disputed, "found")
    _judge(client, "bob", disputed, "not_found")
    url = f"/api/v1/datasets/{detected['dataset_id']}/scoring"
    params = {"model_set_id": detected["model_set_id"]}
    login(client, "lea")
    report = client.get(url, params=params).json()
    assert report["consensus"]["total"]["undecided"] == 1
    (row,) = report["disagreements"]
    assert row["state"] == "disputed"
    assert row["adjudication_url"] == (
        f"/adjudication?dataset_id={detected['dataset_id']}"
        f"&model_set_id={detected['model_set_id']}&detection={disputed}"
    )
    client.post(
        f"/api/v1/detections/{disputed}/adjudication",
        json={"verdict": "not_found", "reason": "the turret edge, not the plate"},
    )
    total = client.get(url, params=params).json()["consensus"]["total"]
    # Accepted by the detector, settled as not found: a false positive now, not undecided.
    assert (total["undecided"], total["false_positives"], total["found_manual"]) == (0, 1, 0)
    login(client, "ann")  # ann judged it: she sees the state, but no link (not a lead)
    (row,) = client.get(url, params=params).json()["disagreements"]
    assert row["state"] == "adjudicated_not_found" and row["adjudication_url"] is None


def test_trend_colours_disputed_as_disputed_and_hides_it_from_the_blind(
    client: TestClient, detected: dict[str, Any]
) -> None:
    disputed, agreed, _ = detected["ids"]
    _judge(client, "ann", disputed, "found")
    _judge(client, "bob", disputed, "not_found")
    _judge(client, "ann", agreed, "found")
    _judge(client, "bob", agreed, "found")
    params = {"model_set_id": detected["model_set_id"], "dataset_id": detected["dataset_id"]}
    login(client, "lea")
    points = client.get("/api/v1/trend", params=params).json()["panels"][0]["points"]
    states = {p["detection_id"]: p["state"] for p in points}
    assert states == {
        disputed: "disputed",
        agreed: "agreed_found",
        detected["ids"][2]: "unreviewed",
    }
    make_user(client, "cyd")
    login(client, "cyd")
    points = client.get("/api/v1/trend", params=params).json()["panels"][0]["points"]
    assert {p["state"] for p in points if p["detection_id"] != detected["ids"][2]} == {"hidden"}


def test_an_admin_makes_a_reviewer_a_lead_who_may_then_adjudicate(
    client: TestClient, detected: dict[str, Any]
) -> None:
    disputed = detected["ids"][0]
    _judge(client, "ann", disputed, "found")
    _judge(client, "bob", disputed, "not_found")
    make_user(client, "cyd")
    with sessions(client)() as session:
        cyd = session.scalars(select(User).where(User.username == "cyd")).one().id
    login(client, "bob")
    refused = client.put(f"/api/v1/users/{cyd}/role", json={"role": "lead"})
    assert refused.status_code == 403
    login(client, "ada")
    response = client.put(f"/api/v1/users/{cyd}/role", json={"role": "lead"})
    assert response.status_code == 200 and response.json()["role"] == "lead"
    login(client, "cyd")
    settled = client.post(
        f"/api/v1/detections/{disputed}/adjudication", json={"verdict": "found", "reason": "ok"}
    )
    assert settled.status_code == 201, settled.text


def test_a_detection_both_reviewers_doubt_stays_out_until_settled(
    client: TestClient, detected: dict[str, Any]
) -> None:
    doubted = detected["ids"][1]  # auto-accepted, within spec: automatic acceptance would do
    _judge(client, "ann", doubted, "unsure")
    _judge(client, "bob", doubted, "unsure")
    login(client, "lea")
    assert client.get(f"/api/v1/detections/{doubted}").json()["consensus"] == "unsure"
    job = _export(client, detected)
    assert doubted not in _exported_ids(client, job)
    assert job["result"]["counts"]["unsure"] == {"included": 0, "excluded": 1}
    client.post(
        f"/api/v1/detections/{doubted}/adjudication",
        json={"verdict": "found", "reason": "checked at full resolution"},
    )
    assert doubted in _exported_ids(client, _export(client, detected))
