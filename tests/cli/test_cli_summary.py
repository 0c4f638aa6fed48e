"""What ``kvres run``, ``diagnose`` and ``refit`` print, and ``--quiet`` / ``--json``.

The mission is measurement-only (measurements.csv, no images, so no detection): 120 MER-1
placements whose elbow (joint 3) reads 4 mrad short from sol 400, seen with 0.15 px noise
(``tests.diagnose_scenes``). The summary must name that effect in readable units with the
figures the report holds.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from app.cli.progress import progress_bar
from app.cli.report_text import diagnosis_lines, finding_lines, run_summary, unexplained_lines
from kvres_core.io.dataset import DatasetMeta, Measurement, ModelSet, Pose, write_dataset
from tests.diagnose_scenes import _rig, make_scene

EFFECT = "joint_offset:joint=3,offset_rad=0.004,onset_sol=400"
N_POSES = 120


def write_scene(root: Path, effects: list[str], *, seed: int = 5) -> Path:
    """A v1 dataset of the scene's measured positions (no images)."""
    m = make_scene(effects, seed=seed, n_poses=N_POSES, noise_px=0.15).measurements
    assert m.uv_left is not None and m.uv_right is not None and m.pose_id is not None
    assert m.attitude_rad is not None and m.lmst_h is not None and m.temperature_c is not None
    poses, found = [], []
    for i, pid in enumerate(m.pose_id):
        poses.append(
            Pose(
                pid,
                int(m.sol[i]),
                "full",
                m.joint_angles[i],
                lmst_h=float(m.lmst_h[i]),
                temperature_c=float(m.temperature_c[i]),
                roll_rad=float(m.attitude_rad[i, 0]),
                pitch_rad=float(m.attitude_rad[i, 1]),
            )
        )
        for camera, uv in (("left", m.uv_left[i]), ("right", m.uv_right[i])):
            found.append(Measurement(pid, camera, "mbcp", float(uv[0]), float(uv[1]), None))
    rig = _rig()
    write_dataset(
        root,
        meta=DatasetMeta(name="scene", rig="merb"),
        fiducials=rig.fiducials,
        arm=rig.arm,
        model_sets=[ModelSet("atlo", rig.left, rig.right)],
        poses=poses,
        measurements=found,
    )
    return root


def run_cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(args)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scene(tmp_path_factory.mktemp("summary") / "scene", [EFFECT])


