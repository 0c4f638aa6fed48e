"""Diagnosis on synthetic measurements with hidden causes: found, estimated, timed, gained."""

from __future__ import annotations

import dataclasses
import doctest
import importlib
from pathlib import Path

import numpy as np
import pytest

import kvres_core.diagnosis.diagnose as diagnose_module
from kvres_core.arm.kinematics import read_arm, write_arm
from kvres_core.diagnosis.causes import Cause, Measurements, cause_jacobians
from kvres_core.diagnosis.diagnose import Diagnosis, Finding, diagnose, split_train_test
from kvres_core.io.dataset import ModelSet
from kvres_core.sim import Effect, parse_effect
from tests.diagnose_scenes import Scene, make_scene

SOL_RANGE = 900.0


def run(scene: Scene, **options: object) -> Diagnosis:
    w = scene.nominal
    assert w.left is not None and w.right is not None
    return diagnose(
        scene.measurements,
        arm=w.arm,
        fiducials=dict(w.targets),
        model_set=ModelSet("atlo", w.left, w.right),
        **options,  # type: ignore[arg-type]
    )


def _cause_of(effect: Effect) -> Cause:
    return Cause(effect.cause, effect.params)


def _matching(finding: Finding, effect: Effect) -> tuple[np.ndarray, np.ndarray | None]:
    """The estimate of ``effect``'s cause in the finding or its confounded group (sign kept)."""
    target = _cause_of(effect)
    if finding.cause == target:
        return finding.estimate, finding.stderr
    for other in finding.confounded_with:
        if other.cause == target:
            return other.estimate, None
    raise AssertionError(f"{target.label} is not {finding.cause.label} nor confounded with it")


def _check_found(finding: Finding, effect: Effect) -> None:
    """The required assertions: cause, estimate within 3 se and 15 %, onset, drift, gain."""
    estimate, stderr = _matching(finding, effect)
    truth = np.asarray(effect.estimate)
    if effect.drift_per_sol is None:
        assert np.linalg.norm(estimate - truth) <= 0.15 * np.linalg.norm(truth), (estimate, truth)
        if stderr is not None:
            assert np.all(np.abs(estimate - truth) <= 3.0 * stderr + 1e-12), (
                estimate,
                truth,
                stderr,
            )
    else:
        assert finding.drift_per_sol is not None and finding.cause == _cause_of(effect)
        rate, rate_true = finding.drift_per_sol, np.asarray(effect.drift_per_sol)
        assert np.linalg.norm(rate - rate_true) <= 0.15 * np.linalg.norm(rate_true), rate
        assert finding.drift_stderr is not None
        assert np.all(np.abs(rate - rate_true) <= 3.0 * finding.drift_stderr), rate
    if effect.onset_sol is None:
        assert finding.onset_sol is None
    else:
        assert finding.onset_sol is not None
        assert abs(finding.onset_sol - effect.onset_sol) <= 0.05 * SOL_RANGE
        lo, hi = finding.onset_range or (0, 0)
        assert lo <= finding.onset_sol <= hi
    assert finding.gain > 0.0


SINGLE = [
    ("camera_rotation:camera=right,rotation_rad=[0.0015,0.004,-0.003]", 1),  # 0.3 deg
    ("camera_rotation:camera=left,rotation_rad=[0.0,0.0,0.0025]", 2),  # 0.14 deg
    ("joint_offset:joint=2,offset_rad=0.002", 3),
    ("joint_offset:joint=3,offset_rad=0.004", 4),
    ("joint_compliance:joint=3,compliance_rad_per_nm=0.0015", 5),  # +60 %
    ("joint_compliance:joint=2,compliance_rad_per_nm=-0.0003", 6),  # -50 %
    ("tool_offset:fiducial=mbcp,translation_m=[0.002,-0.003,0.001]", 7),
    ("link_length:joint=2,term=a,delta_m=0.002", 8),
    ("link_length:joint=3,term=d,delta_m=-0.0015", 9),  # d2 = d3 = d4 here: confounded
    ("joint_offset:joint=1,offset_rad=0.003", 10),  # = base rotation about z: confounded
    ("camera_translation:camera=head,translation_m=[0.002,0,-0.001]", 11),  # = base translation
]


@pytest.mark.parametrize(("text", "seed"), SINGLE)
def test_single_cause_is_found_with_its_estimate_and_a_gain(text: str, seed: int) -> None:
    effect = parse_effect(text)
    result = run(make_scene([effect], seed=seed, n_poses=200, pose_seed=0))
    assert result.ok and result.findings, text
    _check_found(result.findings[0], effect)


