"""The strict Content-Security-Policy in a real browser: no page breaks or is refused anything,
and a page cannot be framed."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.web.conftest import LiveServer, log_in


@pytest.fixture
def strict_page(browser: Any) -> Iterator[Any]:
    """A page that obeys the app's Content-Security-Policy (the shared one bypasses it)."""
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield page
    context.close()
    assert errors == [], f"errors in the page's scripts: {errors}"


def test_no_page_violates_the_content_security_policy(
    strict_page: Any, live_server: LiveServer
) -> None:
    page = strict_page
    violations: list[str] = []
    page.on(
        "console",
        lambda m: violations.append(m.text) if "Content Security Policy" in m.text else None,
    )
    log_in(page, live_server, "admin")
    hrefs = page.eval_on_selector_all(
        "header nav a", "links => links.map(a => a.getAttribute('href'))"
    )
    for href in ["/", *hrefs]:
        page.goto(f"{live_server.url}{href}")
        page.wait_for_load_state("networkidle")
    # The review page at work: a detection shown, its overlays hidden and shown again by key
    # (no verdict: the live server is shared with the other browser tests).
    page.goto(f"{live_server.url}/review")
    page.wait_for_selector("#queue-list li")
    page.keyboard.press("o")
    page.keyboard.press("o")
    page.wait_for_load_state("networkidle")
    assert violations == []
    page.goto(f"{live_server.url}/")
    page.wait_for_selector("#jobs-table .bar i")
    width = page.eval_on_selector("#jobs-table .bar i", "i => i.style.width")
    assert width.endswith("%")  # the progress bar's width, set through the CSSOM


def test_a_page_cannot_be_framed(strict_page: Any, live_server: LiveServer) -> None:
    response = strict_page.goto(f"{live_server.url}/login")
    headers = response.headers
    assert headers["x-frame-options"] == "DENY"
    assert "frame-ancestors 'none'" in headers["content-security-policy"]
