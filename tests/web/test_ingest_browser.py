"""The dashboard's ingest form with a Mars 2020 PDS4 folder, with and without an arm model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from kvres_core.arm.kinematics import mer_arm
from kvres_core.arm.model import write_arm
from tests.pds4_products import write_product
from tests.web.conftest import LiveServer, log_in


def _ingest(page: Any, path: Path, name: str, arm: str) -> None:
    page.fill("#ingest-form input[name=path]", str(path))
    page.fill("#ingest-form input[name=name]", name)
    page.fill("#ingest-form input[name=arm]", arm)
    page.click("#ingest-form button[type=submit]")


def test_ingest_form_says_a_pds4_folder_lacks_an_arm_model_until_one_is_given(
    page: Any, live_server: LiveServer, reference_dir: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "m2020"
    write_product(reference_dir, folder, eye="left", seed=1)
    write_product(reference_dir, folder, eye="right", seed=2)
    arm = tmp_path / "arm.json"
    write_arm(mer_arm("merb"), arm)
    log_in(page, live_server, "admin")
    _ingest(page, folder, "m20-browser-noarm", "")
    row = page.locator("#jobs-table tbody tr", has_text="no arm model: detection needs one")
    row.first.wait_for(timeout=30_000)
    assert "1 poses" in row.first.inner_text()
    _ingest(page, folder, "m20-browser-arm", str(arm))
    page.wait_for_function(
        "() => [...document.querySelectorAll('#jobs-table tbody tr')]"
        ".filter(r => r.textContent.includes('1 poses')).length >= 2",
        timeout=30_000,
    )
    datasets = {d["name"]: d for d in live_server.api("/datasets")}
    assert {"m20-browser-noarm", "m20-browser-arm"} <= set(datasets)
    jobs = [j for j in live_server.api("/jobs") if j["kind"] == "ingest"]
    by_name = {j["result"]["dataset"]: j["result"] for j in jobs if j.get("result")}
    assert by_name["m20-browser-noarm"]["missing"]
    assert "missing" not in by_name["m20-browser-arm"]
