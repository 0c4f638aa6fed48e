"""The strict Content-Security-Policy in a real browser: no page breaks or is refused anything,
and a page cannot be framed."""

from __future__ import annotations

from typing import Any

from tests.web.conftest import LiveServer, log_in


def test_no_page_violates_the_content_security_policy(page: Any, live_server: LiveServer) -> None:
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
    assert violations == []
    page.goto(f"{live_server.url}/")
    page.wait_for_selector("#jobs-table .bar i")
    width = page.eval_on_selector("#jobs-table .bar i", "i => i.style.width")
    assert width.endswith("%")  # the progress bar's width, set through the CSSOM


def test_a_page_cannot_be_framed(page: Any, live_server: LiveServer) -> None:
    response = page.goto(f"{live_server.url}/login")
    headers = response.headers
    assert headers["x-frame-options"] == "DENY"
    assert "frame-ancestors 'none'" in headers["content-security-policy"]
