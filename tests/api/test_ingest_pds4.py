"""Mars 2020 PDS4 folders: ``kvres ingest`` and the API's ingest job, with and without an arm.

The products are the real Navcam label and a right-eye twin of it (``tests.pds4_products``),
each beside a small image; KVRes ships no Mars 2020 arm model, so one is given as arm.json
(the MER-B IDD's: five joints, like the Mars 2020 arm's, only a stand-in).
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.cli import main
from app.core.config import Settings, get_settings
from app.models import CameraModelSet, Dataset, Pose
from kvres_core.arm.kinematics import mer_arm
from kvres_core.arm.model import write_arm
from tests.factories import ingest, login, make_user, sessions, wait_for_job
from tests.pds4_products import write_product

HALL = [1.57291, -0.286141, -2.81939, 3.11068, 4.86046]


@pytest.fixture
def folder(reference_dir: Path, tmp_path: Path) -> Path:
    root = tmp_path / "m2020"
    write_product(reference_dir, root, eye="left", seed=1)
    write_product(reference_dir, root, eye="right", seed=2)
    (root / "broken.xml").write_text(
        '<Product_Observational xmlns="http://pds.nasa.gov/pds4/pds/v1">\n<a>\n'
    )
    return root


@pytest.fixture
def arm_json(tmp_path: Path) -> Path:
    path = tmp_path / "arm.json"
    write_arm(mer_arm("merb"), path)
    return path


@pytest.fixture
def admin(client: TestClient) -> TestClient:
    make_user(client, "root", role="admin")
    login(client, "root")
    return client


@pytest.fixture
def cli_env(settings: Settings, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """``kvres`` in this process uses the test app's database."""
    monkeypatch.setenv("KVRES_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("KVRES_DATABASE_URL", settings.resolved_database_url)
    get_settings.cache_clear()
    yield settings
    get_settings.cache_clear()


def _kvres(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(args)
    return status, out.getvalue(), err.getvalue()


def test_kvres_ingest_pairs_the_eyes_and_says_the_arm_model_is_missing(
    admin: TestClient, cli_env: Settings, folder: Path
) -> None:
    status, printed, err = _kvres(["ingest", str(folder), "--name", "m20"])
    assert status == 0, err
    lines = printed.splitlines()
    assert lines[0] == (
        "dataset 'm20' (id 1, pds4): rig m2020, 1 poses, camera model sets: label v1"
    )
    assert lines[1].startswith("  problem: broken.xml: ") and "line 3: not well-formed" in lines[1]
    assert lines[2] == "  1 problems: those items were left out, the rest stored"
    assert lines[3].startswith("  missing: no arm model: KVRes ships none for rig 'm2020'")
    assert "read m2020: 3 labels in" in err  # progress, off a terminal
    with sessions(admin)() as session:
        dataset = session.scalar(select(Dataset).where(Dataset.name == "m20"))
        assert dataset is not None and dataset.arm_model_id is None
        (pose,) = session.scalars(select(Pose).where(Pose.dataset_id == dataset.id))
        assert pose.sol == 629 and pose.joint_angles_rad == HALL
        assert pose.temperature_c == -19.6144
        assert pose.lmst_h == pytest.approx(13 + 21 / 60 + 49.137 / 3600)
        assert pose.roll_rad == pytest.approx(-0.0686709, abs=1e-6)
        assert pose.left_image.endswith(
            "NLF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01.xml"
        )
        assert pose.right_image.endswith(
            "NRF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01.xml"
        )
        assert pose.extra["resolver_angles_rad"].split()[2] == "-2.82144"
        assert pose.extra["joint_sensor"] == "hall"
        (model_set,) = session.scalars(select(CameraModelSet))
        full = {m.camera: m.model_text for m in model_set.models if m.resolution == "full"}
        assert "0.764515" in full["left"] and "1.184515" in full["right"]
    # detection refuses, saying what to do
    job = admin.post(f"/api/v1/datasets/{dataset.id}/detect", json={"model_set_id": model_set.id})
    done = wait_for_job(admin, job.json()["id"])
    assert done["status"] == "failed"
    assert "has no arm model" in done["error"] and "--arm arm.json" in done["error"]


def test_kvres_ingest_with_an_arm_stores_it_and_json_says_nothing_is_missing(
    admin: TestClient, cli_env: Settings, folder: Path, arm_json: Path
) -> None:
    args = ["ingest", str(folder), "--arm", str(arm_json), "--json", "--joint-sensor", "resolver"]
    status, printed, _ = _kvres(args)
    assert status == 0
    summary = json.loads(printed)
    assert summary["missing"] == [] and summary["poses"] == 1 and summary["rig"] == "m2020"
    with sessions(admin)() as session:
        dataset = session.get(Dataset, summary["dataset_id"])
        assert dataset is not None and dataset.arm_model_id is not None
        (pose,) = session.scalars(select(Pose).where(Pose.dataset_id == dataset.id))
        assert pose.joint_angles_rad == [1.57228, -0.285633, -2.82144, 3.11019, 4.86115]
        assert pose.extra["joint_sensor"] == "resolver"
        assert pose.extra["hall_angles_rad"].split()[2] == "-2.81939"


def test_api_ingest_with_an_arm_detects(admin: TestClient, folder: Path, arm_json: Path) -> None:
    job = ingest(admin, folder, name="m20", arm=str(arm_json))
    assert job["status"] == "succeeded", job
    assert "missing" not in job["result"]
    model_set_id = job["result"]["model_sets"][0]["id"]
    response = admin.post(
        f"/api/v1/datasets/{job['result']['dataset_id']}/detect",
        json={"model_set_id": model_set_id},
    )
    done = wait_for_job(admin, response.json()["id"], timeout_s=60.0)
    # the arm is a stand-in, so the plate is nowhere in these images: the pose is judged,
    # not refused
    assert done["status"] == "succeeded", done


def test_arm_with_the_wrong_number_of_joints_is_refused(
    cli_env: Settings, folder: Path, tmp_path: Path, arm_json: Path
) -> None:
    document = json.loads(arm_json.read_text(encoding="utf-8"))
    document["joints"] = document["joints"][:4]
    bad = tmp_path / "arm4.json"
    bad.write_text(json.dumps(document), encoding="utf-8")
    status, _, err = _kvres(["ingest", str(folder), "--arm", str(bad)])
    assert status == 1
    assert err.splitlines()[-1] == (
        f"kvres ingest: {bad}: the arm model has 4 joints, the labels give 5 joint angles"
    )


def test_a_lone_real_label_without_its_image_is_a_one_eyed_pose(
    reference_dir: Path, tmp_path: Path
) -> None:
    from app.services.ingest import read_folder
    from tests.pds4_products import real_label

    folder = tmp_path / "one"
    folder.mkdir()
    (folder / real_label(reference_dir).name).symlink_to(real_label(reference_dir))
    payload = read_folder({"path": str(folder)})
    assert payload["format"] == "pds4" and payload["rig"] == "m2020"
    (pose,) = payload["poses"]
    assert pose["left_image"] is None and pose["right_image"] is None  # no .IMG beside it
    assert pose["pose_key"] == "N_F_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01"
    (problem,) = payload["problems"]
    assert problem["message"] == "only the left image; a one-eyed pose"
    assert payload["image_size"] == [1296, 976]
