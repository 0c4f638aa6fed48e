"""Keyboard triage on the review page: from a verdict key press to the next pose on screen.

    .venv/bin/python benchmarks/bench_triage.py --url http://127.0.0.1:8000 [--poses 20]
        [--glance-ms 300] [--user demo2 --password kvres-demo2] [--baseline REV]

Drives Debian's Chromium (1440x900) against a running server (``kvres demo``), logs in, opens
the queue and presses F ``--poses`` times, each once the pose is shown. Prints one table: the
median and 90th percentile of the time from the key press to the next pose shown (its images
and overlays on screen: ``data-state="ready"``) and the server time of the verdict request.

``--baseline REV`` runs the same presses with the review script of git revision ``REV``
(served in place of ``app/web/static/js/review.js``; ``static/js/review.js`` in revisions
before the static files moved into the package) as a second user's session; that script has no
loading state, so its "shown" is when it switches the page to the next detection, images
loaded or not. The ratio column is this version over the baseline. The verdicts are real:
use a demo data folder.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
from typing import Any

from playwright.sync_api import sync_playwright

_PROBE = """(needReady) => {
  window.__shownMs = []; let t0 = null; let from = null;
  const viewer = document.getElementById('viewer');
  document.addEventListener('keydown', () => {
    t0 = performance.now(); from = viewer.dataset.detection;
  }, true);
  new MutationObserver(() => {
    if (t0 === null || viewer.dataset.detection === from) return;
    if (needReady && viewer.dataset.state !== 'ready') return;
    window.__shownMs.push(performance.now() - t0); t0 = null;
  }).observe(viewer, { attributes: true });
}"""
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


def _log_in(page: Any, url: str, user: str, password: str) -> None:
    page.goto(f"{url}/login?next=/review")
    page.fill("#login-username", user)
    page.fill("#login-password", password)
    page.click("#login-submit")
    page.wait_for_url(f"{url}/review*")


def _run(
    browser: Any, url: str, user: str, password: str, poses: int, script: str | None, glance: int
) -> Any:
    context = browser.new_context(viewport={"width": 1440, "height": 900})
    page = context.new_page()
    if script is not None:
        page.route(
            "**/static/js/review.js",
            lambda r: r.fulfill(body=script, content_type="text/javascript"),
        )
    server_ms: list[float] = []
    page.on(
        "requestfinished",
        lambda r: (
            server_ms.append(r.timing["responseStart"] - r.timing["requestStart"])
            if r.method == "POST" and r.url.endswith("/reviews")
            else None
        ),
    )
    _log_in(page, url, user, password)
    ready = "#viewer[data-state='ready']" if script is None else "#viewer[data-detection]"
    page.wait_for_selector(ready)
    page.wait_for_timeout(1500)
    # Timed in the page: from the keydown event to the mutation that shows the next pose.
    page.evaluate(_PROBE, script is None)
    for _ in range(poses):
        before = page.get_attribute("#viewer", "data-detection")
        page.keyboard.press("f")
        cond = (
            "(id) => { const v = document.getElementById('viewer');"
            " return v.dataset.detection !== id"
            + (" && v.dataset.state === 'ready'; }" if script is None else "; }")
        )
        page.wait_for_function(cond, arg=before, polling="raf", timeout=120_000)
        page.wait_for_timeout(glance)  # the triager looks at the pose
    shown_s = [ms / 1000 for ms in page.evaluate("window.__shownMs")]
    context.close()
    return shown_s, server_ms


def _row(name: str, values: list[float], base: list[float] | None) -> str:
    med = statistics.median(values)
    p90 = statistics.quantiles(values, n=10)[-1] if len(values) >= 2 else med
    ratio = f"{med / statistics.median(base):.2f}" if base else "–"
    return f"{name:<34}{med:>10.0f}{p90:>10.0f}{ratio:>8}"


def _script_at(revision: str) -> str:
    """The review script of git ``revision``, at its path then or (older revisions) before."""
    for path in ("app/web/static/js/review.js", "static/js/review.js"):
        shown = subprocess.run(
            ["git", "show", f"{revision}:{path}"], capture_output=True, text=True, check=False
        )
        if shown.returncode == 0:
            return shown.stdout
    raise SystemExit(f"no review script at revision {revision!r}: {shown.stderr.strip()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000")
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--user", default="demo2")
    parser.add_argument("--password", default="kvres-demo2")
    parser.add_argument("--glance-ms", type=int, default=300, help="time on each pose (300)")
    parser.add_argument("--baseline", help="git revision of the baseline review script")
    parser.add_argument("--baseline-user", default="demo")
    parser.add_argument("--baseline-password", default="kvres-demo")
    args = parser.parse_args()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        glance = args.glance_ms
        shown, server = _run(browser, args.url, args.user, args.password, args.poses, None, glance)
        base_shown = base_server = None
        if args.baseline:
            old = _script_at(args.baseline)
            base_shown, base_server = _run(
                browser,
                args.url,
                args.baseline_user,
                args.baseline_password,
                args.poses,
                old,
                glance,
            )
        browser.close()
    print(f"{args.poses} verdicts by key (F) at 1440x900, {glance} ms on each pose; ms")
    print(f"{'':<34}{'median':>10}{'p90':>10}{'ratio':>8}")
    ms = [1000 * s for s in shown]
    base_ms = None if base_shown is None else [1000 * s for s in base_shown]
    print(_row("key press -> next pose shown", ms, base_ms))
    if base_ms is not None:
        print(_row("  baseline (no loading state)", base_ms, None))
    print(_row("verdict request, server time", server, base_server))
    if base_server is not None:
        print(_row("  baseline", base_server, None))


if __name__ == "__main__":
    main()
