from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.models import Dataset, Rig
from tests.api.conftest import make_settings
from tests.factories import (
    add_detection_rows,
    ingest,
    login,
    make_user,
    sessions,
    wait_for_job,
    write_v1_dataset,
)

PAGES = ["/", "/review", "/trend", "/scoring", "/export", "/refit", "/compare", "/diagnosis"]


@pytest.mark.parametrize("path", PAGES)
def test_page_without_login_redirects_to_login(client: TestClient, path: str) -> None:
    response = client.get(path + "?x=1", follow_redirects=False)
    assert response.status_code == 303
    assert response.headers["location"] == f"/login?next={path}%3Fx%3D1"


@pytest.mark.parametrize("path", PAGES)
def test_page_renders_for_a_logged_in_user(client: TestClient, path: str) -> None:
    make_user(client, "rev")
    token = login(client, "rev")
    response = client.get(path)
    assert response.status_code == 200
    assert f'<meta name="csrf-token" content="{token}">' in response.text
    assert '<span id="username">rev</span>' in response.text


def test_login_page_ignores_an_outside_next(client: TestClient) -> None:
    response = client.get("/login", params={"next": "//evil.example/"})
    assert 'data-next="/"' in response.text


def test_page_escapes_dataset_names(client: TestClient) -> None:
    rows = add_detection_rows(client, poses=1)
    with sessions(client)() as session:
        dataset = session.get(Dataset, rows["dataset_id"])
        assert dataset is not None
        dataset.name = "<script>alert(1)</script>"
        session.commit()
    make_user(client, "rev")
    login(client, "rev")
    text = client.get("/review").text
    assert "<script>alert(1)</script>" not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text


# the pages whose forms pick a dataset, and whether they also pick a model set on the server
PICKERS = {
    "/review": True,
    "/trend": True,
    "/scoring": False,
    "/export": False,
    "/refit": True,
    "/compare": True,
    "/diagnosis": True,
}


def _options(text: str, name: str) -> list[tuple[str, str]]:
    select = re.search(rf'<select name="{name}"[^>]*>(.*?)</select>', text, re.S)
    assert select is not None, name
    return re.findall(r'<option value="([^"]*)"[^>]*>([^<]*)</option>', select.group(1))


@pytest.mark.parametrize("path", PICKERS)
def test_page_pickers_offer_every_dataset_and_model_set(client: TestClient, path: str) -> None:
    catalogue = [add_detection_rows(client, poses=1) for _ in range(2)]
    with sessions(client)() as session:
        rigs = [session.get(Rig, rows["rig_id"]).name for rows in catalogue]  # type: ignore[union-attr]
    make_user(client, "rev")
    login(client, "rev")
    text = client.get(path).text
    datasets = sorted(v for v, _ in _options(text, "dataset_id") if v)
    assert datasets == sorted(str(rows["dataset_id"]) for rows in catalogue)
    model_sets = sorted((v, label) for v, label in _options(text, "model_set_id") if v)
    if PICKERS[path]:
        assert model_sets == sorted(
            (str(rows["model_set_id"]), f"atlo v1 · {rig}")
            for rows, rig in zip(catalogue, rigs, strict=True)
        )
    else:
        assert model_sets == []  # the page script fills it for the chosen dataset


def test_static_files_and_vendored_uplot_are_served(client: TestClient) -> None:
    assert client.get("/static/css/kvres.css").status_code == 200
    uplot = client.get("/static/vendor/uplot/uPlot.iife.min.js")
    assert uplot.status_code == 200 and "uPlot" in uplot.text


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path, pipeline="tests.api.fake_pipeline:process_pose")


def test_export_dataset_zip_holds_the_v1_folder(client: TestClient, tmp_path: Path) -> None:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, write_v1_dataset(tmp_path / "ds", poses=2))
    dataset_id = job["result"]["dataset_id"]
    body = {"model_set_id": job["result"]["model_sets"][0]["id"]}
    wait_for_job(
        client, client.post(f"/api/v1/datasets/{dataset_id}/detect", json=body).json()["id"]
    )
    export = wait_for_job(
        client, client.post(f"/api/v1/datasets/{dataset_id}/export", json=body).json()["id"]
    )
    response = client.get(f"/api/v1/jobs/{export['id']}/files/dataset.zip")
    assert response.status_code == 200
    names = zipfile.ZipFile(io.BytesIO(response.content)).namelist()
    assert {"dataset/dataset.json", "dataset/poses.csv", "dataset/measurements.csv"} <= set(names)
    measurements = zipfile.ZipFile(io.BytesIO(response.content)).read("dataset/measurements.csv")
    assert len(measurements.decode().strip().splitlines()) == 1 + 2 * 2


