"""The diagnosis end to end: rendered images -> detector -> shipped acceptance -> diagnose.

Small simulated missions (60 full-resolution poses, no landing shift, a few shadows and
low-contrast plates), each with one hidden cause of real-rover size, and a null one:

- a joint-3 encoder offset of 3.5 mrad from sol 400, diagnosed by ``kvres diagnose``;
- a right-camera rotation of 0.31 degrees from sol 300, diagnosed by ``kvres diagnose``
  (the extended model is a camera model set);
- an elbow (joint-3) compliance 60 % above the nominal, present throughout, diagnosed through
  the library (:func:`~kvres_core.pipeline.process_dataset` and
  :func:`~kvres_core.diagnosis.results.diagnose_results`; marked slow: the file takes 4 to 10
  minutes on two shared cores, each mission about 1.5 to 2.5 of them);
- two at once, diagnosed through the library (marked slow: about a minute): a right-camera
  rotation of 0.31 degrees from sol 450 and a joint-3 offset of -3 mrad throughout; both are
  found, in the order of their strength, each with its size (and the rotation with its onset);
- no effect, run by ``kvres run``: no finding.

The diagnosis sees only the measured image positions of the accepted detections; the truth is
read here only to score it: the top finding (or its ``confounded_with`` group) names the
hidden cause, its estimate lies within 3 standard errors and 15 % of the truth, the onset
within 5 % of the sol range, and the gain is positive.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli import main
from kvres_core.arm.kinematics import read_arm
from kvres_core.camera import read_model, rotate_model
from kvres_core.diagnosis.results import diagnose_results, diagnosis_section
from kvres_core.io.dataset import read_dataset
from kvres_core.pipeline import process_dataset
from kvres_core.sim import Effect, NuisanceRates, parse_effect, simulate
from tests.diagnose_scenes import effect_strength

N_POSES = 60
EFFECT = "joint_offset:joint=3,offset_rad=0.0035,onset_sol=400"
CAMERA_EFFECT = "camera_rotation:camera=right,rotation_rad=[0.001,0.005,0.002],onset_sol=300"
#: the merb elbow's nominal compliance is 2.491e-3 rad/(N m): the true elbow is 60 % softer
COMPLIANCE_EFFECT = "joint_compliance:joint=3,compliance_rad_per_nm=0.0014946"
#: two at once: a right-camera rotation (0.31 degrees) from sol 450 and an elbow offset
PAIR_EFFECTS = (
    "camera_rotation:camera=right,rotation_rad=[0.002,-0.004,0.003],onset_sol=450",
    "joint_offset:joint=3,offset_rad=-0.003",
)
#: a few nuisances for the acceptance rule to judge
NUISANCES = dataclasses.replace(NuisanceRates.none(), shadow=0.05, low_contrast=0.05)


def _mission(root: Path, seed: int, effects: list[str]) -> Path:
    simulate(
        "mission",
        seed=seed,
        out_dir=root,
        n_poses=N_POSES,
        effects=effects,
        resolution="full",
        with_landing_shift=False,
        nuisances=NUISANCES,
    )
    return root


def _kvres_diagnose(
    factory: pytest.TempPathFactory, name: str, seed: int, effects: list[str]
) -> tuple[Path, Path, str]:
    base = factory.mktemp(name)
    mission = _mission(base / "mission", seed, effects)
    out = base / "diagnosis"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = main(["diagnose", str(mission), "--out", str(out), "--workers", "2"])
    assert status == 0
    return mission, out, printed.getvalue()


def _check_top_finding(section: dict[str, Any], effect: Effect, mission: Path) -> dict[str, Any]:
    """The issue's requirements on the top finding for ``effect``; returns the matching entry."""
    assert section["ok"], section["reason"]
    assert section["model_set"] == "atlo"
    return _check_finding(section, section["findings"][0], effect, mission)


def _check_finding(
    section: dict[str, Any], top: dict[str, Any], effect: Effect, mission: Path
) -> dict[str, Any]:
    """The requirements on the finding ``top`` (an entry of ``section``) for ``effect``."""
    group = [top, *top["confounded_with"]]
    params = dict(effect.params)
    match = [f for f in group if f["cause"] == effect.cause and f["params"] == params]
    assert match, [(f["cause"], f["params"]) for f in group]
    truth = np.asarray(effect.estimate)
    (estimate,) = match[0]["estimate"].values()
    error = np.atleast_1d(np.asarray(estimate)) - truth
    assert np.linalg.norm(error) <= 0.15 * np.linalg.norm(truth), estimate
    if match[0] is top:
        (stderr,) = top["stderr"].values()
        assert np.all(np.abs(error) <= 3.0 * np.asarray(stderr)), (estimate, stderr)
    sols = [p.sol for p in read_dataset(mission).poses]
    if effect.onset_sol is None:
        assert top["onset_sol"] is None, top["onset_sol"]
    else:
        assert top["onset_sol"] is not None
        tolerance = 0.05 * (max(sols) - min(sols))
        assert abs(top["onset_sol"] - effect.onset_sol) <= tolerance, top["onset_sol"]
    assert top["drift_per_sol"] is None
    assert top["gain"] > 0.0
    assert top["test_mean_mm_after"] < section["baseline"]["test_mean_mm"]
    return dict(match[0])


@pytest.fixture(scope="module")
def offset_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    return _kvres_diagnose(tmp_path_factory, "e2e_offset", 31, [EFFECT])


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    return _kvres_diagnose(tmp_path_factory, "e2e_camera", 33, [CAMERA_EFFECT])


