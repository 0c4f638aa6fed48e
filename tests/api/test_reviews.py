from __future__ import annotations

import threading
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.core.security import CSRF_HEADER
from app.models import Review, ReviewEvent
from tests.factories import add_detection_rows, login, make_user, sessions


def _review(client: TestClient, detection_id: int, verdict: str, comment: str = "") -> dict:
    response = client.post(
        f"/api/v1/detections/{detection_id}/reviews", json={"verdict": verdict, "comment": comment}
    )
    assert response.status_code == 201, response.text
    body: dict = response.json()
    return body


def test_review_detection_is_attributed_to_the_reviewer(client: TestClient) -> None:
    rows = add_detection_rows(client)
    make_user(client, "rev")
    login(client, "rev")
    review = _review(client, rows["detection_ids"][0], "found", "clear rings")
    assert (review["reviewer"], review["verdict"], review["version"]) == ("rev", "found", 1)
    assert review["comment"] == "clear rings"


def test_review_detection_twice_keeps_history(client: TestClient) -> None:
    rows = add_detection_rows(client)
    make_user(client, "rev")
    login(client, "rev")
    detection_id = rows["detection_ids"][0]
    _review(client, detection_id, "found")
    second = _review(client, detection_id, "not_found", "edge of the turret")
    assert second["version"] == 2
    reviews = client.get(f"/api/v1/detections/{detection_id}/reviews").json()
    assert [(r["verdict"], r["version"]) for r in reviews] == [("not_found", 2)]
    history = client.get(f"/api/v1/detections/{detection_id}/reviews/history").json()
    assert [(h["verdict"], h["version"]) for h in history] == [("found", 1), ("not_found", 2)]


def test_review_with_unknown_verdict_is_refused(client: TestClient) -> None:
    rows = add_detection_rows(client)
    make_user(client, "rev")
    login(client, "rev")
    response = client.post(
        f"/api/v1/detections/{rows['detection_ids'][0]}/reviews", json={"verdict": "maybe"}
    )
    assert response.status_code == 422


def test_review_missing_detection_is_404(client: TestClient) -> None:
    make_user(client, "rev")
    login(client, "rev")
    response = client.post("/api/v1/detections/12345/reviews", json={"verdict": "found"})
    assert response.status_code == 404
    assert response.json()["detail"] == "detection 12345 not found"


def test_review_without_login_is_refused(client: TestClient) -> None:
    rows = add_detection_rows(client)
    token = client.get("/api/v1/session").json()["csrf_token"]
    response = client.post(
        f"/api/v1/detections/{rows['detection_ids'][0]}/reviews",
        json={"verdict": "found"},
        headers={CSRF_HEADER: token},
    )
    assert response.status_code == 401
    assert response.json()["detail"] == "not logged in"


def test_blind_mode_hides_others_verdicts_until_one_gives_one(client: TestClient) -> None:
    rows = add_detection_rows(client)
    detection_id = rows["detection_ids"][0]
    make_user(client, "ann")
    make_user(client, "bob")
    login(client, "ann")
    _review(client, detection_id, "found")
    login(client, "bob")
    assert client.get(f"/api/v1/detections/{detection_id}/reviews").json() == []
    assert client.get(f"/api/v1/detections/{detection_id}").json()["reviews"] is None
    assert client.get(f"/api/v1/detections/{detection_id}/reviews/history").json() == []
    _review(client, detection_id, "unsure")
    seen = client.get(f"/api/v1/detections/{detection_id}/reviews").json()
    assert sorted((r["reviewer"], r["verdict"]) for r in seen) == [
        ("ann", "found"),
        ("bob", "unsure"),
    ]


