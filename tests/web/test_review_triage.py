"""Fast triage on the review page: the verdict applies to the pose on screen, keyboard, undo,
history, deep links, filters and the layout at 1280x720, in a real browser."""

from __future__ import annotations

import itertools
import uuid
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from tests.factories import PASSWORD
from tests.web.conftest import LiveServer, _login, log_in

_names = itertools.count()


class Reviewer:
    """A fresh reviewer of the live server: its name and an API client logged in as it."""

    def __init__(self, server: LiveServer) -> None:
        self.server = server
        self.name = f"r{next(_names)}{uuid.uuid4().hex[:6]}"
        response = server.admin.post(
            f"{server.url}/api/v1/users",
            json={"username": self.name, "password": PASSWORD, "role": "reviewer"},
        )
        assert response.status_code == 201, response.text
        self.client = httpx.Client(timeout=30.0)
        _login(self.client, server.url, self.name)

    def get(self, path: str, **params: Any) -> Any:
        response = self.client.get(f"{self.server.url}/api/v1{path}", params=params)
        response.raise_for_status()
        return response.json()

    def my_reviews(self, detection_id: int) -> list[dict[str, Any]]:
        rows = self.get(f"/detections/{detection_id}/reviews")
        return [r for r in rows if r["reviewer"] == self.name]


@pytest.fixture
def reviewer(live_server: LiveServer) -> Iterator[Reviewer]:
    r = Reviewer(live_server)
    yield r
    r.client.close()


ALL = "queue=false&mine_unreviewed=false"


def _all_ids(reviewer: Reviewer) -> list[int]:
    rows = reviewer.get(
        "/detections", dataset_id=reviewer.server.dataset_id, queue="false", limit=100
    )
    return [d["id"] for d in rows]


def _open_all(page: Any, server: LiveServer, reviewer: Reviewer) -> None:
    log_in(page, server, reviewer.name, next_path=f"/review?dataset_id={server.dataset_id}&{ALL}")
    page.wait_for_selector("#viewer[data-state='ready']")


def _shown(page: Any) -> int:
    return int(page.get_attribute("#viewer", "data-detection"))


def _wait_shown(page: Any, detection_id: int) -> None:
    page.wait_for_function(
        "(id) => { const v = document.getElementById('viewer');"
        " return v.dataset.state === 'ready' && v.dataset.detection === String(id); }",
        arg=detection_id,
    )