ONSETS = [
    ("joint_offset:joint=2,offset_rad=0.003,onset_sol=400", 21),
    ("camera_rotation:camera=head,rotation_rad=[0,0.004,0.002],onset_sol=250", 22),
    ("joint_offset:joint=2,drift_per_sol=5e-6", 23),
    ("tool_offset:fiducial=mbcp,translation_m=[0.003,0,0],onset_sol=600", 24),
]


@pytest.mark.parametrize(("text", "seed"), ONSETS)
def test_onsets_and_drifts_are_timed(text: str, seed: int) -> None:
    effect = parse_effect(text)
    result = run(make_scene([effect], seed=seed, n_poses=200, pose_seed=1))
    assert result.findings, text
    _check_found(result.findings[0], effect)
    assert result.findings[0].form == ("drift" if effect.drift_per_sol else "step")


LATE = [
    ("joint_offset:joint=2,offset_rad=0.003,onset_sol=795", 202, 2),
    ("camera_rotation:camera=right,rotation_rad=[0.001,0.004,0.002],onset_sol=795", 204, 0),
    ("tool_offset:fiducial=mbcp,translation_m=[0.003,0,0.001],onset_sol=790", 209, 1),
]


@pytest.mark.parametrize(("text", "seed", "pose_seed"), LATE)
def test_late_onset_in_a_small_mission_is_timed(text: str, seed: int, pose_seed: int) -> None:
    # the last 12 % of the sols hold about 11 of 90 poses: the split must leave some of them
    # on both sides, and the onset scan must accept a step with that few after it
    effect = parse_effect(text)
    scene = make_scene([effect], seed=seed, n_poses=90, pose_seed=pose_seed)
    assert effect.onset_sol is not None
    after = int(np.sum(scene.measurements.sol >= effect.onset_sol))
    assert 9 <= after <= 14, after
    result = run(scene, seed=pose_seed)
    assert result.findings, text
    _check_found(result.findings[0], effect)
    assert result.findings[0].form == "step"


def test_default_split_is_spread_over_the_sols() -> None:
    sol = np.sort(np.random.default_rng(3).integers(0, 900, 90)).astype(float)
    for seed in range(5):
        train = split_train_test(90, test_fraction=0.3, seed=seed, sol=sol[::-1].copy())
        assert np.sum(~train) == 27
        # every tenth of the mission (9 poses by sol) holds 2 to 4 of the held-out ones
        held = (~train)[::-1]
        counts = [int(np.sum(held[i : i + 9])) for i in range(0, 90, 9)]
        assert min(counts) >= 2 and max(counts) <= 4, counts
    masks = {tuple(split_train_test(90, seed=s, sol=sol)) for s in range(5)}
    assert len(masks) == 5  # the seed still draws the split
    assert np.array_equal(
        split_train_test(90, seed=7, sol=sol), split_train_test(90, seed=7, sol=sol)
    )
    with pytest.raises(ValueError, match="sol must have shape"):
        split_train_test(90, sol=sol[:5])


def test_two_causes_at_once_are_both_found() -> None:
    effects = [
        parse_effect("camera_rotation:camera=left,rotation_rad=[0.002,-0.004,0.002],onset_sol=500"),
        parse_effect("joint_compliance:joint=2,compliance_rad_per_nm=0.0004"),
    ]
    result = run(make_scene(effects, seed=31, n_poses=200, pose_seed=1))
    assert len(result.findings) == 2
    by_cause = {f.cause: f for f in result.findings}
    for effect in effects:
        _check_found(by_cause[_cause_of(effect)], effect)
    gains = [f.gain for f in result.findings]
    assert gains[1] > gains[0] > 0.0  # cumulative: the second finding adds to the first


def test_null_datasets_give_no_findings() -> None:
    found = [
        len(run(make_scene([], seed=100 + s, n_poses=120, pose_seed=3)).findings) for s in range(20)
    ]
    assert sum(n > 0 for n in found) <= 1  # false discovery <= 5 %
    assert sum(found) <= 1


