"""Every page through axe-core (WCAG 2 A/AA rules, colour contrast among them), and the API
documentation page with every request off this machine blocked."""

from __future__ import annotations

from typing import Any
from urllib.parse import urlparse

import pytest

from tests.web.conftest import LiveServer, log_in

PAGES = (
    "/",
    "/review",
    "/trend",
    "/scoring",
    "/refit",
    "/compare",
    "/diagnosis",
    "/export",
)
SERIOUS = ("serious", "critical")


def _axe_violations(page: Any) -> list[dict[str, Any]]:
    from axe_playwright_python.sync_playwright import Axe

    options = {"runOnly": {"type": "tag", "values": ["wcag2a", "wcag2aa", "wcag21aa"]}}
    results = Axe().run(page, options=options)
    return [v for v in results.response["violations"] if v["impact"] in SERIOUS]


def _describe(violations: list[dict[str, Any]]) -> str:
    return "; ".join(
        f"{v['id']}: {n['target']} {n.get('failureSummary', '')[:160]!r}"
        for v in violations
        for n in v["nodes"][:4]
    )


def _settle(page: Any, path: str) -> None:
    page.wait_for_load_state("networkidle")
    if path == "/review":
        page.wait_for_selector("#viewer[data-state='ready'], #viewer[data-state='empty']")


@pytest.mark.parametrize("path", PAGES)
def test_page_has_no_serious_accessibility_violations(
    page: Any, live_server: LiveServer, path: str
) -> None:
    server = live_server
    log_in(page, server, "admin", next_path=path)
    _settle(page, path)
    violations = _axe_violations(page)
    assert violations == [], _describe(violations)


def test_login_and_help_overlay_have_no_serious_accessibility_violations(
    page: Any, live_server: LiveServer
) -> None:
    page.goto(f"{live_server.url}/login")
    assert _axe_violations(page) == []
    log_in(page, live_server, "bob", next_path=f"/review?dataset_id={live_server.dataset_id}")
    _settle(page, "/review")
    page.keyboard.press("?")
    page.wait_for_selector("#help", state="visible")
    violations = _axe_violations(page)
    assert violations == [], _describe(violations)


def _offline(page: Any, server: LiveServer) -> list[str]:
    """Block every request that leaves the loopback; returns the blocked URLs."""
    blocked: list[str] = []

    def guard(route: Any) -> None:
        host = urlparse(route.request.url).hostname or ""
        if route.request.url.startswith(("data:", "blob:")) or host in ("127.0.0.1", "localhost"):
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort()

    page.route("**/*", guard)
    return blocked


def test_swagger_ui_lists_the_operations_offline(page: Any, live_server: LiveServer) -> None:
    blocked = _offline(page, live_server)
    failed: list[str] = []
    page.on("requestfailed", lambda r: failed.append(r.url))
    page.goto(f"{live_server.url}/docs")
    page.wait_for_selector(".opblock", timeout=20_000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    assert any(p.replace("\u200b", "") == "/api/v1/detections" for p in paths), paths[:10]
    assert len(paths) > 20
    assert blocked == [] and failed == [], (blocked, failed)


def test_redoc_is_not_served(page: Any, live_server: LiveServer) -> None:
    response = page.request.get(f"{live_server.url}/redoc")
    assert response.status == 404