def test_verdict_keys_during_a_slow_image_never_judge_the_previous_pose(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    server = live_server
    ids = _all_ids(reviewer)
    first, second = ids[0], ids[1]
    second_pose = reviewer.get(f"/detections/{second}")["pose_id"]
    held: list[Any] = []
    page.route(f"**/api/v1/poses/{second_pose}/images/*", lambda route: held.append(route))
    late: list[Any] = []  # the first pose's orientation arrows, answered only once it is left
    page.route(f"**/api/v1/detections/{first}/orientation", lambda route: late.append(route))
    _open_all(page, server, reviewer)
    assert _shown(page) == first

    page.keyboard.press("f")  # judges the first pose, then asks for the second
    page.wait_for_selector("#viewer[data-state='loading']")
    page.wait_for_function("document.querySelectorAll('#queue-list li.judged').length === 1")
    for key in ("f", "n", "u", "f"):  # a fast triager's next presses, while the images load
        page.keyboard.press(key)
    assert page.get_attribute("#viewer", "data-state") == "loading"
    with page.expect_response(f"**/api/v1/detections/{first}/orientation"):
        for route in late:
            route.continue_()
    page.wait_for_timeout(300)  # time for the answer's handler to run (and draw nothing)
    assert page.locator("#loading").is_visible()
    assert page.locator("button.verdict.found").is_disabled()
    assert page.locator("#view-left g.overlay *").count() == 0, "no overlays on other images"
    assert [(r["verdict"], r["version"]) for r in reviewer.my_reviews(first)] == [("found", 1)]
    assert reviewer.my_reviews(second) == []

    assert held, "the second pose's images were asked for"
    for route in held:
        route.continue_()
    _wait_shown(page, second)
    for side in ("left", "right"):
        layer = f"#view-{side} g.overlay"
        assert page.get_attribute(layer, "data-detection") == str(second)
        href = page.get_attribute(f"#view-{side} image.frame", "href") or ""
        assert href.startswith("blob:"), "the shown image is the one loaded for this pose"
    page.keyboard.press("n")
    page.wait_for_function("document.getElementById('toast').textContent.includes('not found')")
    assert [r["verdict"] for r in reviewer.my_reviews(second)] == ["not_found"]
    assert [(r["verdict"], r["version"]) for r in reviewer.my_reviews(first)] == [("found", 1)]


def test_next_poses_are_preloaded_before_they_are_asked_for(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    ids = _all_ids(reviewer)
    asked: list[str] = []
    page.on("request", lambda r: asked.append(r.url) if "/images/" in r.url else None)
    _open_all(page, live_server, reviewer)
    poses = [reviewer.get(f"/detections/{i}")["pose_id"] for i in ids[1:3]]
    page.wait_for_function(
        "(n) => performance.getEntriesByType('resource')"
        ".filter((e) => e.name.includes('/images/')).length >= n",
        arg=6,
    )
    for pose_id in poses:
        assert any(f"/poses/{pose_id}/images/left" in url for url in asked), pose_id
    assert _shown(page) == ids[0]


def test_help_overlay_lists_every_key_and_escape_closes_it(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    _open_all(page, live_server, reviewer)
    assert not page.locator("#help").is_visible()
    page.keyboard.press("?")
    page.wait_for_selector("#help", state="visible")
    text = page.inner_text("#help-keys")
    for key in ("F", "N", "U", "Ctrl", "Z", "J", "K", "C", "O", "+", "-", "0", "?"):
        assert key in text, key
    page.keyboard.press("f")  # keys do nothing while the help is open
    page.keyboard.press("Escape")
    page.wait_for_selector("#help", state="hidden")
    assert reviewer.my_reviews(_shown(page)) == []


def test_j_and_k_walk_the_queue_in_order_with_its_position(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    ids = _all_ids(reviewer)
    _open_all(page, live_server, reviewer)
    assert page.inner_text("#queue-position") == f"1 of {len(ids)}"
    for key, want in (("j", 1), ("j", 2), ("k", 1), ("k", 0), ("k", 0), ("j", 1)):
        page.keyboard.press(key)
        _wait_shown(page, ids[want])
        assert page.inner_text("#queue-position") == f"{want + 1} of {len(ids)}"
    row = page.locator(f"#queue-list li[data-id='{ids[1]}']")
    assert "current" in (row.get_attribute("class") or "")
    ident = page.inner_text(f"#queue-list li[data-id='{ids[1]}'] .ident")
    detection = reviewer.get(f"/detections/{ids[1]}")
    assert detection["rig"] in ident and detection["model_set"] in ident
    assert detection["resolution"] in ident
    title = page.inner_text("#pose-title")
    assert detection["rig"] in title and detection["model_set"] in title


def test_undo_by_key_and_by_toast_and_a_changed_verdict_keeps_the_comment(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    ids = _all_ids(reviewer)
    _open_all(page, live_server, reviewer)
    page.fill("#comment", "rings clear in both")
    page.keyboard.press("Escape")
    page.keyboard.press("f")
    _wait_shown(page, ids[1])
    page.wait_for_function("document.getElementById('toast').textContent.includes('Undo')")
    page.keyboard.press("Control+z")  # withdraws the first verdict and goes back to its pose
    _wait_shown(page, ids[0])
    page.wait_for_function("document.getElementById('toast').textContent.includes('undone')")
    assert reviewer.my_reviews(ids[0]) == []
    assert page.locator(f"#queue-list li.judged[data-id='{ids[0]}']").count() == 0

    page.fill("#comment", "rings clear in both")
    page.keyboard.press("Escape")
    page.keyboard.press("f")
    _wait_shown(page, ids[1])
    page.keyboard.press("k")
    _wait_shown(page, ids[0])
    assert page.input_value("#comment") == "rings clear in both"
    page.keyboard.press("n")  # change the verdict without touching the comment
    _wait_shown(page, ids[1])
    page.wait_for_function("document.getElementById('toast').textContent.includes('not found')")
    (review,) = reviewer.my_reviews(ids[0])
    assert (review["verdict"], review["comment"], review["version"]) == (
        "not_found",
        "rings clear in both",
        2,
    )
    page.click("#toast .toast-action")  # the toast's Undo: back to "found"
    _wait_shown(page, ids[0])
    page.wait_for_function("document.getElementById('toast').textContent.includes('undone')")
    (review,) = reviewer.my_reviews(ids[0])
    assert (review["verdict"], review["version"]) == ("found", 3)
    history = page.locator("#history li", has_text=reviewer.name)
    assert [history.nth(i).locator(".pill").inner_text() for i in range(history.count())] == [
        "found",
        "withdrawn",  # the first verdict, undone, stays in the history
        "found",
        "not found",
        "found",
    ]
    assert reviewer.name in page.inner_text("#history")


def _toast_says(page: Any, text: str) -> None:
    page.wait_for_function(
        "(t) => document.getElementById('toast').textContent.includes(t)", arg=text
    )


def test_undo_and_k_go_back_through_verdicts_of_earlier_page_loads(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    ids = _all_ids(reviewer)
    for detection_id, verdict in ((ids[0], "found"), (ids[1], "not_found")):  # another session
        url = f"{live_server.url}/api/v1/detections/{detection_id}/reviews"
        assert reviewer.client.post(url, json={"verdict": verdict}).status_code == 201
    _open_all(page, live_server, reviewer)
    assert _shown(page) == ids[0]

    # K before the queue's first pose: your verdicts, newest first; J comes back to the queue
    for key, want, note in (("k", 1, "1 of 2"), ("k", 0, "2 of 2"), ("j", 1, "1 of 2")):
        page.keyboard.press(key)
        _wait_shown(page, ids[want])
        assert f"your verdicts ({note}, newest first)" in page.inner_text("#pose-context")
    page.keyboard.press("j")
    _wait_shown(page, ids[0])
    assert page.inner_text("#queue-position") == f"1 of {len(ids)}"

    page.keyboard.press("u")  # a change of the first verdict, then the page is reloaded
    _wait_shown(page, ids[1])
    _toast_says(page, "unsure")
    page.reload()
    page.wait_for_selector("#viewer[data-state='ready']")
    page.keyboard.press("Control+z")  # the change made before the reload
    _wait_shown(page, ids[0])
    _toast_says(page, "undone: unsure")
    assert [(r["verdict"], r["version"]) for r in reviewer.my_reviews(ids[0])] == [("found", 3)]
    page.keyboard.press("Control+z")  # the verdict given in another session
    _wait_shown(page, ids[1])
    _toast_says(page, "undone: not found")
    assert reviewer.my_reviews(ids[1]) == []
    page.keyboard.press("Control+z")  # the first pose's first verdict, older than both
    _wait_shown(page, ids[0])
    _toast_says(page, "undone: found")
    assert reviewer.my_reviews(ids[0]) == []
    page.keyboard.press("Control+z")
    _toast_says(page, "nothing to undo")

    page.reload()  # the server agrees: what was undone is not offered again
    page.wait_for_selector("#viewer[data-state='ready']")
    page.keyboard.press("Control+z")
    _toast_says(page, "nothing to undo")
    assert reviewer.my_reviews(ids[0]) == []


def _mine(reviewer: Reviewer, detection_id: int) -> list[tuple[str, str]]:
    return [(r["verdict"], r["comment"]) for r in reviewer.my_reviews(detection_id)]


def test_undo_and_redo_walk_every_change_of_a_pose_verdict_in_turn(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    ids = _all_ids(reviewer)
    _open_all(page, live_server, reviewer)
    changes = [("f", "found", "rings clear"), ("n", "not_found", "a glint"), ("u", "unsure", "")]
    for key, _, comment in changes:  # three changes of the first pose's verdict
        _wait_shown(page, ids[0])
        page.fill("#comment", comment)
        page.keyboard.press("Escape")
        page.keyboard.press(key)
        _wait_shown(page, ids[1])
        _toast_says(page, "Undo")
        page.keyboard.press("k")
    _wait_shown(page, ids[0])
    assert _mine(reviewer, ids[0]) == [("unsure", "")]

    # Ctrl+Z after Ctrl+Z takes back each change in turn, down to no verdict at all
    for verdict, before in (("unsure", "not_found"), ("not found", "found"), ("found", None)):
        page.keyboard.press("Control+z")
        _toast_says(page, f"undone: {verdict} on")
        _wait_shown(page, ids[0])
        want = [(before, dict((v, c) for _, v, c in changes)[before])] if before else []
        page.wait_for_function("document.getElementById('toast').textContent.includes('Redo')")
        assert _mine(reviewer, ids[0]) == want
    page.keyboard.press("Control+z")
    _toast_says(page, "nothing to undo")

    # redo gives them again, oldest undone last, with their comments; then nothing is left
    for key, (_, verdict, comment) in zip(
        ("Control+Shift+z", "Control+y", "Control+y"), changes, strict=True
    ):
        page.keyboard.press(key)
        _toast_says(page, f"redone: {verdict.replace('_', ' ')} on")
        _wait_shown(page, ids[0])
        assert _mine(reviewer, ids[0]) == [(verdict, comment)]
    page.keyboard.press("Control+y")
    _toast_says(page, "nothing to redo")

    page.reload()  # after a reload, Ctrl+Z still walks back through every change
    page.wait_for_selector("#viewer[data-state='ready']")
    for verdict, before in (("unsure", "not_found"), ("not found", "found"), ("found", None)):
        page.keyboard.press("Control+z")
        _toast_says(page, f"undone: {verdict} on")
        page.wait_for_function("document.getElementById('toast').textContent.includes('Redo')")
        assert [r for r, _ in _mine(reviewer, ids[0])] == ([before] if before else [])
    page.keyboard.press("Control+z")
    _toast_says(page, "nothing to undo")


def test_zoom_and_pan_keep_both_cameras_on_the_same_fiducial_offset(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    ids = _all_ids(reviewer)
    _open_all(page, live_server, reviewer)
    detection = reviewer.get(f"/detections/{ids[0]}")

    def offsets() -> list[tuple[float, float, float]]:
        out = []
        for side in ("left", "right"):
            g = page.locator(f"#view-{side} g.zoom")
            z, tx, ty = (float(g.get_attribute(f"data-{k}") or "nan") for k in ("zoom", "tx", "ty"))
            u, v = detection[f"detected_{side}"] or detection[f"predicted_{side}"]
            out.append((z, tx + z * (u + 0.5), ty + z * (v + 0.5)))  # the fiducial in the view
        return out

    page.keyboard.press("+")
    box = page.locator("#view-left").bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 60, box["y"] + box["height"] / 2 + 25, steps=5)
    page.mouse.up()
    right = page.locator("#view-right").bounding_box()
    assert right is not None
    page.mouse.move(right["x"] + right["width"] / 3, right["y"] + right["height"] / 3)
    page.mouse.wheel(0, -200)
    page.wait_for_timeout(100)
    (zl, xl, yl), (zr, xr, yr) = offsets()
    assert zl == zr > 4.0
    assert abs(xl - xr) < 1e-6 and abs(yl - yr) < 1e-6
    assert abs(xl - 512) > 5, "the pan moved the view off the fiducial"


def test_a_pose_outside_the_queue_opens_alone_with_a_way_back(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    server = live_server
    ids = _all_ids(reviewer)
    target = ids[-1]
    reviewer.client.post(
        f"{server.url}/api/v1/detections/{target}/reviews", json={"verdict": "found"}
    ).raise_for_status()
    path = f"/review?detection={target}&dataset_id={server.dataset_id}&mine_unreviewed=true"
    log_in(page, server, reviewer.name, next_path=path)
    _wait_shown(page, target)
    context = page.inner_text("#pose-context")
    assert "not in the queue of these filters" in context
    assert page.inner_text("#queue-position") == "not in this queue"
    assert "null" not in page.inner_text("#pose-sub") and "undefined" not in page.inner_text(
        "#pose-sub"
    )
    page.click("#back-to-queue")
    page.wait_for_function(f"document.getElementById('viewer').dataset.detection !== '{target}'")
    page.wait_for_selector("#viewer[data-state='ready']")
    assert page.inner_text("#queue-position").startswith("1 of ")
    assert "detection=" not in page.url or f"detection={target}" not in page.url


def test_a_link_from_the_scoring_page_opens_the_pose_in_its_context(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    server = live_server
    ids = _all_ids(reviewer)
    target = ids[2]
    log_in(page, server, reviewer.name, next_path="/scoring")
    link = page.evaluate(
        "([id, ds, ms]) => KV.reviewLink(id, {dataset_id: ds, model_set_id: ms, from: 'scoring'})",
        [target, server.dataset_id, server.model_set_id],
    )
    page.goto(server.url + link)
    _wait_shown(page, target)
    assert page.inner_text("#queue-position") == f"3 of {len(ids)}"
    assert "opened from the scoring page" in page.inner_text("#pose-context")
    assert not page.is_checked("#queue-filters input[name=queue]")
    assert not page.is_checked("#queue-filters input[name=mine_unreviewed]")
    assert page.input_value("#queue-filters select[name=dataset_id]") == str(server.dataset_id)


def test_bad_filters_are_refused_in_the_page_and_by_the_server(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    server = live_server
    _open_all(page, server, reviewer)
    shown = _shown(page)
    page.fill("input[name=sol_min]", "300")
    page.fill("input[name=sol_max]", "100")
    page.click("#queue-filters button[type=submit]")
    page.wait_for_selector("#filter-error:not([hidden])")
    assert "inverted" in page.inner_text("#filter-error")
    assert page.get_attribute("input[name=sol_min]", "aria-invalid") == "true"
    assert _shown(page) == shown, "an invalid filter changes nothing"
    page.fill("input[name=sol_min]", "")
    page.fill("input[name=sol_max]", "")
    page.fill("input[name=metric]", "peak_scor:0.1:")
    page.click("#queue-filters button[type=submit]")
    page.wait_for_function("document.getElementById('filter-error').textContent.includes('peak')")
    assert "unknown metric peak_scor" in page.inner_text("#filter-error")

    # The server says the same of a link that bypasses the page's check.
    response = reviewer.client.get(
        f"{server.url}/api/v1/detections", params={"sol_min": 300, "sol_max": 100}
    )
    assert response.status_code == 422
    assert "sol_min" in response.json()["detail"]


def test_an_empty_result_clears_the_viewer_and_disables_verdicts(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    _open_all(page, live_server, reviewer)
    page.fill("input[name=sol_min]", "100000")
    page.click("#queue-filters button[type=submit]")
    page.wait_for_selector("#viewer[data-state='empty']")
    assert page.get_attribute("#viewer", "data-detection") is None
    assert page.inner_text("#queue-count") == "0"
    assert page.locator("#view-left g.overlay *").count() == 0
    assert page.locator("button.verdict.found").is_disabled()
    page.keyboard.press("f")
    page.wait_for_function("document.getElementById('toast').textContent === 'no pose to judge'")
    for detection_id in _all_ids(reviewer):
        assert reviewer.my_reviews(detection_id) == []


def test_an_error_banner_clears_on_the_next_request(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    _open_all(page, live_server, reviewer)
    failures = {"left": 1}

    def fail_once(route: Any) -> None:
        if failures["left"]:
            failures["left"] -= 1
            route.fulfill(status=500, content_type="application/json", body='{"detail": "boom"}')
        else:
            route.continue_()

    page.route(lambda url: "/api/v1/detections?" in url, fail_once)
    page.click("#queue-filters button[type=submit]")
    page.wait_for_selector("#page-error:not([hidden])")
    assert "boom" in page.inner_text("#page-error-text")
    page.click("#queue-filters button[type=submit]")
    page.wait_for_selector("#viewer[data-state='ready']")
    assert page.locator("#page-error").is_hidden()


def test_at_1280x720_verdicts_residual_and_key_metrics_are_above_the_fold(
    browser: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    page = context.new_page()
    try:
        _open_all(page, live_server, reviewer)
        for selector in (
            "button.verdict.found",
            "button.verdict.not_found",
            "button.verdict.unsure",
            "#prev",
            "#next",
            "#my-verdict",
            "#key-table",
            "#view-left",
            "#view-right",
        ):
            box = page.locator(selector).bounding_box()
            assert box is not None, selector
            assert box["y"] >= 0 and box["y"] + box["height"] <= 720, (selector, box)
            assert box["x"] + box["width"] <= 1280, (selector, box)
        key = page.inner_text("#key-table")
        assert "residual" in key and "mm" in key and "automatic verdict" in key
        rows = page.locator("#metrics-table tbody tr")
        thresholds = [rows.nth(i).locator("td").last.inner_text() for i in range(rows.count())]
        ruled = [t for t in thresholds if t.startswith(("≥", "≤"))]
        detection = reviewer.get(f"/detections/{_shown(page)}")
        names = {c["name"] for c in detection["checks"]}
        assert names and len(ruled) == len(names), thresholds  # each ruled metric shows its rule
        for c in detection["checks"]:
            bound = f"{'≥' if c['sense'] == 'min' else '≤'} {c['threshold']:.3f}"
            assert bound in thresholds, (c, thresholds)
    finally:
        context.close()


def test_a_rejected_detection_says_which_rule_rejected_it(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    server = live_server
    rows = reviewer.get("/detections", dataset_id=server.dataset_id, queue="false")
    rejected = [d for d in rows if d["auto_verdict"] == "rejected"]
    accepted = [d for d in rows if d["auto_verdict"] == "accepted"]
    assert rejected or accepted
    for d in (rejected[:1] or []) + accepted[:1]:
        log_in(page, server, reviewer.name, next_path=f"/review?detection={d['id']}&{ALL}")
        _wait_shown(page, d["id"])
        text = page.inner_text("#rejected-by")
        if d["auto_verdict"] == "rejected":
            assert d["rejected_by"] and all(why in text for why in d["rejected_by"])
            failing = [c for c in d["checks"] if not c["passes"]]
            assert page.locator("#metrics-table td.fail").count() == len(failing)
        else:
            assert text == ""


def test_the_queue_pages_without_skipping_rows_as_verdicts_shrink_it(
    page: Any, live_server: LiveServer, reviewer: Reviewer
) -> None:
    server = live_server
    ids = _all_ids(reviewer)
    path = f"/review?dataset_id={server.dataset_id}&queue=false&mine_unreviewed=true&page_size=1"
    log_in(page, server, reviewer.name, next_path=path)
    page.wait_for_selector("#viewer[data-state='ready']")
    assert page.inner_text("#queue-count") == str(len(ids))
    seen = [_shown(page)]
    for _ in range(len(ids) - 1):
        page.keyboard.press("f")
        page.wait_for_function(
            "(id) => { const v = document.getElementById('viewer');"
            " return v.dataset.state === 'ready' && v.dataset.detection !== String(id); }",
            arg=seen[-1],
        )
        seen.append(_shown(page))
    assert seen == ids, "every row once, in the queue's order, across the pages"
    assert page.locator("#queue-list li").count() == len(ids)
    assert page.inner_text("#queue-position") == f"{len(ids)} of {len(ids)}"
    assert page.locator("#queue-more").is_hidden()