def test_concurrent_verdicts_of_two_reviewers_are_both_kept(client: TestClient) -> None:
    rows = add_detection_rows(client)
    detection_id = rows["detection_ids"][0]
    make_user(client, "ann")
    make_user(client, "bob")
    app = client.app
    clients = [TestClient(app), TestClient(app)]
    for other, name in zip(clients, ("ann", "bob"), strict=True):
        login(other, name)
    barrier = threading.Barrier(2)
    statuses: list[int] = []

    def give(other: TestClient, verdict: str) -> None:
        barrier.wait()
        for i in range(5):
            response = other.post(
                f"/api/v1/detections/{detection_id}/reviews",
                json={"verdict": verdict, "comment": f"try {i}"},
            )
            statuses.append(response.status_code)

    threads = [
        threading.Thread(target=give, args=(clients[0], "found")),
        threading.Thread(target=give, args=(clients[1], "not_found")),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert statuses == [201] * 10
    with sessions(client)() as session:
        reviews = session.scalars(select(Review).where(Review.detection_id == detection_id))
        current = sorted((r.user.username, r.verdict, r.version) for r in reviews)
        events = list(session.scalars(select(ReviewEvent)))
    assert current == [
        ("ann", "found", 5),
        ("bob", "not_found", 5),
    ]
    assert len(events) == 10


def test_undo_review_restores_the_previous_verdict_and_keeps_history(client: TestClient) -> None:
    rows = add_detection_rows(client)
    make_user(client, "rev")
    login(client, "rev")
    detection_id = rows["detection_ids"][0]
    _review(client, detection_id, "found", "rings clear")
    second = _review(client, detection_id, "not_found", "glint")
    undone = client.post(
        f"/api/v1/detections/{detection_id}/reviews/undo", json={"version": second["version"]}
    )
    assert undone.status_code == 200, undone.text
    assert (undone.json()["verdict"], undone.json()["comment"]) == ("found", "rings clear")
    history = client.get(f"/api/v1/detections/{detection_id}/reviews/history").json()
    assert [h["verdict"] for h in history] == ["found", "not_found", "found"]
    stale = client.post(f"/api/v1/detections/{detection_id}/reviews/undo", json={"version": 2})
    assert stale.status_code == 409
    assert stale.json()["detail"] == (
        f"your review of detection {detection_id} is at version 3, not 2: it changed"
    )


def test_undo_a_first_review_withdraws_it(client: TestClient) -> None:
    rows = add_detection_rows(client)
    make_user(client, "rev")
    login(client, "rev")
    detection_id = rows["detection_ids"][0]
    _review(client, detection_id, "unsure")
    undone = client.post(f"/api/v1/detections/{detection_id}/reviews/undo", json={"version": 1})
    assert undone.status_code == 200 and undone.json() is None
    assert client.get(f"/api/v1/detections/{detection_id}/reviews").json() == []
    again = client.post(f"/api/v1/detections/{detection_id}/reviews/undo", json={"version": 1})
    assert again.status_code == 404
    _review(client, detection_id, "found")
    history = client.get(f"/api/v1/detections/{detection_id}/reviews/history").json()
    assert [(h["verdict"], h["kind"]) for h in history] == [
        ("unsure", "verdict"),
        ("unsure", "withdrawn"),
        ("found", "verdict"),
    ]


def test_undoable_verdicts_are_every_change_not_yet_undone_newest_first(
    client: TestClient,
) -> None:
    rows = add_detection_rows(client, poses=4)
    make_user(client, "rev")
    make_user(client, "other")
    a, b, c, d = rows["detection_ids"]
    login(client, "other")
    _review(client, d, "found")
    client.post("/api/v1/logout")
    login(client, "rev")
    _review(client, a, "found")
    _review(client, b, "not_found", "glint")
    changed = _review(client, b, "unsure")
    last = _review(client, c, "found")
    url = "/api/v1/reviews/mine/undoable"
    listed = client.get(url).json()
    assert [(v["detection_id"], v["version"], v["verdict"], v["comment"]) for v in listed] == [
        (c, 1, "found", ""),
        (b, 2, "unsure", ""),
        (b, 1, "not_found", "glint"),  # the change before: a second undo of b takes it back
        (a, 1, "found", ""),
    ]
    # undoing goes back through them: an undone change, and the version its undo made, drop out
    client.post(f"/api/v1/detections/{c}/reviews/undo", json={"version": last["version"]})
    client.post(f"/api/v1/detections/{b}/reviews/undo", json={"version": changed["version"]})
    listed = client.get(url).json()
    assert [(v["detection_id"], v["version"]) for v in listed] == [(b, 1), (a, 1)]
    assert [v["detection_id"] for v in client.get(url, params={"limit": 1}).json()] == [b]
    assert client.get(url, params={"limit": 0}).status_code == 422


def test_undo_after_undo_walks_back_through_every_change_of_a_review(
    client: TestClient,
) -> None:
    rows = add_detection_rows(client)
    make_user(client, "rev")
    login(client, "rev")
    detection_id = rows["detection_ids"][0]
    reviews = f"/api/v1/detections/{detection_id}/reviews"
    _review(client, detection_id, "found", "rings clear")
    _review(client, detection_id, "not_found", "glint")
    third = _review(client, detection_id, "unsure", "shadow?")

    def undo(version: int) -> Any:
        response = client.post(f"{reviews}/undo", json={"version": version})
        assert response.status_code == 200, response.text
        return response.json()

    back = undo(third["version"])  # takes back "unsure"
    assert (back["verdict"], back["comment"], back["version"]) == ("not_found", "glint", 4)
    back = undo(back["version"])  # the current version names the change before it: "not_found"
    assert (back["verdict"], back["comment"], back["version"]) == ("found", "rings clear", 5)
    # the version the undo made is not itself a change to take back: "not_found" is undone
    stale = client.post(f"{reviews}/undo", json={"version": 4})
    assert stale.status_code == 409
    assert undo(1) is None  # the first verdict, named by its version: the review is withdrawn
    assert client.get(reviews).json() == []
    assert client.get("/api/v1/reviews/mine/undoable").json() == []

    # a redo gives the verdict again; after a new change the undos stop at it, not before
    _review(client, detection_id, "found", "rings clear")
    _review(client, detection_id, "not_found", "glint")
    back = undo(2)
    assert (back["verdict"], back["version"]) == ("found", 3)
    _review(client, detection_id, "unsure")  # a new change after the undo: version 4
    back = undo(4)
    assert (back["verdict"], back["version"]) == ("found", 5)
    listed = client.get("/api/v1/reviews/mine/undoable").json()
    assert [(v["version"], v["verdict"]) for v in listed] == [(1, "found")]
    assert undo(5) is None
    assert client.get(reviews).json() == []
