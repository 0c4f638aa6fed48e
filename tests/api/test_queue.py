from __future__ import annotations

from fastapi.testclient import TestClient

from app.models import Detection
from app.services.detections import MetricRange, acceptance_margin, shipped_rule
from tests.factories import (
    add_detection_rows,
    login,
    make_user,
    review_every_detection,
    sessions,
)


def _set_metrics(client: TestClient, detection_id: int, **metrics: float) -> None:
    with sessions(client)() as session:
        detection = session.get(Detection, detection_id)
        assert detection is not None
        detection.metrics = metrics
        session.commit()


def test_acceptance_margin_is_the_worst_relative_threshold_distance() -> None:
    rule = shipped_rule()
    assert rule is not None
    limit = rule.thresholds["peak_score"].value
    passing = {  # half a threshold's size on its good side (a threshold may be negative)
        name: t.value + (0.5 if t.sense == "min" else -0.5) * abs(t.value)
        for name, t in rule.thresholds.items()
    }
    assert abs(acceptance_margin(passing, rule) - 0.5) < 1e-12
    assert abs(acceptance_margin({**passing, "peak_score": 0.9 * limit}, rule) + 0.1) < 1e-12
    per_camera = {"peak_score_left": 0.9 * limit, "peak_score_right": 2 * limit}
    assert abs(acceptance_margin(per_camera, rule) + 0.1) < 1e-12  # the worse camera counts
    assert acceptance_margin({"acceptance_margin": -0.3}, rule) == -0.3


def test_queue_orders_over_spec_then_near_boundary_then_far_rejections(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=4, residual_mm=(2.0, 3.0, 12.0, 4.0))
    ids = rows["detection_ids"]  # auto verdicts: accepted, rejected, accepted, rejected
    rule = shipped_rule()
    assert rule is not None
    limit = rule.thresholds["peak_score"].value
    _set_metrics(client, ids[1], peak_score=0.5 * limit)  # far from the boundary
    _set_metrics(client, ids[3], peak_score=0.9 * limit)  # near it
    make_user(client, "rev")
    login(client, "rev")
    queue = client.get("/api/v1/detections", params={"queue": True}).json()
    # The default policy asks for review of what is over spec or rejected near the boundary.
    assert [d["id"] for d in queue] == [ids[2], ids[3]]
    review_every_detection(client, rows["dataset_id"])
    login(client, "rev")
    queue = client.get("/api/v1/detections", params={"queue": True}).json()
    assert [d["id"] for d in queue] == [ids[2], ids[3], ids[1], ids[0]]
    assert queue[0]["queue_reason"] == "over spec, unreviewed"
    assert (
        queue[1]["near_boundary"]
        and queue[1]["queue_reason"] == "rejected near the boundary, unreviewed"
    )
    assert not queue[2]["near_boundary"]


def test_queue_keeps_a_detection_until_it_has_the_required_verdicts(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=3, residual_mm=(12.0, 4.0, 2.0))
    ids = rows["detection_ids"]  # over spec + accepted, rejected (margin unknown), accepted
    make_user(client, "ann")
    make_user(client, "bob")
    login(client, "ann")
    for i in ids:
        client.post(f"/api/v1/detections/{i}/reviews", json={"verdict": "found"})
    assert client.get("/api/v1/detections", params={"queue": True}).json() == []
    login(client, "bob")
    queue = client.get("/api/v1/detections", params={"queue": True}).json()
    # Judged once by ann: bob's queue holds all three (one of two verdicts each), over spec first.
    assert [d["id"] for d in queue] == [ids[0], ids[1], ids[2]]
    assert queue[0]["queue_reason"] == "over spec, 1 of 2 verdicts"
    assert queue[0]["consensus"] == "hidden"  # blind: bob has not judged it
    client.post(f"/api/v1/detections/{ids[0]}/reviews", json={"verdict": "found"})
    queue = client.get("/api/v1/detections", params={"queue": True}).json()
    assert [d["id"] for d in queue] == [ids[1], ids[2]]
    judged = client.get(f"/api/v1/detections/{ids[0]}").json()
    assert judged["consensus"] == "agreed_found"


def test_queue_filters_by_rig_data_set_and_metric_range(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=3)
    other = add_detection_rows(client, poses=2)
    _set_metrics(client, rows["detection_ids"][0], ring_contrast=0.4)
    _set_metrics(client, rows["detection_ids"][1], ring_contrast=0.1)
    make_user(client, "rev")
    login(client, "rev")
    by_rig = client.get("/api/v1/detections", params={"rig_id": other["rig_id"]}).json()
    assert sorted(d["id"] for d in by_rig) == other["detection_ids"]
    ranged = client.get("/api/v1/detections", params={"metric": "ring_contrast:0.2:"}).json()
    assert [d["id"] for d in ranged] == [rows["detection_ids"][0]]
    bad = client.get("/api/v1/detections", params={"metric": "ring_contrast:high"})
    assert bad.status_code == 422
    assert bad.json()["detail"] == "metric range must be 'name:low:high', got 'ring_contrast:high'"


def test_metric_range_parses_open_bounds() -> None:
    assert MetricRange.parse("peak_score:0.2:") == MetricRange("peak_score", 0.2, None)
    assert MetricRange.parse("shift_px::1.5") == MetricRange("shift_px", None, 1.5)
