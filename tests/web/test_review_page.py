"""The review page in a real browser: overlays where the API says, verdicts by key press."""

from __future__ import annotations

import time
from typing import Any

from tests.web.conftest import LiveServer, log_in


def _view(page: Any, side: str) -> dict[str, float]:
    """The SVG's box on the page, its image size, and the zoom group's transform."""
    return page.evaluate(
        """(side) => {
            const svg = document.getElementById('view-' + side);
            const r = svg.getBoundingClientRect();
            const g = svg.querySelector('g.zoom');
            return {x: r.x, y: r.y, width: r.width, height: r.height,
                    w: +svg.dataset.width, h: +svg.dataset.height,
                    z: +g.dataset.zoom, tx: +g.dataset.tx, ty: +g.dataset.ty};
        }""",
        side,
    )


def _on_page(view: dict[str, float], u: float, v: float) -> tuple[float, float]:
    """Where image position (u, v) should be on the page: pixel centre, zoom, then the SVG box."""
    scale = view["width"] / view["w"]
    return (
        view["x"] + scale * (view["tx"] + view["z"] * (u + 0.5)),
        view["y"] + scale * (view["ty"] + view["z"] * (v + 0.5)),
    )


def _box_centre(page: Any, selector: str) -> tuple[float, float]:
    box = page.locator(selector).bounding_box()
    assert box is not None, f"{selector} is not drawn"
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2


def _check_overlays(page: Any, server: LiveServer, detection_id: int) -> None:
    detection = server.api(f"/detections/{detection_id}")
    overlays = server.api(f"/detections/{detection_id}/overlays")
    for side in ("left", "right"):
        view = _view(page, side)
        for kind in ("predicted", "detected"):
            u, v = detection[f"{kind}_{side}"]
            want = _on_page(view, u, v)
            got = _box_centre(page, f"#view-{side} g.{kind} circle.marker-dot")
            assert abs(got[0] - want[0]) < 0.75 and abs(got[1] - want[1]) < 0.75, (side, kind)
            rings = overlays[side][kind]["rings"]
            assert len(rings) == 2, (side, kind, overlays[side]["note"])
            drawn = _polygon_vertices(page, f"#view-{side} g.{kind} polygon.ring")
            assert [len(ring) for ring in drawn] == [len(ring) for ring in rings]
            for ring, vertices in zip(rings, drawn, strict=True):
                for (pu, pv), (x, y) in zip(ring, vertices, strict=True):
                    want = _on_page(view, pu, pv)
                    assert abs(x - want[0]) < 0.75 and abs(y - want[1]) < 0.75, (side, kind)


def _polygon_vertices(page: Any, selector: str) -> list[list[tuple[float, float]]]:
    """Each polygon's vertices in page coordinates (through every SVG transform)."""
    return page.evaluate(
        """(selector) => [...document.querySelectorAll(selector)].map((poly) => {
            const m = poly.getScreenCTM();
            return [...poly.points].map((p) => {
                const q = new DOMPoint(p.x, p.y).matrixTransform(m);
                return [q.x, q.y];
            });
        })""",
        selector,
    )


def _table1_total(page: Any, column: int) -> str:
    cell = page.locator("#table1 tbody tr.total td").nth(column)
    return str(cell.inner_text())


