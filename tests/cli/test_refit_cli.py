"""``kvres run``'s refit section and ``kvres refit`` on a small simulated mission.

The mission has the landing shift of the right hazcam that the ``atlo`` models do not know;
the refit sees only the pipeline's accepted detections, never truth.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.cli.refit import read_detect_output
from kvres_core.camera import read_model
from kvres_core.hips.correspondences import correspondences_from_dataset, default_sol_max
from kvres_core.io.dataset import read_dataset
from kvres_core.sim import simulate

N_POSES = 18


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("refit_mission") / "set"
    simulate("mission", seed=11, out_dir=root, n_poses=N_POSES, resolution="mixed")
    return root


@pytest.fixture(scope="module")
def run_out(mission: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("refit_run") / "out"
    assert main(["run", str(mission), "--out", str(out), "--workers", "2"]) == 0
    return out


@pytest.fixture(scope="module")
def report(run_out: Path) -> dict:
    return json.loads((run_out / "report.json").read_text(encoding="utf-8"))


def test_run_refit_section_is_the_spec_one_and_cuts_the_later_residual(report, run_out):
    refit = report["refit"]
    assert list(refit) == ["from_model_set", "new_model_set", "train", "test"]
    assert (refit["from_model_set"], refit["new_model_set"]) == ("atlo", "refit")
    assert list(refit["train"]) == ["sol_max", "poses"]
    assert list(refit["test"]) == ["poses", "mean_mm_before", "mean_mm_after"]
    # the accepted detections are split by sol, all of them used
    accepted = report["model_sets"]["atlo"]["accepted"]
    assert refit["train"]["poses"] + refit["test"]["poses"] == accepted
    export = correspondences_from_dataset(read_dataset(run_out / "export"))
    assert refit["train"]["sol_max"] == default_sol_max(export, 0.6)
    train_poses = np.unique(export.pose_id[export.sol <= refit["train"]["sol_max"]])
    assert refit["train"]["poses"] == train_poses.size
    # the landing shift the atlo models miss is taken out on the later sols
    test = refit["test"]
    assert test["mean_mm_after"] < 0.5 * test["mean_mm_before"]
    # the new set is saved beside the report
    for name in ("left.cahvore", "right.cahvore", "half/left.cahvore", "provenance.json"):
        assert (run_out / "refit" / name).is_file(), name


def test_refit_from_a_detect_output_writes_the_models_and_prints_the_table(
    mission, run_out, report, tmp_path, capsys
):
    out = tmp_path / "hips"
    sol_max = report["refit"]["train"]["sol_max"]
    args = ["refit", str(mission), "--out", str(out), "--sol-max", str(sol_max), "--subset", "pose"]
    assert main([*args, "--detections", str(run_out / "detections" / "atlo.json")]) == 0
    text = capsys.readouterr().out
    assert "refit atlo -> hips (pose, unity, loss linear)" in text
    assert f"held-out rows ({report['refit']['test']['poses']})" in text
    header = text.splitlines()[2].split()
    assert header == ["window", "model", "set", "n", "mean", "median", "std", "p95", "over", "spec"]
    for name in ("left.cahvore", "right.cahvore", "half/left.cahvore", "half/right.cahvore"):
        assert read_model(out / name).xdim > 0
    provenance = json.loads((out / "provenance.json").read_text(encoding="utf-8"))
    assert provenance["from_model_set"] == "atlo" and provenance["subset"] == "pose"
    assert provenance["window"] == {"sol_max": sol_max}
    assert provenance["poses"] == report["refit"]["train"]["poses"]
    document = json.loads((out / "refit.json").read_text(encoding="utf-8"))
    table = document["comparison"]["table"]
    assert document["comparison"]["held_out"] is True
    assert set(table) == {"atlo", "hips"}
    # the same held-out rows, the same refit: the numbers of kvres run's section
    before, after = table["atlo"]["all"]["mean_mm"], table["hips"]["all"]["mean_mm"]
    assert before == pytest.approx(report["refit"]["test"]["mean_mm_before"], rel=1e-9)
    assert after == pytest.approx(report["refit"]["test"]["mean_mm_after"], rel=1e-6)
    right = document["cameras"]["right"]
    assert right["rms_after_px"] < right["rms_before_px"]


def test_refit_of_the_cleaned_export_equals_the_refit_of_the_detections(run_out, tmp_path, capsys):
    by_file, by_export = tmp_path / "a", tmp_path / "b"
    detections = run_out / "detections" / "atlo.csv"
    base = ["refit", str(run_out / "export"), "--subset", "pose", "--name", "hips2"]
    assert main([*base, "--out", str(by_file), "--detections", str(detections)]) == 0
    assert main([*base, "--out", str(by_export), "--measured"]) == 0
    capsys.readouterr()
    for side in ("left", "right"):
        a, b = read_model(by_file / f"{side}.cahvore"), read_model(by_export / f"{side}.cahvore")
        np.testing.assert_allclose(a.a, b.a, atol=1e-12)
        np.testing.assert_allclose(a.c, b.c, atol=1e-12)
    text = json.loads((by_export / "refit.json").read_text(encoding="utf-8"))
    assert text["comparison"]["held_out"] is False


def test_read_detect_output_json_and_csv_agree(run_out):
    a = read_detect_output(run_out / "detections" / "atlo.json")
    b = read_detect_output(run_out / "detections" / "atlo.csv")
    assert [(m.pose_id, m.camera, m.sample, m.line) for m in a] == [
        (m.pose_id, m.camera, m.sample, m.line) for m in b
    ]
    assert len(a) == 2 * len(read_dataset(run_out / "export").poses)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--sol-max", "-1"], "kvres refit: no accepted detection in the window (sol_max=-1) ("),
        (["--subset", "all"], "kvres refit: no model set was made: left camera: "),
        (["--name", "atlo"], "kvres refit: the new model set needs a name the dataset does not"),
        (["--weights", "target"], "kvres refit: --weights target needs --target X,Y,Z"),
        (["--model-set", "nope"], "kvres refit: model set 'nope' is not in the dataset; it has"),
    ],
)
def test_refit_failures_are_one_line(mission, run_out, tmp_path, capsys, extra, message):
    detections = str(run_out / "detections" / "atlo.json")
    args = ["refit", str(mission), "--out", str(tmp_path / "x"), "--detections", detections]
    assert main([*args, *extra]) == 1
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err
    assert not (tmp_path / "x" / "provenance.json").exists()


def test_refit_with_target_weights_names_them_in_the_provenance(mission, run_out, tmp_path):
    detections = str(run_out / "detections" / "atlo.json")
    out = tmp_path / "t"
    args = ["refit", str(mission), "--out", str(out), "--detections", detections]
    assert main([*args, "--weights", "target", "--target", "0.8,0.1,0.2", "--subset", "pose"]) == 0
    provenance = json.loads((out / "provenance.json").read_text(encoding="utf-8"))
    assert provenance["weights"] == "target [0.800, 0.100, 0.200] m, radius 0.1 m"
