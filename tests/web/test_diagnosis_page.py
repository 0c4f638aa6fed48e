"""The diagnosis page in a real browser: a driven finding with its factor and plot, the
unexplained verdict in words, and what data would separate unsure candidates."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.diagnose_scenes import write_measured_dataset
from tests.web.conftest import LiveServer, _wait_job, log_in


def _measured(server: LiveServer, root: Path, effects: list[str], climate: str) -> tuple[int, int]:
    path = write_measured_dataset(
        root, effects, seed=7, n_poses=100, climate=climate, noise_px=0.05
    )
    job = server.admin.post(f"{server.url}/api/v1/datasets/ingest", json={"path": str(path)})
    ingested = _wait_job(server.admin, server.url, job.json()["id"])
    assert ingested["status"] == "succeeded", ingested
    dataset_id = int(ingested["result"]["dataset_id"])
    model_set_id = ingested["result"]["model_sets"][0]["id"]
    job = server.admin.post(
        f"{server.url}/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    )
    assert _wait_job(server.admin, server.url, job.json()["id"], 120)["status"] == "succeeded"
    return dataset_id, int(model_set_id)


def _diagnose_on_page(page: Any, server: LiveServer, ids: tuple[int, int]) -> None:
    log_in(page, server, "admin", next_path="/diagnosis")
    page.select_option("#diagnose-form select[name=dataset_id]", str(ids[0]))
    page.select_option("#diagnose-form select[name=model_set_id]", str(ids[1]))
    page.click("#diagnose-form button[type=submit]")
    page.wait_for_function(
        "() => /succeeded|failed|cancelled/.test(document.getElementById('diagnose-status')"
        ".textContent)",
        timeout=300_000,
    )
    status = page.inner_text("#diagnose-status")
    assert "succeeded" in status, (status, page.inner_text("body")[-2000:])
    page.wait_for_selector("#diagnosis:not([hidden])", timeout=60_000)
    assert page.locator("#page-error").is_hidden(), page.inner_text("#page-error")


def test_a_camera_turning_with_temperature_is_shown_against_temperature(
    page: Any, live_server: LiveServer, tmp_path: Path
) -> None:
    effect = "camera_rotation:camera=right,driver=temperature_c,per_unit=[0,2.6e-4,0]"
    ids = _measured(live_server, tmp_path / "driven", [effect], "mission")
    _diagnose_on_page(page, live_server, ids)
    first = page.locator("#findings tbody tr").first
    assert "camera_rotation(camera=right)" in first.inner_text()
    assert "per unit of temperature_c" in first.locator("td.follows").inner_text()
    assert page.locator("#driven-card").is_visible()
    assert "against temperature_c" in page.inner_text("#driven-plots h3")
    assert page.locator("#driven-plots .u-over").count() == 1
    verdict = page.inner_text("#unexplained-verdict")
    assert verdict.startswith("Nothing is left unexplained"), verdict
    assert "detector's own noise" in verdict
    assert page.locator("#unexplained-plot .u-over").count() == 1


def test_an_effect_outside_every_form_is_said_to_be_unexplained(
    page: Any, live_server: LiveServer, tmp_path: Path
) -> None:
    effect = "joint_offset:joint=3,offset_rad=0.004,period_sol=200,wave=sine"
    ids = _measured(live_server, tmp_path / "periodic", [effect], "mission")
    _diagnose_on_page(page, live_server, ids)
    verdict = page.inner_text("#unexplained-verdict")
    assert verdict.startswith("Something is still unexplained"), verdict
    assert page.locator("#unexplained-verdict.unexplained-yes").count() == 1
    assert page.locator("#separate li").count() >= 1


@pytest.mark.parametrize("climate", ["diurnal"])
def test_unsure_factors_come_with_the_data_that_would_separate_them(
    page: Any, live_server: LiveServer, tmp_path: Path, climate: str
) -> None:
    effect = "camera_rotation:camera=right,driver=temperature_c,per_unit=[0,2.6e-4,0]"
    ids = _measured(live_server, tmp_path / "diurnal", [effect], climate)
    _diagnose_on_page(page, live_server, ids)
    text = page.inner_text("#separate")
    assert "would tell temperature from time of day" in text, text
