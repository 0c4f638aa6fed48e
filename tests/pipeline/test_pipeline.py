"""The per-pose pipeline and batch detection on small simulated datasets, and the shipped rule."""

from __future__ import annotations

import dataclasses
import json
import pickle
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import kvres_core.pipeline as pipeline_module
from benchmarks.fit_acceptance import (
    ACCEPT_ALL,
    CHALLENGE_RATES,
    FIT_TARGET_TYPE1,
    FIXED_THRESHOLDS,
    GOAL_TYPE1,
    label_detections,
    simulate_challenge,
)
from kvres_core.detection.acceptance import evaluate_acceptance
from kvres_core.errors import ConfigurationError
from kvres_core.io.dataset import Dataset, Measurement, read_dataset
from kvres_core.pipeline import (
    DetectOptions,
    PoseResult,
    default_rule,
    judge_dataset,
    process_dataset,
    process_pose,
    save_score_maps,
)
from kvres_core.sim import NuisanceRates, simulate


def _truth(dataset: Dataset) -> dict[str, Any]:
    assert dataset.truth_path is not None
    truth: dict[str, Any] = json.loads(dataset.truth_path.read_text(encoding="utf-8"))
    return truth


def _true_uv(truth: dict[str, Any], pose_id: str, camera: str, fiducial: str) -> np.ndarray:
    pose = next(p for p in truth["poses"] if p["pose_id"] == pose_id)
    entry = next(e for e in pose["cameras"][camera]["fiducials"] if e["fiducial"] == fiducial)
    return np.array(entry["sample_line"], dtype=np.float64)


