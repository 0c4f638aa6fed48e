"""The curation loop in a real browser: the second reviewer's default queue, the adjudication
page, and the trend's consensus colours (read back from the plot's canvas).

The tests work on a dataset of their own (a copy of the browser dataset under another name),
so that the verdicts of the other browser tests do not change what they see.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.factories import PASSWORD, write_browser_dataset
from tests.web.conftest import LiveServer, _login, _wait_job, log_in


@dataclass
class Curation:
    server: LiveServer
    dataset_id: int
    model_set_id: int
    detections: list[dict[str, Any]]
    clients: dict[str, httpx.Client]

    def judge(self, user: str, detection_id: int, verdict: str, comment: str = "") -> None:
        response = self.clients[user].post(
            f"{self.server.url}/api/v1/detections/{detection_id}/reviews",
            json={"verdict": verdict, "comment": comment},
        )
        response.raise_for_status()


@pytest.fixture(scope="module")
def curation(
    live_server: LiveServer, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Curation]:
    server = live_server
    url = server.url
    folder = write_browser_dataset(Path(tmp_path_factory.mktemp("curation")) / "dataset")
    job = server.admin.post(
        f"{url}/api/v1/datasets/ingest", json={"path": str(folder), "name": "curation-browser"}
    ).json()
    ingested = _wait_job(server.admin, url, job["id"])
    assert ingested["status"] == "succeeded", ingested
    dataset_id = ingested["result"]["dataset_id"]
    model_set_id = ingested["result"]["model_sets"][0]["id"]
    job = server.admin.post(
        f"{url}/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    ).json()
    assert _wait_job(server.admin, url, job["id"])["status"] == "succeeded"
    server.admin.put(
        f"{url}/api/v1/datasets/{dataset_id}/review-policy",
        json={"required_verdicts": 2, "review_all": True},
    ).raise_for_status()
    created = server.admin.post(
        f"{url}/api/v1/users", json={"username": "lea", "password": PASSWORD, "role": "lead"}
    )
    assert created.status_code in (201, 409), created.text
    clients = {}
    for name in ("ann", "bob", "lea"):
        clients[name] = httpx.Client(timeout=30.0)
        _login(clients[name], url, name)
    detections = sorted(server.api("/detections", dataset_id=dataset_id), key=lambda d: d["sol"])
    assert len(detections) == 4
    try:
        yield Curation(server, dataset_id, model_set_id, detections, clients)
    finally:
        for client in clients.values():
            client.close()


def test_second_reviewers_default_queue_holds_what_the_first_judged(
    page: Any, curation: Curation
) -> None:
    judged = [d["id"] for d in curation.detections[:2]]
    for detection_id in judged:
        curation.judge("ann", detection_id, "found")
    log_in(page, curation.server, "bob", next_path=f"/review?dataset_id={curation.dataset_id}")
    page.wait_for_selector("#viewer[data-detection]")
    page.wait_for_function("document.querySelectorAll('#queue-list li').length === 4")
    reasons = page.eval_on_selector_all("#queue-list li .why", "els => els.map(e => e.textContent)")
    assert sum("1 of 2 verdicts" in r for r in reasons) == 2, reasons
    # Blind: bob does not see ann's verdict on them, only that one of two verdicts is in.
    first = judged[0]
    page.goto(f"{curation.server.url}/review?dataset_id={curation.dataset_id}&detection={first}")
    page.wait_for_selector(f"#viewer[data-detection='{first}']")
    assert "hidden until you give yours" in page.inner_text("#reviews")
    page.goto(f"{curation.server.url}/review?dataset_id={curation.dataset_id}")
    page.wait_for_selector("#viewer[data-detection]")
    log_in(page, curation.server, "ann", next_path=f"/review?dataset_id={curation.dataset_id}")
    page.wait_for_function("document.querySelectorAll('#queue-list li').length === 2")


def test_lead_settles_a_dispute_on_the_adjudication_page(page: Any, curation: Curation) -> None:
    disputed = curation.detections[2]["id"]
    curation.judge("ann", disputed, "found", "both rings sharp")
    curation.judge("bob", disputed, "not_found", "a glint on the turret")
    log_in(page, curation.server, "ann", next_path="/adjudication")
    page.wait_for_selector("#not-lead:not([hidden])")
    assert page.locator("#queue-card").is_hidden()

    path = f"/adjudication?dataset_id={curation.dataset_id}&detection={disputed}"
    log_in(page, curation.server, "lea", next_path=path)
    item = page.locator(f".adjudication-item[data-detection='{disputed}']")
    item.wait_for()
    assert "disputed" in item.locator("h3 .pill").first.inner_text()
    assert item.locator("tr[data-reviewer='ann']").inner_text().count("both rings sharp") == 1
    assert "a glint on the turret" in item.locator("tr[data-reviewer='bob']").inner_text()
    item.locator("input[value=found]").check()
    item.locator("textarea[name=reason]").fill("rings at the predicted place at 4x zoom")
    item.locator("button[type=submit]").click()
    page.wait_for_selector(f".adjudication-item[data-detection='{disputed}']", state="detached")
    page.wait_for_selector("#audit-list li[data-action='adjudicate']")
    assert "rings at the predicted place" in page.inner_text("#audit-list")
    detection = (
        curation.clients["lea"].get(f"{curation.server.url}/api/v1/detections/{disputed}").json()
    )
    assert detection["consensus"] == "adjudicated_found"


def _pixel(page: Any, panel: int, sol: float, mm: float) -> list[int]:
    """The RGB of the trend canvas at the point (sol, mm) of a panel."""
    rgba: list[int] = page.evaluate(
        """([i, sol, mm]) => {
            const u = window.__kvresPlots[i];
            const x = Math.round(u.valToPos(sol, 'x', true));
            const y = Math.round(u.valToPos(mm, 'y', true));
            return [...u.ctx.getImageData(x, y, 1, 1).data];
        }""",
        [panel, sol, mm],
    )
    return rgba[:3]


def _css_rgb(page: Any, name: str) -> list[int]:
    text = page.evaluate(
        "(n) => getComputedStyle(document.documentElement).getPropertyValue('--' + n).trim()", name
    )
    return [int(text[i : i + 2], 16) for i in (1, 3, 5)]


def test_trend_colours_points_by_consensus(page: Any, curation: Curation) -> None:
    pending, _, _, disputed = (d["id"] for d in curation.detections)
    curation.judge("ann", pending, "found")
    curation.judge("ann", disputed, "found")
    curation.judge("bob", disputed, "not_found")
    query = f"dataset_id={curation.dataset_id}&model_set_id={curation.model_set_id}"
    log_in(page, curation.server, "lea", next_path=f"/trend?{query}")
    page.wait_for_selector(".panel .u-over")
    trend = (
        curation.clients["lea"]
        .get(
            f"{curation.server.url}/api/v1/trend",
            params={"dataset_id": curation.dataset_id, "model_set_id": curation.model_set_id},
        )
        .json()
    )
    points = {p["detection_id"]: p for p in trend["panels"][0]["points"]}
    assert points[disputed]["state"] == "disputed"
    for detection_id, state in ((disputed, "disputed"), (pending, "pending")):
        p = points[detection_id]
        got = _pixel(page, 0, p["sol"], p["residual_mm"])
        want = _css_rgb(page, state)
        assert max(abs(a - b) for a, b in zip(got, want, strict=True)) <= 8, (state, got, want)
    rejected = [p for p in points.values() if p["auto_rejected"]]
    ringed = page.evaluate(
        "() => window.__kvresPlots[0].data.at(-1).filter((v) => v !== null).length"
    )
    assert ringed == len(rejected)
    legend = page.inner_text(".legend.states")
    assert "disputed" in legend and "auto-rejected" in legend