def test_report_has_exactly_the_spec_keys() -> None:
    effect = parse_effect("joint_offset:joint=3,offset_rad=0.004,onset_sol=300")
    report = run(make_scene([effect], seed=41, n_poses=150, pose_seed=2)).to_report()
    assert report["model_set"] == "atlo"
    assert set(report["baseline"]) == {"train_rms_px", "test_rms_px", "test_mean_mm"}
    assert report["baseline"]["test_rms_px"] > 0.2  # the effect shows over 0.2 px noise
    (finding,) = report["findings"]
    spec_keys = {
        "cause", "params", "estimate", "stderr", "onset_sol", "drift_per_sol",
        "test_mean_mm_after", "gain", "confounded_with",
    }  # fmt: skip
    assert spec_keys <= set(finding)
    assert finding["cause"] == "joint_offset" and finding["params"] == {"joint": 3}
    assert set(finding["estimate"]) == {"offset_rad"} and isinstance(finding["onset_sol"], int)
    assert finding["drift_per_sol"] is None
    assert report["held_out"]["extended"]["mean_mm"] < report["held_out"]["nominal"]["mean_mm"]


def test_extended_model_saves_as_an_arm_and_camera_set(tmp_path: Path) -> None:
    effects = [
        parse_effect("joint_offset:joint=2,offset_rad=0.003"),
        parse_effect("camera_rotation:camera=right,rotation_rad=[0,0.004,0]"),
        parse_effect("tool_offset:fiducial=mbcp,translation_m=[0.003,0,0]"),
    ]
    scene = make_scene(effects, seed=51, n_poses=200, pose_seed=0)
    result = run(scene)
    assert {f.cause.cause for f in result.findings} >= {"joint_offset", "camera_rotation"}
    arm = result.extended_arm(900.0)
    write_arm(arm, tmp_path / "arm.json")
    again = read_arm(tmp_path / "arm.json")
    nominal = scene.nominal.arm
    assert again.joints[1].theta_offset_rad - nominal.joints[1].theta_offset_rad == pytest.approx(
        0.003, rel=0.1
    )
    # the plate offset is folded into the tool transform: 3 mm along tool x
    shift = np.asarray(again.tool.xyz_m) - np.asarray(nominal.tool.xyz_m)
    assert np.linalg.norm(shift) == pytest.approx(0.003, rel=0.15)
    cams = result.extended_cameras(900.0)
    right = cams["right"]
    assert right is not None and scene.nominal.right is not None
    turn = np.arcsin(np.linalg.norm(np.cross(scene.nominal.right.a, right.a)))
    assert turn == pytest.approx(0.004, rel=0.15)


def test_too_few_poses_is_a_value_not_an_exception() -> None:
    scene = make_scene([], seed=61, n_poses=150, pose_seed=2)
    meas = scene.measurements.subset(np.arange(6))
    w = scene.nominal
    assert w.left is not None and w.right is not None
    result = diagnose(
        meas, arm=w.arm, fiducials=dict(w.targets), model_set=ModelSet("atlo", w.left, w.right)
    )
    assert not result.ok and "too few poses" in result.reason and result.findings == ()


def test_bad_arguments_raise() -> None:
    scene = make_scene([], seed=61, n_poses=150, pose_seed=2)
    w = scene.nominal
    with pytest.raises(ValueError, match="model_set is required"):
        diagnose(scene.measurements, arm=w.arm, fiducials=dict(w.targets))
    with pytest.raises(ValueError, match="forms must be"):
        run(scene, forms=("sometimes",))
    with pytest.raises(ValueError, match="train must have shape"):
        run(scene, train=np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="test_fraction"):
        split_train_test(10, test_fraction=1.5)
    with pytest.raises(ValueError, match="give either"):
        Measurements(np.zeros((2, 5)), [0, 1], ["mbcp"] * 2)


def test_public_api_is_exported() -> None:
    modules = (
        "diagnose",
        "selection",
        "causes",
        "changepoint",
        "findings",
        "measurements",
        "results",
    )
    for module in (f"kvres_core.diagnosis.{m}" for m in modules):
        mod = importlib.import_module(module)
        for name in mod.__all__:
            assert hasattr(mod, name), (module, name)
    assert diagnose_module.FORMS == ("constant", "step", "drift", "step_drift")


def test_changepoint_docstring_runs() -> None:
    result = doctest.testmod(importlib.import_module("kvres_core.diagnosis.changepoint"))
    assert result.attempted > 0 and result.failed == 0


def test_a_cause_confounded_with_the_first_finding_is_still_found_after_it() -> None:
    # a joint-2 offset and a right-camera pan look alike; once the offset is in the model the
    # pan is what is left, and must be found rather than stand-ins of it
    effects = [
        parse_effect("joint_offset:joint=2,offset_rad=0.003"),
        parse_effect("camera_rotation:camera=right,rotation_rad=[0,0.004,0]"),
    ]
    result = run(make_scene(effects, seed=5, n_poses=120, pose_seed=0))
    assert len(result.findings) == 2
    by_cause = {f.cause: f for f in result.findings}
    for effect in effects:
        _check_found(by_cause[_cause_of(effect)], effect)