@pytest.fixture(scope="module")
def clean_sets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Noise-free missions without nuisances or hidden effects: 4 full-resolution poses, 2 half."""
    root = tmp_path_factory.mktemp("clean")
    out = {}
    for resolution, n in (("full", 4), ("half", 2)):
        simulate(
            "mission",
            seed=21,
            out_dir=root / resolution,
            n_poses=n,
            resolution=resolution,
            noise=False,
            nuisances=NuisanceRates.none(),
            with_landing_shift=False,
        )
        out[resolution] = root / resolution
    return out


@pytest.fixture(scope="module")
def clean_full(clean_sets: dict[str, Path]) -> Dataset:
    return read_dataset(clean_sets["full"])


def _run(dataset: Dataset, pose_index: int = 0, **options: Any) -> PoseResult:
    return process_pose(
        dataset.poses[pose_index],
        arm=dataset.arm,
        fiducials=dataset.fiducials,
        model_set=dataset.model_sets["atlo"],
        rule=options.pop("rule", ACCEPT_ALL),
        **options,
    )


def test_pipeline_finds_the_plates_on_noise_free_renders(clean_sets: dict[str, Path]) -> None:
    errors: dict[str, list[float]] = {"full": [], "half": []}
    for resolution, path in clean_sets.items():
        dataset = read_dataset(path)
        truth = _truth(dataset)
        results = process_dataset(dataset, model_set_name="atlo", rule=ACCEPT_ALL, max_workers=1)
        assert [r.pose_id for r in results] == [p.pose_id for p in dataset.poses]
        for result in results:
            assert result.ok, result.reason
            for f in result.fiducials:
                assert f.ok and f.verdict == "accepted"
                for c in (f.left, f.right):
                    assert c.source == "detected"
                    true_uv = _true_uv(truth, result.pose_id, c.camera, f.fiducial)
                    errors[resolution].append(float(np.linalg.norm(c.detected_uv - true_uv)))
                # Vision minus kinematic, in mm; the nominal models are the true ones here.
                assert f.residual_mm == pytest.approx(1000 * np.linalg.norm(f.residual_m))
                # Hundredths of a pixel in the images are millimetres in depth at hazcam range.
                assert np.all(np.abs(f.image_residual_left_px) < 0.1)
                assert np.all(np.abs(f.image_residual_right_px) < 0.1)
                assert f.residual_mm < 5.0 and f.ray_gap_m < 0.0005
    assert len(errors["full"]) == 8 and len(errors["half"]) == 4
    assert np.median(errors["full"]) <= 0.05
    assert max(errors["full"]) <= 0.1
    assert max(errors["half"]) <= 0.1


def test_measured_positions_replace_detection(clean_full: Dataset) -> None:
    pose = clean_full.poses[0]
    detected = _run(clean_full).fiducial("mbcp")
    sample, line = (detected.left.detected_uv + np.array([4.0, 0.0])).tolist()
    given = Measurement(pose.pose_id, "left", "mbcp", sample, line, 0.7)
    result = _run(clean_full, measurements=[given]).fiducial("mbcp")
    assert result.left.source == "measured" and result.left.accepted
    assert result.left.detection is None and result.left.score == 0.7
    np.testing.assert_array_equal(result.left.detected_uv, [sample, line])
    assert result.right.source == "detected"
    np.testing.assert_array_equal(result.right.detected_uv, detected.right.detected_uv)
    # The measured point moved the triangulation: a different residual.
    assert result.ok and abs(result.residual_mm - detected.residual_mm) > 1.0


def test_measured_pose_needs_no_image(clean_full: Dataset) -> None:
    first = _run(clean_full).fiducial("mbcp")
    pose = dataclasses.replace(clean_full.poses[0], left_image=None, right_image=None)
    rows = [
        Measurement(pose.pose_id, c.camera, "mbcp", *c.detected_uv.tolist())
        for c in (first.left, first.right)
    ]
    result = process_pose(
        pose,
        arm=clean_full.arm,
        fiducials=clean_full.fiducials,
        model_set=clean_full.model_sets["atlo"],
        measurements=rows,
        rule=ACCEPT_ALL,
    )
    assert result.ok and result.fiducial("mbcp").accepted
    assert result.fiducial("mbcp").residual_mm == pytest.approx(first.residual_mm)


def test_missing_image_fails_its_pose_with_the_reason(clean_full: Dataset, tmp_path: Path) -> None:
    pose = dataclasses.replace(clean_full.poses[1], left_image=tmp_path / "gone.png")
    result = process_pose(
        pose,
        arm=clean_full.arm,
        fiducials=clean_full.fiducials,
        model_set=clean_full.model_sets["atlo"],
        rule=ACCEPT_ALL,
    )
    assert not result.ok and result.fiducials == ()
    assert result.reason.startswith("left image: ") and "image not found" in result.reason


def test_plate_predicted_out_of_view_fails_its_pose(clean_full: Dataset) -> None:
    pose = clean_full.poses[0]
    away = pose.joint_angles.copy()
    away[0] += 2.0  # the arm swung aside
    result = process_pose(
        dataclasses.replace(pose, joint_angles=away),
        arm=clean_full.arm,
        fiducials=clean_full.fiducials,
        model_set=clean_full.model_sets["atlo"],
        rule=ACCEPT_ALL,
    )
    assert not result.ok
    assert result.reason == (
        "mbcp: left: the plate is not wholly in view; right: the plate is not wholly in view"
    )
    f = result.fiducial("mbcp")
    assert f.verdict == "failed" and f.left.detection is None and f.left.template is not None


def test_bad_image_in_a_batch_fails_only_its_pose(
    clean_sets: dict[str, Path], tmp_path: Path
) -> None:
    copy = shutil.copytree(clean_sets["full"], tmp_path / "set")
    dataset = read_dataset(copy)
    broken = dataset.poses[2]
    assert broken.right_image is not None
    broken.right_image.write_bytes(b"not a png")
    seen: list[tuple[int, int]] = []
    results = process_dataset(
        dataset,
        model_set_name="atlo",
        rule=ACCEPT_ALL,
        max_workers=2,
        progress=lambda done, total: seen.append((done, total)),
    )
    assert [r.ok for r in results] == [True, True, False, True]
    assert results[2].reason.startswith("right image: ") and "cannot decode" in results[2].reason
    assert seen[-1] == (4, 4) and len(seen) == 4


def test_unknown_model_set_is_a_configuration_error(clean_full: Dataset) -> None:
    with pytest.raises(ConfigurationError, match=r"model set 'hips' is not in the dataset"):
        process_dataset(clean_full, model_set_name="hips", rule=ACCEPT_ALL, max_workers=1)


def test_results_pickle_and_score_maps_save(clean_full: Dataset, tmp_path: Path) -> None:
    result = _run(clean_full, detect_options=DetectOptions(window_px=31))
    again = pickle.loads(pickle.dumps(result))
    np.testing.assert_array_equal(
        again.fiducial("mbcp").left.detected_uv, result.fiducial("mbcp").left.detected_uv
    )
    saved = save_score_maps(result, tmp_path, prefix="p", fine=True)
    assert sorted(saved) == [("mbcp", "left"), ("mbcp", "right")]
    coarse = np.load(saved[("mbcp", "left")])
    fine = np.load(tmp_path / "p_mbcp_left_fine.npy")
    assert coarse.shape == (31, 31) and coarse.dtype == np.float32
    assert fine.shape == (21, 21)
    # The map's peak is the detection's integer shift (offsets run -15..15).
    j, i = np.unravel_index(int(np.nanargmax(coarse)), coarse.shape)
    shift = result.fiducial("mbcp").left.detection.integer_shift_px  # type: ignore[union-attr]
    assert (i - 15, j - 15) == (shift[0], shift[1])


def test_default_rule_is_the_shipped_one() -> None:
    rule = default_rule()
    assert (rule.name, rule.version, rule.target_type1) == ("mbcp-v1", 1, FIT_TARGET_TYPE1)
    assert rule.thresholds and rule.fitted_on["feasible"] is True
    for metric, threshold in FIXED_THRESHOLDS.items():
        assert rule.thresholds[metric] == threshold, metric
    held = rule.fitted_on["held_out_by_resolution"]
    for resolution, (max_type1, min_yield) in HELD_OUT_BOUNDS.items():
        assert held[resolution]["type1"] <= max_type1, resolution
        assert held[resolution]["detectable_acceptance"] >= min_yield, resolution
    with pytest.raises(ConfigurationError, match="acceptance rule 'nope' is not shipped"):
        default_rule("nope")
    assert "default_rule" in pipeline_module.__all__


HELD_OUT_BOUNDS = {"full": (GOAL_TYPE1, 0.90), "half": (GOAL_TYPE1, 0.90)}
"""Issue 4's target, which the shipped rule meets at each resolution: type I <= 2 % with >= 90 %
of the detectable plates accepted. On benchmarks/fit_acceptance.py's held-out set: full 0.49 %
and 94.3 %, half 1.55 % and 90.0 % (the epipolar departure, held at 0.5 px, took half
resolution from 2.58 % and 89.1 %)."""


@pytest.mark.slow
def test_shipped_rule_on_a_fresh_challenge_set(tmp_path: Path) -> None:
    """Issue 4's target on new poses at each resolution: type I <= 2 % with >= 90 % of the
    truly visible and detectable plates accepted
    (:func:`kvres_core.detection.metrics.is_detectable`).

    40 poses per resolution of seeds unlike the fitting set's (and never used to choose the
    fit's settings), nuisances at 2.5 x their usual rates (about 80 s on two loaded cores,
    most of it rendering). Measured here: full 0 false of 66 accepted and 95.6 % of 68
    detectable plates accepted, half 0 of 60 and 93.5 % of 62.
    """
    paths = simulate_challenge(tmp_path, seed=90210, n_poses=40, rates=CHALLENGE_RATES)
    rule = default_rule()
    bounds = HELD_OUT_BOUNDS
    for path, resolution in zip(paths, ("full", "half"), strict=True):
        dataset = read_dataset(path)
        results = process_dataset(dataset, model_set_name="atlo", rule=rule, max_workers=2)
        data = label_detections(results, _truth(dataset))
        # The pipeline's own verdicts are the rule's.
        own = [c.accepted for r in results for f in r.fiducials for c in (f.left, f.right)]
        np.testing.assert_array_equal(own, rule.accept(data["metrics"]))
        assert set(data["resolution"].tolist()) == {resolution}
        report = evaluate_acceptance(
            rule, data["metrics"], data["correct"], detectable=data["detectable"]
        )
        max_type1, min_yield = bounds[resolution]
        assert report.n == 80 and int(np.sum(data["detectable"])) >= 60, resolution
        assert report.type1 <= max_type1, (resolution, report)
        assert report.detectable_acceptance >= min_yield, (resolution, report)


def test_dataset_pass_rejects_a_pair_off_the_epipolar_field(clean_full: Dataset) -> None:
    """process_dataset measures each pair against the other poses; moving one detection 2 px
    across its epipolar line makes that pair depart, and the rule's 0.5 px limit rejects it."""
    rule = default_rule()
    model_set = clean_full.model_sets["atlo"]
    results = process_dataset(clean_full, model_set_name="atlo", rule=rule, max_workers=1)
    pairs = [f for r in results for f in r.fiducials]
    assert len(pairs) == 4 and all(f.ok for f in pairs)
    for f in pairs:
        assert f.epipolar_departure_px < 0.1, f.epipolar_departure_px
        for camera in (f.left, f.right):
            assert camera.metrics is not None
            assert camera.metrics.epipolar_departure_px == f.epipolar_departure_px
    # A pose alone has only the per-detection verdict.
    alone = _run(clean_full, 1).fiducial("mbcp")
    assert np.isnan(alone.left.metrics.epipolar_departure_px)  # type: ignore[union-attr]

    original = results[2].fiducials[0]
    assert original.accepted
    off_line = np.add(original.right.detected_uv, [0.0, 2.0])
    moved = dataclasses.replace(
        original, right=dataclasses.replace(original.right, detected_uv=off_line)
    )
    shifted = list(results)
    shifted[2] = dataclasses.replace(results[2], fiducials=(moved,))
    judged = judge_dataset(shifted, model_set, rule)
    bad = judged[2].fiducials[0]
    assert bad.epipolar_departure_px > 1.5
    assert not bad.accepted and not bad.left.accepted and not bad.right.accepted
    assert bad.verdict == "rejected"
    for k in (0, 1, 3):  # the others keep their verdicts
        assert judged[k].fiducials[0].epipolar_departure_px < 0.1
        assert judged[k].fiducials[0].accepted == results[k].fiducials[0].accepted
    # The rule without the limit keeps the pair: only the departure rejected it.
    loose = judge_dataset(shifted, model_set, rule.per_detection())
    assert loose[2].fiducials[0].accepted


def test_exported_names_exist() -> None:
    import kvres_core.report.export as report_module

    for module in (pipeline_module, report_module):
        for name in module.__all__:
            assert hasattr(module, name), f"{module.__name__}.{name}"


def test_report_sections_write_null_for_missing_values(clean_full: Dataset) -> None:
    from kvres_core.report.export import build_report, model_set_summary

    failed = process_pose(
        dataclasses.replace(clean_full.poses[0], left_image=Path("/nonexistent.png")),
        arm=clean_full.arm,
        fiducials=clean_full.fiducials,
        model_set=clean_full.model_sets["atlo"],
        rule=ACCEPT_ALL,
    )
    assert model_set_summary([failed], spec_mm=10.0) == {
        "detected": 0,
        "accepted": 0,
        "mean_mm": None,
        "median_mm": None,
        "p95_mm": None,
        "frac_over_spec": None,
    }
    report = build_report(clean_full, {"atlo": [failed]}, sections={"refit": {"poses": 0}})
    assert list(report) == ["format", "version", "dataset", "poses", "model_sets", "refit"]
    with pytest.raises(ValueError, match="must not replace the 'poses' section"):
        build_report(clean_full, {"atlo": [failed]}, sections={"poses": 3})