@pytest.fixture(scope="module")
def run_printed(mission: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("summary_run") / "run"
    status, printed, _ = run_cli(["run", str(mission), "--out", str(out), "--workers", "1"])
    assert status == 0
    return out, printed


def _report(out: Path) -> dict[str, Any]:
    report: dict[str, Any] = json.loads((out / "report.json").read_text(encoding="utf-8"))
    return report


def test_run_summary_names_the_hidden_offset_in_mrad_with_its_onset_and_gain(
    run_printed: tuple[Path, str],
) -> None:
    out, printed = run_printed
    match = re.search(
        r"^ 1\. joint_offset of joint 3: offset \+([\d.]+) ± ([\d.]+) mrad \(\+[\d.]+°\)$",
        printed,
        re.MULTILINE,
    )
    assert match is not None, printed
    offset_mrad, stderr_mrad = float(match[1]), float(match[2])
    assert abs(offset_mrad - 4.0) <= max(3 * stderr_mrad, 0.15 * 4.0)
    onset = re.search(r"^    from sol (\d+) \(95 % range (\d+)-(\d+)\)$", printed, re.MULTILINE)
    assert onset is not None and abs(int(onset[1]) - 400) <= 45, printed
    top = _report(out)["diagnosis"]["findings"][0]
    # the printed figures are the report's, in mrad
    assert offset_mrad == pytest.approx(1e3 * top["estimate"]["offset_rad"], abs=5e-4)
    assert stderr_mrad == pytest.approx(1e3 * top["stderr"]["offset_rad"], abs=5e-4)
    assert int(onset[1]) == top["onset_sol"]
    assert f"    gain {top['gain']:.2f}: held-out mean residual " in printed


def test_run_summary_has_the_model_set_table_refit_and_files(
    run_printed: tuple[Path, str],
) -> None:
    out, printed = run_printed
    report = _report(out)
    lines = printed.splitlines()
    assert lines[0] == f"dataset scene: {N_POSES} poses"
    assert lines[1].split() == [
        "model", "set", "detected", "accepted", "mean", "mm", "median", "mm", "p95", "mm",
        "over", "10", "mm",
    ]  # fmt: skip
    atlo = report["model_sets"]["atlo"]
    row = lines[2].split()
    assert row[:3] == ["atlo", str(atlo["detected"]), str(atlo["accepted"])]
    assert row[3] == f"{atlo['mean_mm']:.2f}" and row[6] == f"{atlo['frac_over_spec']:.1%}"
    refit = report["refit"]
    assert (
        f"refit atlo -> refit on {refit['train']['poses']} training poses up to sol "
        f"{refit['train']['sol_max']}: held-out mean residual "
        f"{refit['test']['mean_mm_before']:.2f} -> {refit['test']['mean_mm_after']:.2f} mm"
    ) in printed
    assert lines[-1] == f"wrote {out / 'report.json'} and {out / 'export'}"


def test_run_json_prints_the_report_and_quiet_prints_nothing(
    mission: Path, run_printed: tuple[Path, str], tmp_path: Path
) -> None:
    status, printed, _ = run_cli(["run", str(mission), "--out", str(tmp_path / "j"), "--json"])
    assert status == 0
    assert json.loads(printed) == _report(tmp_path / "j")
    assert json.loads(printed)["diagnosis"] == _report(run_printed[0])["diagnosis"]
    status, printed, err = run_cli(["run", str(mission), "--out", str(tmp_path / "q"), "--quiet"])
    assert status == 0 and printed == "" and err == ""
    assert (tmp_path / "q" / "report.json").is_file()
    stream = io.StringIO()  # --quiet lasts one command, not the process
    with progress_bar("next", stream=stream, interval_s=0.0) as progress:
        progress(1, 1)
    assert stream.getvalue().startswith("next: 1 pose in ")


def test_diagnose_prints_the_same_finding_as_run(
    mission: Path, run_printed: tuple[Path, str], tmp_path: Path
) -> None:
    status, printed, _ = run_cli(["diagnose", str(mission), "--out", str(tmp_path / "d")])
    assert status == 0
    finding = [line for line in run_printed[1].splitlines() if line.startswith(" 1. ")]
    assert finding and finding[0] in printed.splitlines()
    status, printed, _ = run_cli(["diagnose", str(mission), "--out", str(tmp_path / "d"), "--json"])
    section = json.loads(printed)
    assert section == json.loads((tmp_path / "d" / "diagnosis.json").read_text(encoding="utf-8"))
    assert section["findings"][0]["cause"] == "joint_offset"


def test_refit_prints_before_and_after_and_json(mission: Path, tmp_path: Path) -> None:
    args = ["refit", str(mission), "--measured", "--sol-max", "500", "--out"]
    status, printed, _ = run_cli([*args, str(tmp_path / "r")])
    assert status == 0
    match = re.search(
        r"refit atlo -> hips on (\d+) training poses: held-out mean "
        r"residual ([\d.]+) -> ([\d.]+) mm over (\d+) held-out poses",
        printed,
    )
    assert match is not None, printed
    status, printed, _ = run_cli([*args, str(tmp_path / "r2"), "--json"])
    document = json.loads(printed)
    assert document["comparison"]["held_out"] is True
    assert document["comparison"]["rows"] == int(match[4])


# --- the text of report sections built by hand (driver, unexplained) --------------------------


def test_finding_with_a_temperature_driver_and_confound_reads_in_mrad_per_kelvin() -> None:
    finding = {
        "cause": "camera_rotation",
        "params": {"camera": "right"},
        "estimate": {"rotation_rad": [0.0, 0.0044, 0.0]},
        "stderr": {"rotation_rad": [0.0001, 0.0002, 0.0001]},
        "onset_sol": None,
        "drift_per_sol": None,
        "driver": {
            "factor": "temperature_c",
            "reference": -20.0,
            "per_unit": {"rotation_rad": [0.0, 0.00026, 0.0]},
            "per_unit_stderr": {"rotation_rad": [0.00001, 0.00002, 0.00001]},
        },
        "test_mean_mm_after": 1.2,
        "gain": 0.8,
        "confounded_with": [
            {"cause": "camera_translation", "params": {"camera": "right"},
             "estimate": {"translation_m": [0.0, -0.0031, 0.0]}}
        ],
    }  # fmt: skip
    lines = finding_lines(2, finding, baseline_mm=6.0)
    assert lines == [
        " 2. camera_rotation of the right camera: rotation (+0.000, +4.400, +0.000) ± "
        "(0.100, 0.200, 0.100) mrad (|rotation| 0.252°)",
        "    present throughout",
        "    follows temperature_c: (+0.000, +0.260, +0.000) ± (0.010, 0.020, 0.010) mrad per °C "
        "about temperature_c = -20 °C",
        "    gain 0.80: held-out mean residual 6.00 -> 1.20 mm",
        "    or, as well: camera_translation of the right camera, translation "
        "(+0.000, -3.100, +0.000) mm",
    ]


def test_encoder_scale_driver_drift_and_lengths_read_in_their_units() -> None:
    finding = {
        "cause": "link_length",
        "params": {"joint": 2, "term": "a"},
        "estimate": {"delta_m": 0.0021},
        "stderr": {"delta_m": 0.0002},
        "onset_sol": 120,
        "drift_per_sol": 1e-6,
        "drift_stderr": 2e-7,
        "driver": {"factor": "joint2", "reference": 0.0, "per_unit": {"delta_m": 0.001}},
        "gain": 0.5,
    }
    lines = finding_lines(1, finding)
    assert lines[0] == " 1. link_length of joint 2 (a term): length change +2.100 ± 0.200 mm"
    assert lines[1] == "    from sol 120, drifting +0.001 ± 0.000 mm per sol"
    assert lines[2] == "    follows joint2: +1.000 mm per rad about joint2 = 0 rad"
    encoder = {
        "cause": "joint_offset",
        "params": {"joint": 2},
        "estimate": {"offset_rad": 0.0},
        "driver": {"factor": "joint2", "reference": 0.0, "per_unit": {"offset_rad": 0.004}},
    }
    assert finding_lines(1, encoder)[2].endswith(
        "per rad about joint2 = 0 rad (an encoder scale error)"
    )


def test_not_confirmed_findings_are_named_with_their_gain() -> None:
    diagnosis = {
        "model_set": "atlo",
        "baseline": {"test_mean_mm": 2.0, "train_rms_px": 0.3, "test_rms_px": 0.3},
        "findings": [],
        "not_confirmed": [
            {"cause": "link_length", "params": {"joint": 2, "term": "a"}, "gain": -1.24}
        ],
    }
    lines = diagnosis_lines(diagnosis)
    assert "    no effect found beyond noise" in lines
    assert (
        "    not confirmed (no better on held-out data): link_length of joint 2 (a term), "
        "gain -1.24" in lines
    )


def test_unexplained_verdicts_say_whether_something_is_left() -> None:
    left = {"significant": True, "p_value": 0.001, "test_rms_px": 0.21, "noise_rms_px": 0.05,
            "strongest_factor": "temperature_c", "correlation": 0.6}  # fmt: skip
    assert unexplained_lines(left) == [
        "unexplained: the model still misses something (held-out RMS 0.210 px against noise "
        "0.050 px, p = 0.001)",
        "    what is left follows temperature_c most closely (correlation +0.60)",
    ]
    clean = {**left, "significant": False, "p_value": 0.4, "strongest_factor": None}
    assert unexplained_lines(clean) == [
        "unexplained: nothing beyond detection noise (held-out RMS 0.210 px against noise "
        "0.050 px, p = 0.4)"
    ]
    assert unexplained_lines(None) == []


def test_run_summary_of_a_hand_built_report_prints_every_section() -> None:
    report = {
        "dataset": "d",
        "poses": 3,
        "model_sets": {"atlo": {"detected": 3, "accepted": 2, "mean_mm": None, "median_mm": None,
                                "p95_mm": None, "frac_over_spec": None}},
        "diagnosis": {"model_set": "atlo", "ok": True, "baseline": {"test_mean_mm": 2.0},
                      "findings": [], "unexplained": {"significant": False, "test_rms_px": 0.1,
                                                      "noise_rms_px": 0.1}},
    }  # fmt: skip
    report["model_sets"]["atlo"]["orientation"] = {
        "measured": 2, "mean_deg": 1.2, "median_deg": 1.0, "p95_deg": 2.9, "frac_over_spec": 0.0
    }  # fmt: skip
    text = run_summary(report, spec_mm=10.0, written=["a", "b"])
    assert (
        "atlo orientation residual over 2 poses: mean 1.20°, median 1.00°, p95 2.90°, "
        "0.0% over spec"
    ) in text
    assert "atlo              3         2      n/a" in text
    assert "refit: none (too few accepted poses on one side of the split)" in text
    assert "    no effect found beyond noise" in text
    assert "unexplained: nothing beyond detection noise" in text
    assert text.endswith("wrote a and b\n")
    failed = diagnosis_lines({"model_set": "atlo", "ok": False, "reason": "too few poses"})
    assert failed == ["diagnosis of atlo: none (too few poses)"]
