"""The queue API's paging, its filter checks (422 naming the field), identity and thresholds."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from httpx import Response
from sqlalchemy import event, select

from app.models import Detection, Review
from app.services.detections import QUEUED, shipped_rule
from app.services.suspicion import suspicion_of
from tests.bulk_rows import bulk_dataset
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


def _cursor_pages(client: TestClient, params: dict[str, object]) -> Iterator[Response]:
    cursor = None
    while True:
        page = client.get(
            "/api/v1/detections", params={**params, **({"cursor": cursor} if cursor else {})}
        )
        assert page.status_code == 200, page.text
        yield page
        cursor = page.headers.get("X-Next-Cursor")
        if cursor is None:
            return


def test_queue_pages_by_cursor_in_the_order_of_the_whole_queue(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=7, residual_mm=(12.0, 4.0, 2.0, 15.0))
    review_every_detection(client, rows["dataset_id"])
    make_user(client, "rev")
    login(client, "rev")
    whole = [d["id"] for d in client.get("/api/v1/detections", params={"queue": True}).json()]
    pages = list(_cursor_pages(client, {"queue": True, "limit": 3}))
    assert [len(p.json()) for p in pages] == [3, 3, 1]
    assert pages[0].headers["X-Total-Count"] == "7"
    assert all("X-Total-Count" not in p.headers for p in pages[1:])
    assert [d["id"] for p in pages for d in p.json()] == whole


def test_a_verdict_between_cursor_pages_moves_no_row_of_the_next(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=6, residual_mm=(12.0, 4.0, 2.0))
    review_every_detection(client, rows["dataset_id"])
    make_user(client, "rev")
    login(client, "rev")
    whole = [d["id"] for d in client.get("/api/v1/detections", params={"queue": True}).json()]
    first = client.get("/api/v1/detections", params={"queue": True, "limit": 2})
    for d in first.json():  # judged: they leave "needs my verdict"
        client.post(f"/api/v1/detections/{d['id']}/reviews", json={"verdict": "found"})
    cursor = first.headers["X-Next-Cursor"]
    second = client.get("/api/v1/detections", params={"queue": True, "limit": 2, "cursor": cursor})
    assert [d["id"] for d in second.json()] == whole[2:4]
    # Offset paging, kept for old clients, shifts by the two rows the verdicts took out.
    shifted = client.get("/api/v1/detections", params={"queue": True, "limit": 2, "offset": 2})
    assert [d["id"] for d in shifted.json()] == whole[4:6]


def test_queue_with_a_forged_cursor_is_422(client: TestClient) -> None:
    make_user(client, "rev")
    login(client, "rev")
    response = client.get("/api/v1/detections", params={"cursor": "bm90IGEgY3Vyc29y"})
    assert response.status_code == 422
    assert response.json() == {
        "detail": "filter cursor must be an X-Next-Cursor, got 'bm90IGEgY3Vyc29y'",
        "code": "bad_filter",
    }


def test_a_queue_page_runs_as_many_statements_for_50_rows_as_for_5(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=60, residual_mm=(12.0, 4.0, 2.0, 15.0))
    review_every_detection(client, rows["dataset_id"])
    make_user(client, "ann")
    login(client, "ann")
    for i in rows["detection_ids"]:
        client.post(f"/api/v1/detections/{i}/reviews", json={"verdict": "found"})
    make_user(client, "rev")
    login(client, "rev")
    engine = sessions(client)().get_bind()
    statements: list[str] = []

    def seen(_conn: Any, _cursor: Any, statement: str, *_: Any) -> None:
        if "FROM job" not in statement:  # the job runner polls the same database
            statements.append(statement)

    counts = []
    for limit in (5, 50):
        statements.clear()
        QUEUED.clear()  # the queue's length is kept between requests: count it each time
        event.listen(engine, "before_cursor_execute", seen)
        try:
            page = client.get("/api/v1/detections", params={"queue": True, "limit": limit})
        finally:
            event.remove(engine, "before_cursor_execute", seen)
        assert len(page.json()) == limit
        # Blind: one verdict each, by ann, not shown to rev.
        assert all(d["verdict_count"] == 1 and d["reviews"] is None for d in page.json())
        counts.append(len(statements))
    assert counts[0] == counts[1]


def test_bulk_rows_ranked_by_the_backfill_queue_as_the_ranking_rule_says(
    client: TestClient,
) -> None:
    with sessions(client)() as session:
        bulk = bulk_dataset(session, detections=300, name="ranked", review_share=0.3)
        rank = {}
        for d in session.scalars(select(Detection)):
            s = suspicion_of(
                metrics=d.metrics,
                auto_verdict=d.auto_verdict,
                residual_mm=None if d.residual is None else d.residual.residual_mm,
                over_spec=None if d.residual is None else d.residual.over_spec,
            )
            assert (d.suspicion_tier, d.suspicion_key, d.near_boundary) == (
                s.tier,
                s.key,
                s.near_boundary,
            )
            rank[d.id] = (s.tier, s.key, d.id)
        counts = Counter(session.scalars(select(Review.detection_id)))
        assert all(d.verdict_count == counts[d.id] for d in session.scalars(select(Detection)))
    assert bulk.detections == 300
    make_user(client, "rev")
    login(client, "rev")
    listed = [d["id"] for p in _cursor_pages(client, {"limit": 120}) for d in p.json()]
    assert listed == sorted(rank, key=rank.__getitem__)
