from __future__ import annotations

from fastapi.testclient import TestClient

from tests.factories import add_detection_rows, login, make_user


def _review(client: TestClient, detection_id: int, verdict: str) -> None:
    response = client.post(f"/api/v1/detections/{detection_id}/reviews", json={"verdict": verdict})
    assert response.status_code == 201, response.text


def test_summary_gives_headline_residuals_and_review_counts(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=3, residual_mm=(12.0, 4.0, 2.0))
    make_user(client, "rev")
    login(client, "rev")
    summary = client.get("/api/v1/summary").json()
    (pair,) = [p for p in summary["pairs"] if p["dataset_id"] == rows["dataset_id"]]
    assert (pair["detections"], pair["found"], pair["accepted"]) == (3, 3, 2)
    assert pair["summary"]["median_mm"] == 4.0
    assert pair["summary"]["mean_mm"] == 6.0
    assert abs(pair["summary"]["frac_over_spec"] - 1 / 3) < 1e-12
    # The default policy asks two verdicts of what is over spec or rejected near the boundary.
    assert pair["review"] == {"queue": 2, "over_spec": 1, "near_boundary": 1, "mine": 2}
    _review(client, rows["detection_ids"][2], "found")  # begun: it now needs a second verdict
    pair = client.get("/api/v1/summary").json()["pairs"][0]
    assert (pair["review"]["queue"], pair["review"]["mine"]) == (3, 2)


def test_trend_panels_hold_points_by_sol_with_review_states(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=3, residual_mm=(12.0, 4.0, 2.0))
    make_user(client, "ann")
    make_user(client, "bob")
    login(client, "ann")
    _review(client, rows["detection_ids"][0], "not_found")
    params = {"model_set_id": rows["model_set_id"], "dataset_id": rows["dataset_id"]}
    trend = client.get("/api/v1/trend", params=params).json()
    assert trend["spec_mm"] == 10.0
    (panel,) = trend["panels"]
    assert [p["sol"] for p in panel["points"]] == [0, 10, 20]
    assert [p["state"] for p in panel["points"]] == ["pending", "unreviewed", "unreviewed"]
    assert [p["auto_rejected"] for p in panel["points"]] == [False, True, False]
    assert panel["summary"]["count"] == 3 and panel["summary"]["median_mm"] == 4.0
    login(client, "bob")  # blind: bob sees that someone reviewed it, not what they said
    panel = client.get("/api/v1/trend", params=params).json()["panels"][0]
    assert panel["points"][0]["state"] == "hidden"
    filtered = client.get("/api/v1/trend", params={**params, "sol_min": 5}).json()["panels"][0]
    assert [p["sol"] for p in filtered["points"]] == [10, 20]


def test_scoring_tables_agreement_and_disagreements(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=4, residual_mm=(12.0, 4.0, 2.0, 3.0))
    ids = rows["detection_ids"]  # auto verdicts: accepted, rejected, accepted, rejected
    for name in ("ann", "bob", "cyd"):
        make_user(client, name)
    login(client, "ann")
    for i, v in zip(ids, ("found", "not_found", "not_found", "found"), strict=True):
        _review(client, i, v)
    login(client, "bob")
    for i, v in zip(ids, ("found", "not_found", "found", "found"), strict=True):
        _review(client, i, v)
    url = f"/api/v1/datasets/{rows['dataset_id']}/scoring"
    report = client.get(url, params={"model_set_id": rows["model_set_id"]}).json()
    total = report["consensus"]["total"]
    assert (total["poses"], total["found_automatic"], total["true_positives"]) == (4, 2, 1)
    assert (total["false_negatives"], total["true_negatives"], total["undecided"]) == (1, 1, 1)
    ann = report["per_reviewer"][0]["total"]
    assert (ann["false_positives"], ann["false_positive_rate"]) == (1, 0.5)
    (pair,) = report["agreement"]["pairs"]
    assert (pair["a"], pair["b"], pair["n_items"]) == ("ann", "bob", 4)
    assert pair["low"] <= pair["kappa"] <= pair["high"]
    (disagreement,) = report["disagreements"]
    assert disagreement["detection_id"] == ids[2]
    assert disagreement["verdicts"] == {"ann": "not_found", "bob": "found"}
    login(client, "cyd")  # never reviewed it: the verdicts stay hidden
    report = client.get(url, params={"model_set_id": rows["model_set_id"]}).json()
    assert report["disagreements"][0]["verdicts"] is None


def test_scoring_with_a_model_set_of_another_dataset_is_422(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=1)
    other = add_detection_rows(client, poses=1)
    make_user(client, "rev")
    login(client, "rev")
    response = client.get(
        f"/api/v1/datasets/{rows['dataset_id']}/scoring",
        params={"model_set_id": other["model_set_id"]},
    )
    assert response.status_code == 422
    assert response.json()["detail"] == (
        f"model set {other['model_set_id']} does not belong to dataset {rows['dataset_id']}"
    )
