"""No request fails on the size of the data: 300,000 detections (``KVRES_SCALE_DETECTIONS``).

The database is built by bulk inserts (tests/bulk_rows.py); the summary, scoring, trend and
queue endpoints must answer, and no statement they run may bind a number of parameters that
grows with the data (an ``IN (...)`` list of every id fails past the SQLite variable limit).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from tests.bulk_rows import BulkRows, bulk_dataset
from tests.factories import login, make_user, sessions

DETECTIONS = int(os.environ.get("KVRES_SCALE_DETECTIONS", "300000"))
MAX_PARAMETERS = 100


@pytest.fixture
def big(client: TestClient) -> BulkRows:
    with sessions(client)() as session:
        rows = bulk_dataset(session, detections=DETECTIONS, name="big", review_share=0.25)
    make_user(client, "viewer")
    login(client, "viewer")
    return rows


@pytest.fixture
def parameter_counts(client: TestClient) -> Iterator[list[tuple[int, str]]]:
    engine = sessions(client)().get_bind()
    seen: list[tuple[int, str]] = []

    def count(_conn: Any, _cursor: Any, statement: str, parameters: Any, *_: Any) -> None:
        seen.append((len(parameters or ()), statement[:120]))

    event.listen(engine, "before_cursor_execute", count)
    yield seen
    event.remove(engine, "before_cursor_execute", count)


def _ok(client: TestClient, path: str, **params: Any) -> Any:
    response = client.get(path, params=params)
    assert response.status_code == 200, response.text[:500]
    return response.json()


@pytest.mark.slow
def test_summary_scoring_trend_and_queue_answer_at_scale(
    client: TestClient, big: BulkRows, parameter_counts: list[tuple[int, str]]
) -> None:
    (pair,) = [
        p for p in _ok(client, "/api/v1/summary")["pairs"] if p["dataset_id"] == big.dataset_id
    ]
    assert pair["detections"] == DETECTIONS
    assert pair["summary"]["count"] == pair["found"] > 0.9 * DETECTIONS
    assert pair["review"]["queue"] > 0

    scoring = _ok(
        client, f"/api/v1/datasets/{big.dataset_id}/scoring", model_set_id=big.model_set_id
    )
    assert scoring["reviewers"] and scoring["disagreements"]

    params = {"model_set_id": big.model_set_id, "dataset_id": big.dataset_id}
    (panel,) = _ok(client, "/api/v1/trend", **params)["panels"]
    assert panel["binned"] and not panel["points"]
    assert sum(b["count"] for b in panel["bins"]) == pair["summary"]["count"]
    first = panel["bins"][0]
    (narrow,) = _ok(
        client, "/api/v1/trend", **params, sol_min=first["sol_min"], sol_max=first["sol_max"]
    )["panels"]
    assert not narrow["binned"] and len(narrow["points"]) == first["count"]

    queue = _ok(client, "/api/v1/detections", queue="true", mine_unreviewed="true", limit=500)
    assert 0 < len(queue) <= 500

    worst = max(parameter_counts)
    assert worst[0] <= MAX_PARAMETERS, worst