NAV_PAGES = ["/refit", "/compare", "/diagnosis", "/adjudication"]


@pytest.mark.parametrize("path", NAV_PAGES)
def test_newer_page_renders_for_a_logged_in_user(client: TestClient, path: str) -> None:
    make_user(client, "rev")
    login(client, "rev")
    response = client.get(path)
    assert response.status_code == 200
    assert f'<a href="{path}" class="active">' in response.text


def test_nav_links_every_page_and_each_renders(client: TestClient) -> None:
    make_user(client, "rev")
    login(client, "rev")
    text = client.get("/").text
    nav = text.split("<nav>", 1)[1].split("</nav>", 1)[0]
    hrefs = [part.split('"', 1)[0] for part in nav.split('<a href="')[1:]]
    assert hrefs == [
        "/",
        "/review",
        "/trend",
        "/scoring",
        "/adjudication",
        "/refit",
        "/compare",
        "/diagnosis",
        "/export",
    ]
    for href in hrefs:
        assert client.get(href).status_code == 200, href


def test_fresh_install_pages_say_what_to_do(client: TestClient) -> None:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    for path in ["/review", "/trend", "/scoring", "/export", "/refit", "/compare"]:
        text = client.get(path).text
        assert 'id="no-data"' in text, path
        assert "ingests a dataset folder" in text, path
    dashboard = client.get("/").text
    assert 'id="no-data"' not in dashboard
    assert 'id="start-here"' in dashboard and 'id="ingest-form"' in dashboard


def test_no_data_notice_goes_once_a_dataset_exists(client: TestClient) -> None:
    add_detection_rows(client, poses=1)
    make_user(client, "rev")
    login(client, "rev")
    assert 'id="no-data"' not in client.get("/trend").text
    # The ingest form is for admins only (the API refuses others).
    assert 'id="ingest-form"' not in client.get("/").text


def test_scoring_page_explains_that_agreement_needs_two_reviewers(client: TestClient) -> None:
    make_user(client, "rev")
    login(client, "rev")
    text = client.get("/scoring").text
    assert 'id="agreement-empty"' in text
    assert "from at least two reviewers on the same detections" in text


def test_detect_adapter_saves_the_fine_score_maps_beside_the_coarse(tmp_path: Path) -> None:
    """The review page shows both maps: the adapter keeps the 0.1 px one as ``..._fine.npy``."""
    import numpy as np

    from app.services.detections import fine_score_map_path
    from app.services.pipeline import detect_pose_request
    from kvres_core.arm.kinematics import arm_to_dict, mer_arm
    from kvres_core.camera import format_model
    from kvres_core.detection.fiducials import fiducial_to_json, mbcp
    from tests.factories import _IN_VIEW_JOINTS, hazcam_pair, write_browser_dataset

    root = write_browser_dataset(tmp_path / "ds")
    left, right = hazcam_pair()
    request = {
        "pose_id": 1,
        "resolution": "full",
        "joint_angles_rad": list(_IN_VIEW_JOINTS[0]),
        "left_image": str(root / "images" / "p0_l.png"),
        "right_image": str(root / "images" / "p0_r.png"),
        "measurements": [],
        "arm": arm_to_dict(mer_arm("merb")),
        "fiducials": [fiducial_to_json(mbcp())],
        "models": {"left": format_model(left), "right": format_model(right)},
        "spec_mm": 10.0,
        "score_map_dir": str(tmp_path / "maps"),
        "score_map_prefix": "p1",
    }
    (detection,) = detect_pose_request(request)["detections"]
    for side in ("left", "right"):
        name = detection[f"score_map_{side}"]
        assert name is not None, side
        coarse_path = tmp_path / "maps" / name
        coarse, fine = np.load(coarse_path), np.load(fine_score_map_path(coarse_path))
        assert coarse.ndim == fine.ndim == 2
        assert fine.shape != coarse.shape
        assert np.isfinite(fine).any()
