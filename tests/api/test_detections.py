from __future__ import annotations

from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.models import Detection
from tests.factories import add_detection_rows, login, make_user, sessions


def test_queue_orders_most_suspect_first(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=3, residual_mm=(2.0, 12.0, 4.0))
    make_user(client, "rev")
    login(client, "rev")
    found = client.get("/api/v1/detections", params={"dataset_id": rows["dataset_id"]}).json()
    assert [d["residual"]["residual_mm"] for d in found] == [12.0, 4.0, 2.0]
    first = found[0]
    assert first["detected_left"] == [501.0, 400.0]
    assert first["predicted_left"] == [502.0, 401.0]
    assert first["predicted_right"] is None
    assert first["residual"]["over_spec"] is True


def test_queue_drops_what_the_reviewer_judged_and_keeps_it_for_the_next(
    client: TestClient,
) -> None:
    # residuals 12 (over spec), 4 (auto rejected), 2 (auto accepted)
    rows = add_detection_rows(client, poses=3, residual_mm=(12.0, 4.0, 2.0))
    make_user(client, "rev")
    make_user(client, "rev2")
    login(client, "rev")
    for detection_id in rows["detection_ids"]:
        client.post(f"/api/v1/detections/{detection_id}/reviews", json={"verdict": "found"})
    assert client.get("/api/v1/detections", params={"queue": True}).json() == []
    mine = client.get("/api/v1/detections", params={"mine_unreviewed": True}).json()
    assert mine == []
    login(client, "rev2")  # each has one verdict of the two the default policy asks for
    queue = client.get("/api/v1/detections", params={"queue": True}).json()
    assert [d["residual"]["residual_mm"] for d in queue] == [12.0, 4.0, 2.0]


def test_queue_filters_by_sol_and_residual(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=3, residual_mm=(12.0, 4.0, 2.0))
    add_detection_rows(client, poses=2)
    make_user(client, "rev")
    login(client, "rev")
    params = {"dataset_id": rows["dataset_id"], "sol_min": 10, "residual_max_mm": 5.0}
    found = client.get("/api/v1/detections", params=params).json()
    assert [d["residual"]["residual_mm"] for d in found] == [4.0, 2.0]
    assert len(client.get("/api/v1/detections").json()) == 5


def test_score_map_is_served_from_the_data_folder(client: TestClient, settings: Settings) -> None:
    rows = add_detection_rows(client, poses=1)
    scores = np.arange(12, dtype=np.float32).reshape(3, 4)
    folder = Path(settings.data_dir) / "score_maps"
    folder.mkdir(parents=True)
    np.save(folder / "s.npy", scores)
    with sessions(client)() as session:
        session.get_one(
            Detection, rows["detection_ids"][0]
        ).score_map_left_path = "score_maps/s.npy"
        session.commit()
    make_user(client, "rev")
    login(client, "rev")
    detection_id = rows["detection_ids"][0]
    assert client.get(f"/api/v1/detections/{detection_id}").json()["has_score_map_left"]
    served = client.get(f"/api/v1/detections/{detection_id}/score-maps/left").json()
    assert served == scores.tolist()
    missing = client.get(f"/api/v1/detections/{detection_id}/score-maps/right")
    assert missing.status_code == 404
    assert missing.json()["detail"] == f"score map right of detection {detection_id} not found"
