"""The review queue's length (``X-Total-Count``), counted from the stored ``queued`` flag,
against the queue itself after every kind of write that moves a detection in or out of it."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.models import Detection, Residual, Review
from app.services.detections import QUEUED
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

REVIEWERS = ("ann", "bob", "cyd")


def _queue(client: TestClient, user: str, **params: object) -> tuple[int, list[int]]:
    """(``X-Total-Count``, the ids of the whole queue) of ``user``'s "needs my verdict"."""
    login(client, user)
    page = client.get("/api/v1/detections", params={"queue": True, "limit": 1000, **params})
    assert page.status_code == 200, page.text
    assert "X-Next-Cursor" not in page.headers
    return int(page.headers["X-Total-Count"]), [d["id"] for d in page.json()]


def _assert_counts_match(client: TestClient, **params: object) -> list[int]:
    """Every reviewer's count is the length of their queue; returns those lengths."""
    lengths = []
    for user in REVIEWERS:
        total, ids = _queue(client, user, **params)
        assert total == len(ids), (user, params)
        lengths.append(total)
    return lengths


def _judge(client: TestClient, user: str, detection_id: int, verdict: str = "found") -> int:
    login(client, user)
    response = client.post(f"/api/v1/detections/{detection_id}/reviews", json={"verdict": verdict})
    assert response.status_code == 201, response.text
    version: int = response.json()["version"]
    return version


def test_queue_count_follows_verdicts_undo_policy_adjudication_and_carry_over(
    client: TestClient,
) -> None:
    rows = add_detection_rows(client, poses=8, residual_mm=(12.0, 4.0, 15.0, 2.0, 3.0))
    ids = rows["detection_ids"]
    by_pair = {"dataset_id": rows["dataset_id"], "model_set_id": rows["model_set_id"]}
    for user in REVIEWERS:
        make_user(client, user)
    make_user(client, "lea", role="lead")
    start = _assert_counts_match(client)
    assert start == _assert_counts_match(client, **by_pair) and start[0] > 0

    _judge(client, "ann", ids[0])
    version = _judge(client, "bob", ids[2], "not_found")
    assert _assert_counts_match(client) == [start[0] - 1, start[0] - 1, start[0]]

    login(client, "bob")
    undo = client.post(f"/api/v1/detections/{ids[2]}/reviews/undo", json={"version": version})
    assert undo.status_code == 200, undo.text
    _assert_counts_match(client, **by_pair)

    login(client, "lea")
    policy = client.put(
        f"/api/v1/datasets/{rows['dataset_id']}/review-policy",
        json={"required_verdicts": 3, "review_all": True},
    )
    assert policy.status_code == 200, policy.text
    assert _assert_counts_match(client) == [len(ids) - 1, len(ids), len(ids)]

    _judge(client, "ann", ids[1])
    _judge(client, "bob", ids[1], "not_found")  # disputed, 2 of 3 verdicts: still queued
    assert _assert_counts_match(client) == [len(ids) - 2, len(ids) - 1, len(ids)]
    login(client, "lea")
    settled = client.post(
        f"/api/v1/detections/{ids[1]}/adjudication", json={"verdict": "found", "reason": "sharp"}
    )
    assert settled.status_code < 300, settled.text
    assert _assert_counts_match(client) == [len(ids) - 2, len(ids) - 1, len(ids) - 1]

    # The residual of an accepted detection within the spec, written through the ORM, puts it
    # over the spec: its rank and so its flag change.
    login(client, "lea")
    client.put(
        f"/api/v1/datasets/{rows['dataset_id']}/review-policy",
        json={"required_verdicts": 2, "review_all": False},
    )
    before = _assert_counts_match(client)
    with sessions(client)() as session:
        residual = session.scalars(select(Residual).where(Residual.detection_id == ids[4])).one()
        residual.residual_mm, residual.over_spec = 30.0, True
        session.commit()
    assert _assert_counts_match(client) == [n + 1 for n in before]

    # A second model set of the same poses, its verdicts carried over where it matches.
    _judge(client, "cyd", ids[4])
    _judge(client, "ann", ids[4])
    twins = add_second_model_set(client, ids, [0.0] * len(ids), auto_verdict="rejected")
    with sessions(client)() as session:
        hips = session.get(Detection, twins[0]).model_set_id  # type: ignore[union-attr]
        carried = session.scalars(select(Review).where(Review.detection_id == twins[4])).all()
        assert {r.user_id for r in carried}  # cyd's and ann's verdicts came over
    both = _assert_counts_match(client)
    new = _assert_counts_match(client, model_set_id=hips)
    assert all(n > 0 for n in new) and both == [
        a + b for a, b in zip(new, _assert_counts_match(client, **by_pair), strict=True)
    ]