def test_review_overlays_verdict_by_key_and_scoring_changes(
    page: Any, live_server: LiveServer
) -> None:
    server = live_server
    scoring = f"/scoring?dataset_id={server.dataset_id}&model_set_id={server.model_set_id}"
    log_in(page, server, "ann", next_path=scoring)
    page.wait_for_selector("#table1 tbody tr.total")
    assert _table1_total(page, 1) == "4"  # poses
    assert _table1_total(page, 3) == "0"  # found manual

    page.goto(f"{server.url}/review?dataset_id={server.dataset_id}")
    page.wait_for_selector("#viewer[data-detection]")
    page.wait_for_selector("#view-right g.detected circle.marker-dot")
    first = int(page.get_attribute("#viewer", "data-detection"))
    queue = server.api("/detections", dataset_id=server.dataset_id, queue="true")
    assert first == queue[0]["id"], "the page opens the most suspect detection first"
    assert page.locator("#queue-list li").count() == 4

    _check_overlays(page, server, first)  # at the initial view
    page.keyboard.press("+")
    page.keyboard.press("+")
    assert _view(page, "left")["z"] > 2.0
    _check_overlays(page, server, first)  # after the zoom transform

    page.keyboard.press("o")
    assert not page.locator("#view-left g.overlay").is_visible()
    page.keyboard.press("o")

    page.keyboard.press("f")
    page.wait_for_function(f"document.getElementById('viewer').dataset.detection !== '{first}'")
    second = int(page.get_attribute("#viewer", "data-detection"))
    assert second == queue[1]["id"], "the queue advances to the next most suspect detection"
    # The queue keeps its order for the session: the judged pose stays, marked as judged.
    page.wait_for_selector(f"#queue-list li.judged[data-id='{first}']")
    assert page.locator("#queue-list li").count() == 4
    assert page.inner_text("#queue-position") == "2 of 4"
    # The page moves on at once and saves in the background: wait for the save to land.
    deadline = time.monotonic() + 10.0
    while True:
        reviews = server.api(f"/detections/{first}/reviews")
        if reviews or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert [(r["reviewer"], r["verdict"]) for r in reviews] == [("ann", "found")]

    page.keyboard.press("k")  # back to the one just reviewed
    page.wait_for_function(f"document.getElementById('viewer').dataset.detection === '{first}'")
    assert "chosen" in (page.get_attribute("button.verdict.found", "class") or "")

    page.goto(server.url + scoring)
    page.wait_for_function(
        "document.querySelector('#table1 tbody tr.total td:nth-child(4)')?.textContent === '1'"
    )
    assert _table1_total(page, 4) == "1"  # TP: accepted and found


def test_blind_mode_hides_the_first_reviewers_verdict(page: Any, live_server: LiveServer) -> None:
    server = live_server
    detection = server.api("/detections", dataset_id=server.dataset_id)[-1]
    response = server.admin.post(
        f"{server.url}/api/v1/detections/{detection['id']}/reviews", json={"verdict": "not_found"}
    )
    assert response.status_code == 201
    log_in(page, server, "bob", next_path=f"/review?detection={detection['id']}")
    page.wait_for_selector(f"#viewer[data-detection='{detection['id']}']")
    assert "hidden until you give yours" in page.inner_text("#reviews")
    page.fill("#comment", "rings clear in both")
    page.click("button.verdict.unsure")
    page.wait_for_function("document.getElementById('toast').hidden === false")
    page.goto(f"{server.url}/review?detection={detection['id']}")
    page.wait_for_selector("#reviews li b")
    text = page.inner_text("#reviews")
    assert "admin" in text and "not found" in text and "bob" in text


def test_trend_point_opens_its_pose(page: Any, live_server: LiveServer) -> None:
    server = live_server
    log_in(page, server, "bob", next_path=f"/trend?dataset_id={server.dataset_id}")
    page.wait_for_selector(".panel .u-over")
    trend = server.api("/trend", model_set_id=server.model_set_id, dataset_id=server.dataset_id)
    point = trend["panels"][0]["points"][0]
    x, y = page.evaluate(
        """([sol, mm]) => {
            const over = document.querySelector('.panel .u-over');
            const u = window.__kvresPlots[0];
            const r = over.getBoundingClientRect();
            return [r.x + u.valToPos(sol, 'x'), r.y + u.valToPos(mm, 'y')];
        }""",
        [point["sol"], point["residual_mm"]],
    )
    page.mouse.click(x, y)
    page.wait_for_url(lambda url: "/review?" in url)
    page.wait_for_selector(f"#viewer[data-detection='{point['detection_id']}']")


def test_login_with_a_wrong_password_says_so(page: Any, live_server: LiveServer) -> None:
    page.goto(f"{live_server.url}/review")
    page.wait_for_url(lambda url: "/login?next=" in url)
    page.fill("#login-username", "ann")
    page.fill("#login-password", "not the password")
    page.click("#login-submit")
    page.wait_for_selector("#login-error:not([hidden])")
    assert page.inner_text("#login-error") == "Wrong username or password."
