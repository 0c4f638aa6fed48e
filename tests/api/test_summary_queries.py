"""The dashboard summary from aggregate queries gives what the per-detection listing gave.

``_listed_pair`` is the summary as it was computed from the queue listing (every detection
loaded, figures in Python); the aggregate queries must agree with it on a varied database.
"""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, select
from sqlalchemy.orm import Session

from app.models import Adjudication, Dataset, ReviewPolicy, User
from app.services.detections import (
    BOUNDARY_FRACTION,
    QueueFilter,
    acceptance_margin,
    list_detections,
    shipped_rule,
)
from app.services.summary import dashboard_summary
from kvres_core.geometry.residuals import summarize
from tests.bulk_rows import bulk_dataset
from tests.factories import login, make_user, sessions


def _listed_pair(
    session: Session, dataset_id: int, model_set_id: int, user: User
) -> dict[str, Any]:
    spec_mm = session.get(Dataset, dataset_id).spec_mm  # type: ignore[union-attr]
    base = QueueFilter(dataset_id=dataset_id, model_set_id=model_set_id)
    detections = list_detections(session=session, filters=base, limit=10**9)
    residual_mm = [d.residual.residual_mm for d in detections if d.residual is not None]
    queue = list_detections(
        session=session, filters=QueueFilter(**{**base.__dict__, "needs_review": True}), limit=10**9
    )
    mine = list_detections(
        session=session,
        filters=QueueFilter(**{**base.__dict__, "needs_review": True, "unreviewed_by": user.id}),
        limit=10**9,
    )
    near = 0
    for d in queue:
        margin = acceptance_margin(d.metrics or {}, shipped_rule())
        if d.auto_verdict == "rejected" and (margin is None or margin >= -BOUNDARY_FRACTION):
            near += 1
    return {
        "detections": len(detections),
        "found": sum(1 for d in detections if d.ok),
        "accepted": sum(1 for d in detections if d.auto_verdict == "accepted"),
        "summary": summarize(residual_mm, spec_mm=spec_mm),
        "review": {
            "queue": len(queue),
            "over_spec": sum(1 for d in queue if d.residual is not None and d.residual.over_spec),
            "near_boundary": near,
            "mine": len(mine),
        },
    }


def _seed(client: TestClient) -> tuple[list[Any], list[int]]:
    with sessions(client)() as session:
        first = bulk_dataset(session, detections=701, name="even", seed=1)
        second = bulk_dataset(session, detections=400, name="policy", reviewers=2, seed=2)
        session.add(
            ReviewPolicy(dataset_id=second.dataset_id, required_verdicts=1, review_all=True)
        )
        lead = first.reviewer_ids[0]
        for detection_id in (1, 5, 9):
            session.add(
                Adjudication(detection_id=detection_id, user_id=lead, verdict="found", reason="x")
            )
        session.commit()
        return [first, second], [*first.reviewer_ids, *second.reviewer_ids]


@pytest.mark.parametrize("viewer", [0, 4])
def test_aggregate_summary_matches_the_listing(client: TestClient, viewer: int) -> None:
    pairs, user_ids = _seed(client)
    with sessions(client)() as session:
        user = session.get(User, user_ids[viewer])
        assert user is not None
        out = {p["dataset_id"]: p for p in dashboard_summary(session=session, user=user)["pairs"]}
        for rows in pairs:
            expected = _listed_pair(session, rows.dataset_id, rows.model_set_id, user)
            got = out[rows.dataset_id]
            assert got["review"] == expected["review"]
            assert got["review"]["queue"] >= got["review"]["mine"] > 0
            assert got["review"]["near_boundary"] > 0 and got["review"]["over_spec"] > 0
            assert (got["detections"], got["found"], got["accepted"]) == (
                expected["detections"],
                expected["found"],
                expected["accepted"],
            )
            assert got["summary"]["count"] == expected["summary"]["count"]
            for key in ("mean_mm", "median_mm", "std_mm", "p95_mm", "frac_over_spec"):
                assert got["summary"][key] == pytest.approx(expected["summary"][key], rel=1e-12)


def test_summary_query_count_does_not_grow_with_the_detections(client: TestClient) -> None:
    _seed(client)
    engine = sessions(client)().get_bind()
    statements: list[tuple[int, str]] = []

    def count(*args: Any) -> None:
        statements.append((len(args[3] or ()), str(args[2])))

    with sessions(client)() as session:
        user = session.scalars(select(User)).first()
        assert user is not None
        event.listen(engine, "before_cursor_execute", count)
        try:
            dashboard_summary(session=session, user=user)
        finally:
            event.remove(engine, "before_cursor_execute", count)
    # Catalogue queries plus a fixed number per pair, for 1,101 detections in two pairs.
    assert len(statements) < 30, len(statements)
    # No parameter list that grows with the data (an IN of every id).
    assert max(statements)[0] <= 10, max(statements)


def test_trend_bins_above_max_points_and_narrows_to_raw_points(client: TestClient) -> None:
    (rows, _), _ = _seed(client)
    make_user(client, "viewer")
    login(client, "viewer")
    params = {"model_set_id": rows.model_set_id, "dataset_id": rows.dataset_id}
    raw = client.get("/api/v1/trend", params={**params, "max_points": 1000}).json()["panels"][0]
    assert not raw["binned"] and not raw["bins"]
    binned = client.get("/api/v1/trend", params={**params, "max_points": 100}).json()["panels"][0]
    assert binned["binned"] and not binned["points"]
    assert binned["summary"] == raw["summary"]
    assert sum(b["count"] for b in binned["bins"]) == len(raw["points"])
    for b in binned["bins"][:3]:
        inside = [p for p in raw["points"] if b["sol_min"] <= p["sol"] <= b["sol_max"]]
        assert b["count"] == len(inside)
        assert b["max_mm"] == max(p["residual_mm"] for p in inside)
        assert b["over_spec"] == sum(p["residual_mm"] > 10.0 for p in inside)
    b = binned["bins"][0]
    narrow = client.get(
        "/api/v1/trend",
        params={**params, "max_points": 100, "sol_min": b["sol_min"], "sol_max": b["sol_max"]},
    ).json()["panels"][0]
    assert not narrow["binned"]
    assert narrow["points"] == [p for p in raw["points"] if p["sol"] <= b["sol_max"]]
    too_few = client.get("/api/v1/trend", params={**params, "max_points": 5})
    assert too_few.status_code == 422