@pytest.fixture(scope="module")
def null_report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("e2e_null")
    mission = _mission(base / "mission", 32, [])
    out = base / "run"
    assert main(["run", str(mission), "--out", str(out), "--workers", "2"]) == 0
    report: dict[str, Any] = json.loads((out / "report.json").read_text(encoding="utf-8"))
    return report


def test_hidden_joint_offset_is_the_top_finding_with_its_size_onset_and_gain(
    offset_run: tuple[Path, Path, str],
) -> None:
    mission, out, _ = offset_run
    section = json.loads((out / "diagnosis.json").read_text(encoding="utf-8"))
    _check_top_finding(section, parse_effect(EFFECT), mission)


def test_diagnose_prints_the_findings_and_writes_the_extended_arm(
    offset_run: tuple[Path, Path, str],
) -> None:
    mission, out, printed = offset_run
    assert " 1. joint_offset of joint 3: offset +3." in printed  # mrad, of 3.5 hidden
    assert "    from sol " in printed and "    gain " in printed
    nominal = read_dataset(mission).arm
    extended = read_arm(out / "arm.json")
    shift = extended.joints[2].theta_offset_rad - nominal.joints[2].theta_offset_rad
    assert shift == pytest.approx(0.0035, rel=0.15)  # the arm as it is after the onset
    assert not (out / "cameras").exists()  # no camera finding, no camera model set
    structure = json.loads((out / "structure.json").read_text(encoding="utf-8"))
    residual = structure["nominal"]["residuals"]["residual_mm"]
    assert len(residual) == len(structure["pose_id"]) > 0.8 * N_POSES
    after = structure["extended"]["residuals"]["residual_mm"]
    sol = np.array(structure["nominal"]["factors"]["sol"])
    late = sol >= 450
    assert np.mean(np.array(after)[late]) < 0.5 * np.mean(np.array(residual)[late])


def test_hidden_right_camera_rotation_is_the_top_finding_with_its_onset(
    camera_run: tuple[Path, Path, str],
) -> None:
    mission, out, _ = camera_run
    section = json.loads((out / "diagnosis.json").read_text(encoding="utf-8"))
    _check_top_finding(section, parse_effect(CAMERA_EFFECT), mission)


def test_diagnosed_camera_rotation_is_saved_as_a_camera_model_set(
    camera_run: tuple[Path, Path, str],
) -> None:
    mission, out, printed = camera_run
    assert " 1. camera_rotation of the right camera: rotation (" in printed
    assert not (out / "arm.json").exists()  # no arm finding, no arm model
    nominal = read_dataset(mission).model_sets["atlo"]
    folder = out / "cameras" / "atlo-diagnosed"
    left = read_model(next(folder.glob("left.*")))
    right = read_model(next(folder.glob("right.*")))
    np.testing.assert_allclose(left.a, nominal.left.a, atol=1e-12)  # the left camera kept
    truth = rotate_model(nominal.right, parse_effect(CAMERA_EFFECT).estimate)
    turned = np.degrees(np.arccos(np.clip(np.dot(truth.a, nominal.right.a), -1.0, 1.0)))
    off = np.degrees(np.arccos(np.clip(np.dot(right.a, truth.a), -1.0, 1.0)))
    assert turned > 0.1 and off < 0.15 * turned, (turned, off)  # the right camera as it is now


@pytest.mark.slow
def test_hidden_elbow_compliance_is_found_through_the_library(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    mission = _mission(tmp_path_factory.mktemp("e2e_compliance") / "m", 34, [COMPLIANCE_EFFECT])
    dataset = read_dataset(mission)
    results = process_dataset(dataset, model_set_name="atlo", max_workers=2)
    outcome = diagnose_results(dataset, results, model_set="atlo", seed=0)
    section = diagnosis_section(outcome)
    _check_top_finding(section, parse_effect(COMPLIANCE_EFFECT), mission)
    extended = outcome.diagnosis.extended_arm(outcome.last_sol)
    softer = extended.joints[2].compliance_rad_per_nm / dataset.arm.joints[2].compliance_rad_per_nm
    assert softer == pytest.approx(1.6, abs=0.15 * 0.6), softer


@pytest.mark.slow
def test_two_hidden_causes_are_both_found_in_order_of_strength(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    effects = [parse_effect(e) for e in PAIR_EFFECTS]
    mission = _mission(tmp_path_factory.mktemp("e2e_pair") / "m", 35, list(PAIR_EFFECTS))
    dataset = read_dataset(mission)
    results = process_dataset(dataset, model_set_name="atlo", max_workers=2)
    outcome = diagnose_results(dataset, results, model_set="atlo", seed=0)
    section = diagnosis_section(outcome)
    assert section["ok"], section["reason"]
    findings = section["findings"]
    assert len(findings) >= 2, [f["cause"] for f in findings]
    # strongest first by the truth: the shift each effect alone makes on the measured poses
    meas = outcome.measurements
    assert meas is not None
    by_truth = sorted(effects, key=lambda e: -effect_strength(outcome.diagnosis.nominal, meas, e))
    for rank, effect in enumerate(by_truth):
        _check_finding(section, findings[rank], effect, mission)
    gains = [f["gain"] for f in findings[:2]]
    assert gains[1] > gains[0] > 0.0  # cumulative: the second adds to the first


def test_null_mission_reports_no_finding(null_report: dict[str, Any]) -> None:
    section = null_report["diagnosis"]
    assert section["ok"], section["reason"]
    assert section["model_set"] == "atlo"
    assert set(section["baseline"]) == {"train_rms_px", "test_rms_px", "test_mean_mm"}
    assert section["findings"] == []
    accepted = null_report["model_sets"]["atlo"]["accepted"]
    assert accepted > 0.8 * N_POSES
