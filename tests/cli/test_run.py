"""``kvres run`` and ``kvres detect`` on a small simulated mission."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.cli.detect import output_paths
from kvres_core.camera import read_model, rotate_model, write_model
from kvres_core.io.dataset import read_dataset
from kvres_core.report.export import DETECTION_COLUMNS, ORIENTATION_COLUMNS, REPORT_FORMAT
from kvres_core.sim import simulate

N_POSES = 5


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five noisy poses with the default nuisances, and a second model set ``tilted``
    whose right camera is panned 3 mrad further from the true one than ``atlo``'s."""
    root = tmp_path_factory.mktemp("mission") / "set"
    simulate("mission", seed=7, out_dir=root, n_poses=N_POSES, resolution="mixed")
    tilted = root / "cameras" / "tilted"
    shutil.copytree(root / "cameras" / "atlo", tilted)
    right = next(tilted.glob("right.*"))
    write_model(rotate_model(read_model(right), [0.0, 0.0, -0.003]), right)
    (root / "notes.txt").write_text("kept on export\n", encoding="utf-8")
    return root


@pytest.fixture(scope="module")
def run_out(mission: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "out"
    assert main(["run", str(mission), "--out", str(out), "--workers", "2"]) == 0
    return out


def test_run_writes_the_report_the_spec_defines(run_out: Path) -> None:
    report = json.loads((run_out / "report.json").read_text(encoding="utf-8"))
    assert list(report)[:5] == ["format", "version", "dataset", "poses", "model_sets"]
    assert set(list(report)[5:]) <= {"refit", "diagnosis"}  # the later sections
    assert (report["format"], report["version"]) == (REPORT_FORMAT, 1)
    assert report["dataset"] == "merb-mission-seed7" and report["poses"] == N_POSES
    assert sorted(report["model_sets"]) == ["atlo", "tilted"]
    keys = ["detected", "accepted", "mean_mm", "median_mm", "p95_mm", "frac_over_spec"]
    for summary in report["model_sets"].values():
        assert [k for k in summary if k != "orientation"] == keys
        assert 0 < summary["accepted"] <= summary["detected"] <= N_POSES
        assert 0.0 < summary["median_mm"] <= summary["p95_mm"] < 60.0
        assert 0.0 <= summary["frac_over_spec"] <= 1.0
    # Panning one camera changes the disparity: the plate triangulates centimetres off.
    atlo, tilted = report["model_sets"]["atlo"], report["model_sets"]["tilted"]
    assert tilted["mean_mm"] > atlo["mean_mm"] + 3.0
    # v1.1: the orientation residual of the accepted plates whose normal was measured
    orientation = atlo["orientation"]
    assert list(orientation) == ["measured", "mean_deg", "median_deg", "p95_deg", "frac_over_spec"]
    assert 0 < orientation["measured"] <= atlo["accepted"]
    assert 0.0 < orientation["median_deg"] <= orientation["p95_deg"] < 10.0
    assert 0.0 <= orientation["frac_over_spec"] <= 1.0


def test_run_export_is_a_dataset_of_the_accepted_detections(run_out: Path, mission: Path) -> None:
    report = json.loads((run_out / "report.json").read_text(encoding="utf-8"))
    export = read_dataset(run_out / "export")
    assert export.problems == []
    assert sorted(export.model_sets) == ["atlo", "tilted"]
    assert (run_out / "export" / "notes.txt").read_text(encoding="utf-8") == "kept on export\n"
    accepted = report["model_sets"]["atlo"]["accepted"]
    assert len(export.measurements) == 2 * accepted
    assert len(export.poses) == accepted  # one fiducial per pose
    # The export's positions are the accepted rows of the primary set's detection table.
    with (run_out / "detections" / "atlo.csv").open(encoding="utf-8") as handle:
        rows = [r for r in csv.DictReader(handle) if r["stereo_verdict"] == "accepted"]
    by_key = {(r["pose_id"], r["camera"]): r for r in rows}
    for m in export.measurements:
        row = by_key[(m.pose_id, m.camera)]
        assert (m.sample, m.line) == (float(row["detected_sample"]), float(row["detected_line"]))
    # v1.1: orientations.csv, the measured normals of the primary set's accepted plates
    with (run_out / "export" / "orientations.csv").open(encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames or ()) == ORIENTATION_COLUMNS
        normals = list(reader)
    assert len(normals) == report["model_sets"]["atlo"]["orientation"]["measured"]
    exported = {p.pose_id for p in export.poses}
    for row in normals:
        assert row["pose_id"] in exported and row["fiducial"] == "mbcp"
        n = np.array([float(row[k]) for k in ("nx", "ny", "nz")])
        assert abs(np.linalg.norm(n) - 1.0) < 1e-9
        assert 0.0 <= float(row["angle_deg"]) < 10.0
    original = read_dataset(mission)
    for pose in export.poses:
        assert pose.left_image is not None and pose.left_image.is_file()
        same = next(p for p in original.poses if p.pose_id == pose.pose_id)
        np.testing.assert_array_equal(pose.joint_angles, same.joint_angles)
        assert pose.left_image.read_bytes() == same.left_image.read_bytes()  # type: ignore[union-attr]


def test_detect_writes_csv_and_json(
    mission: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "found"
    assert main(["detect", str(mission), "--out", str(out), "--workers", "1"]) == 0
    assert "5 poses with model set atlo" in capsys.readouterr().out
    with (tmp_path / "found.csv").open(encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames or ()) == DETECTION_COLUMNS
        rows = list(reader)
    document = json.loads((tmp_path / "found.json").read_text(encoding="utf-8"))
    assert (document["format"], document["model_set"]) == ("kvres-detections", "atlo")
    assert len(rows) == len(document["detections"]) == N_POSES * 2
    assert {(r["pose_id"], r["camera"]) for r in rows} == {
        (f"p{k:04d}", c) for k in range(N_POSES) for c in ("left", "right")
    }
    for row, entry in zip(rows, document["detections"], strict=True):
        assert row["verdict"] in ("accepted", "rejected", "failed")
        assert row["verdict"] == entry["verdict"]
        if row["ok"] == "true":
            assert float(row["detected_sample"]) == entry["detected_sample"]
            assert float(row["score"]) > 0 and entry["peak_score"] == entry["score"]
            shift = np.hypot(
                entry["detected_sample"] - entry["predicted_sample"],
                entry["detected_line"] - entry["predicted_line"],
            )
            assert shift == pytest.approx(entry["shift_px"])
        else:
            assert row["detected_sample"] == "" and entry["detected_sample"] is None
            assert row["reason"]


def test_output_paths_drop_a_given_suffix(tmp_path: Path) -> None:
    assert output_paths(tmp_path / "set", str(tmp_path / "a.csv")) == (
        tmp_path / "a.csv",
        tmp_path / "a.json",
    )
    assert output_paths(tmp_path / "set", None) == (
        Path("set-detections.csv"),
        Path("set-detections.json"),
    )


def test_run_of_a_missing_dataset_fails_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", str(tmp_path / "nothing"), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("kvres run: ")
    assert "not a folder, expected a dataset folder" in err


def test_run_with_an_unknown_model_set_fails_with_one_line(
    mission: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["run", str(mission), "--out", str(tmp_path / "o"), "--model-set", "hips"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert err == "kvres run: model set 'hips' is not in the dataset; it has ['atlo', 'tilted']\n"
