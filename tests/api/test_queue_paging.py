"""The queue API's paging, its filter checks (422 naming the field), identity and thresholds."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.models import Detection
from app.services.detections import shipped_rule
from tests.factories import (
    add_detection_rows,
    login,
    make_user,
    review_every_detection,
    sessions,
)


def test_queue_pages_cover_the_whole_queue_with_its_total(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=7, residual_mm=(12.0, 4.0, 2.0, 15.0))
    review_every_detection(client, rows["dataset_id"])
    make_user(client, "rev")
    login(client, "rev")
    whole = client.get("/api/v1/detections", params={"queue": True}).json()
    seen = []
    for offset in range(0, 7, 3):
        page = client.get(
            "/api/v1/detections", params={"queue": True, "offset": offset, "limit": 3}
        )
        assert page.status_code == 200
        assert page.headers["X-Total-Count"] == "7"
        seen += [d["id"] for d in page.json()]
    assert seen == [d["id"] for d in whole]
    assert sorted(seen) == sorted(rows["detection_ids"])
    third = seen[2]
    position = client.get(
        "/api/v1/detections/position", params={"queue": True, "detection_id": third}
    ).json()
    assert position == {"detection_id": third, "index": 2, "total": 7}
    outside = client.get(
        "/api/v1/detections/position", params={"sol_min": 1000, "detection_id": third}
    ).json()
    assert (outside["index"], outside["total"]) == (-1, 0)


@pytest.mark.parametrize(
    ("params", "detail"),
    [
        ({"sol_min": 300, "sol_max": 100}, "filter sol_min must not exceed sol_max (100), got 300"),
        ({"sol_min": -1}, "filter sol_min must be a number >= 0, got -1"),
        (
            {"residual_min_mm": 5, "residual_max_mm": 2},
            "filter residual_min_mm must not exceed residual_max_mm (2), got 5.0",
        ),
        ({"resolution": "quarter"}, "filter resolution must be one of full, half, got 'quarter'"),
        (
            {"metric": "peak_scor:0.1:"},
            "filter metric must name a detection metric (e.g. peak_score), got 'peak_scor'",
        ),
        (
            {"metric": "peak_score:0.5:0.1"},
            "filter metric peak_score: the low bound must not exceed the high bound, got 0.5",
        ),
    ],
)
def test_queue_with_a_bad_filter_is_422_naming_the_field(
    client: TestClient, params: dict[str, object], detail: str
) -> None:
    add_detection_rows(client, poses=2)
    make_user(client, "rev")
    login(client, "rev")
    response = client.get("/api/v1/detections", params=params)
    assert response.status_code == 422
    assert response.json() == {"detail": detail, "code": "bad_filter"}


def test_queue_limit_out_of_range_is_422(client: TestClient) -> None:
    make_user(client, "rev")
    login(client, "rev")
    response = client.get("/api/v1/detections", params={"limit": 5000})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["query", "limit"]


def test_detection_names_rig_dataset_model_set_and_the_failing_rules(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=2)
    rule = shipped_rule()
    assert rule is not None
    limit = rule.thresholds["peak_score"].value
    rejected = rows["detection_ids"][1]
    with sessions(client)() as session:
        detection = session.get(Detection, rejected)
        assert detection is not None
        detection.metrics = {"peak_score_left": 0.5 * limit, "peak_score_right": 2 * limit}
        session.commit()
    make_user(client, "rev")
    login(client, "rev")
    d = client.get(f"/api/v1/detections/{rejected}").json()
    assert d["rig"].startswith("rig") and d["dataset"].startswith("ds")
    assert (d["model_set"], d["model_set_version"]) == ("atlo", 1)
    checks = {(c["name"], c["side"]): c for c in d["checks"]}
    assert checks[("peak_score", "left")]["passes"] is False
    assert checks[("peak_score", "right")]["passes"] is True
    assert checks[("peak_score", "left")]["threshold"] == limit
    assert d["rejected_by"] == [f"peak_score (left) is {0.5 * limit:.3g}, needs >= {limit:.3g}"]
    accepted = client.get(f"/api/v1/detections/{rows['detection_ids'][0]}").json()
    assert accepted["rejected_by"] == []