def test_standard_error_allows_for_a_systematic_detector_error() -> None:
    # a detector error of rms 0.01 px per number, aligned with the cause's own columns (the
    # worst case), on 0.03 px of noise: the estimate moves by many statistical standard
    # errors, and by at most about one once the systematic error is allowed for
    effect = parse_effect("joint_compliance:joint=3,compliance_rad_per_nm=0.0015")
    scene = make_scene([effect], seed=71, n_poses=60, pose_seed=2, noise_px=0.03)
    meas = scene.measurements
    (jac,) = cause_jacobians(scene.nominal, meas, [Cause(effect.cause, effect.params)]).values()
    column = jac[:, :, 0]
    bias = 0.01 * np.sqrt(column.size) * column / np.linalg.norm(column)
    uv = meas.observed() + bias
    biased = dataclasses.replace(meas, uv_left=uv[:, :2], uv_right=uv[:, 2:])
    scene = dataclasses.replace(scene, measurements=biased)
    z = {}
    for systematic in (0.0, 0.01):
        (finding,) = run(scene, systematic_px=systematic).findings
        assert finding.cause == Cause(effect.cause, effect.params)
        z[systematic] = float(abs(finding.estimate[0] - effect.estimate[0]) / finding.stderr[0])
    assert z[0.0] > 3.5 and z[0.01] < 1.5, z
    with pytest.raises(ValueError, match="systematic_px"):
        run(scene, systematic_px=-1.0)


def _with_bias(scene: Scene, column: np.ndarray, rms_px: float) -> Scene:
    """The scene with a systematic error of ``rms_px`` per number along ``column`` (N, 4)."""
    meas = scene.measurements
    uv = meas.observed() + rms_px * np.sqrt(column.size) * column / np.linalg.norm(column)
    biased = dataclasses.replace(meas, uv_left=uv[:, :2], uv_right=uv[:, 2:])
    return dataclasses.replace(scene, measurements=biased)


def test_a_systematic_error_does_not_pass_for_a_drift_after_a_step() -> None:
    # a detector error of rms 0.01 px per number shaped as a drift after the step (the worst
    # case: the drift column with the step's part removed), on 0.02 px of noise: taken for a
    # drift of the offset unless the selection allows for it
    effect = parse_effect("joint_offset:joint=3,offset_rad=0.0035,onset_sol=400")
    scene = make_scene([effect], seed=73, n_poses=60, pose_seed=1, noise_px=0.02)
    meas = scene.measurements
    (jac,) = cause_jacobians(scene.nominal, meas, [_cause_of(effect)]).values()
    after = meas.sol >= 400
    step = (jac[:, :, 0] * after[:, None]).ravel()
    ramp = (jac[:, :, 0] * (after * (meas.sol - 400.0) / SOL_RANGE)[:, None]).ravel()
    drift_only = ramp - step * (step @ ramp) / (step @ step)
    scene = _with_bias(scene, drift_only.reshape(jac.shape[:2]), 0.01)
    forms = {}
    for systematic in (0.0, 0.01):
        (finding,) = run(scene, systematic_px=systematic).findings
        assert finding.cause == _cause_of(effect)
        forms[systematic] = finding
    assert forms[0.0].form == "step_drift", forms[0.0].form
    assert forms[0.01].form == "step"
    _check_found(forms[0.01], effect)


def test_a_systematic_error_alone_gives_no_finding() -> None:
    # no effect, a detector error of rms 0.01 px per number along a head-camera translation's
    # columns (the worst case for that cause), on 0.02 px of noise
    scene = make_scene([], seed=74, n_poses=60, pose_seed=3, noise_px=0.02)
    meas = scene.measurements
    cause = Cause("camera_translation", (("camera", "head"),))
    (jac,) = cause_jacobians(scene.nominal, meas, [cause]).values()
    scene = _with_bias(scene, jac @ np.array([1.0, -0.5, 0.3]), 0.01)
    found = {s: run(scene, systematic_px=s).findings for s in (0.0, 0.01)}
    assert found[0.0] and cause in found[0.0][0].names(), [f.cause.label for f in found[0.0]]
    assert found[0.01] == ()
