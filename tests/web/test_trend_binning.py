"""The trend page with more points than a panel shows raw: binned by sol, and a drag across
sols asks the server for that range until the raw points come back."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine
from sqlalchemy.orm import Session

from tests.bulk_rows import bulk_dataset
from tests.factories import PASSWORD
from tests.web.conftest import SECRET, LiveServer, _login, log_in, running_server

DETECTIONS = 4000


@pytest.fixture(scope="module")
def big_server(browser_path: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    root = tmp_path_factory.mktemp("trend-binning")
    env = {
        **os.environ,
        "KVRES_ENVIRONMENT": "test",
        "KVRES_DATA_DIR": str(root / "data"),
        "KVRES_SECRET_KEY": SECRET,
        "KVRES_EXECUTOR": "thread",
    }
    subprocess.run(
        [sys.executable, "-m", "app.cli", "user", "add", "ann", "--password-stdin"],
        input=PASSWORD + "\n",
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    engine = create_engine(f"sqlite:///{root / 'data' / 'kvres.sqlite3'}")
    with Session(engine) as session:
        rows = bulk_dataset(session, detections=DETECTIONS, name="many")
    engine.dispose()
    with running_server(root, env) as url:
        client = httpx.Client(timeout=30.0)
        try:
            _login(client, url, "ann")
            yield LiveServer(url, rows.dataset_id, rows.model_set_id, client)
        finally:
            client.close()


def _drag(page: Any, sol_from: float, sol_to: float) -> None:
    x0, x1, y = page.evaluate(
        """([a, b]) => {
            const u = window.__kvresPlots[0];
            const r = u.over.getBoundingClientRect();
            return [r.left + u.valToPos(a, 'x'), r.left + u.valToPos(b, 'x'), r.top + r.height / 2];
        }""",
        [sol_from, sol_to],
    )
    page.mouse.move(x0, y)
    page.mouse.down()
    page.mouse.move((x0 + x1) / 2, y, steps=5)
    page.mouse.move(x1, y, steps=5)
    page.mouse.up()


def test_binned_panel_zooms_to_raw_points(page: Any, big_server: LiveServer) -> None:
    params = {"dataset_id": big_server.dataset_id, "model_set_id": big_server.model_set_id}
    trend = big_server.api("/trend", **params)
    (panel,) = trend["panels"]
    assert panel["binned"] and panel["summary"]["count"] > trend["max_points"]
    query = f"dataset_id={big_server.dataset_id}&model_set_id={big_server.model_set_id}"
    log_in(page, big_server, "ann", next_path=f"/trend?{query}")
    page.wait_for_selector('.panel[data-binned="true"] .u-over')
    shown = page.evaluate("() => window.__kvresPlots[0].data[0].length")
    assert shown == len(panel["bins"])

    _drag(page, 100, 400)
    page.wait_for_selector(".panel:not([data-binned]) .u-over")
    sol_min = int(page.input_value("input[name=sol_min]"))
    sol_max = int(page.input_value("input[name=sol_max]"))
    assert 80 <= sol_min <= 120 and 380 <= sol_max <= 420, (sol_min, sol_max)
    assert f"sol_min={sol_min}" in page.url
    raw = big_server.api("/trend", **params, sol_min=sol_min, sol_max=sol_max)["panels"][0]
    assert not raw["binned"] and raw["points"]
    xs = page.evaluate("() => window.__kvresPlots[0].data[0]")
    assert xs == [p["sol"] for p in raw["points"]]
    assert all(sol_min <= x <= sol_max for x in xs)