def test_queue_count_follows_the_detections_the_pipeline_stores(
    client: TestClient, tmp_path: Path
) -> None:
    make_user(client, "ada", role="admin")
    for user in REVIEWERS:
        make_user(client, user)
    login(client, "ada")
    job = ingest(client, write_measured_mission(tmp_path / "ds"))
    dataset_id = job["result"]["dataset_id"]
    atlo = job["result"]["model_sets"][0]["id"]
    assert _assert_counts_match(client) == [0, 0, 0]

    def detect() -> None:
        login(client, "ada")
        started = client.post(f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": atlo})
        assert wait_for_job(client, started.json()["id"])["status"] == "succeeded"

    detect()
    login(client, "ada")
    client.put(
        f"/api/v1/datasets/{dataset_id}/review-policy",
        json={"required_verdicts": 2, "review_all": True},
    )
    stored = _assert_counts_match(client)
    assert stored[0] > 2
    _, queue = _queue(client, "ann")
    for detection_id in queue[:2]:
        _judge(client, "ann", detection_id)
    _judge(client, "bob", queue[0])
    assert _assert_counts_match(client) == [stored[0] - 2, stored[1] - 1, stored[2] - 1]
    detect()  # the same detections stored again over the old rows: verdicts and counts stay
    assert _assert_counts_match(client) == [stored[0] - 2, stored[1] - 1, stored[2] - 1]


def test_queue_count_reads_each_datasets_own_policy(client: TestClient) -> None:
    first = add_detection_rows(client, poses=4, residual_mm=(2.0,))
    second = add_detection_rows(client, poses=4, residual_mm=(2.0,))
    for user in REVIEWERS:
        make_user(client, user)
    make_user(client, "lea", role="lead")
    # Within the spec: only the two rejected detections of each dataset need verdicts.
    assert _assert_counts_match(client) == [4, 4, 4]
    for rows, everything in ((second, True), (first, True), (second, False)):
        login(client, "lea")
        response = client.put(
            f"/api/v1/datasets/{rows['dataset_id']}/review-policy",
            json={"required_verdicts": 2, "review_all": everything},
        )
        assert response.status_code == 200, response.text
    assert _assert_counts_match(client) == [6, 6, 6]
    assert _assert_counts_match(client, dataset_id=first["dataset_id"]) == [4, 4, 4]
    assert _assert_counts_match(client, dataset_id=second["dataset_id"]) == [2, 2, 2]


def test_queue_length_is_kept_until_a_write_and_counted_again_after_it(
    client: TestClient,
) -> None:
    add_detection_rows(client, poses=8, residual_mm=(12.0, 4.0, 15.0, 2.0, 3.0))
    for user in REVIEWERS:
        make_user(client, user)
    first, ids = _queue(client, "ann")
    hits = QUEUED.hits
    again, _ = _queue(client, "ann")
    assert (again, QUEUED.hits) == (first, hits + 1)  # nothing written: the kept length
    # two others' verdicts take a detection out of the queue (the policy asks for two): the
    # kept length is stale now, and ann must see the new one
    _judge(client, "bob", ids[0])
    _judge(client, "cyd", ids[0])
    after, queue = _queue(client, "ann")
    assert after == len(queue) == first - 1
