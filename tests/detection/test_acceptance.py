"""Automatic acceptance: thresholds fitted to a type I target, checked on held-out scenes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import kvres_core.detection.acceptance as acceptance_module
from kvres_core.detection.acceptance import (
    METRIC_SENSE,
    AcceptanceRule,
    Threshold,
    evaluate_acceptance,
    fit_acceptance,
    read_rule,
    rule_from_dict,
    rule_to_dict,
    write_rule,
)
from kvres_core.detection.detector import DEFAULT_WINDOW_PX, detect_fiducial
from kvres_core.detection.fiducials import mbcp
from kvres_core.detection.metrics import detection_metrics, is_correct, metrics_table
from kvres_core.detection.template import build_template
from kvres_core.errors import ConfigurationError
from kvres_core.geometry.stereo import triangulate
from tests.fiducial_scenes import (
    Shading,
    add_noise,
    hazcam,
    perturb_pose,
    plate_pose,
    render,
    true_centre_uv,
)

PLATE = mbcp()
LOOKALIKE = mbcp(name="mbcp", xyz_m=(0.03, 0.01, 0.0), inner_radius_m=0.007, outer_radius_m=0.015)
LEFT = hazcam(c=(0.0, -0.05, 0.0))
RIGHT = hazcam(c=(0.0, 0.05, 0.0))
GLARE_DN = 1900.0  # below the plate face's 2200 DN: glare clips the face and the inner disc
KINDS = ("visible", "visible", "visible", "visible", "occluded", "lookalike", "far_off", "glare")


def labelled_scenes(
    seeds: range,
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[str]]:
    """Stereo detections of plates in varied, partly adversarial scenes, with labels.

    Kinds: ``visible`` (plain, oblique up to 75 deg, noisy); ``occluded`` (the plate is not in
    one image); ``lookalike`` (the plate is hidden in one image and a smaller ring target sits
    3 cm away); ``far_off`` (the prediction misses by 5-8 cm, beyond the window); ``glare`` (a
    short saturation level clips the plate's bright parts).
    """
    rows, correct, detectable, kinds = [], [], [], []
    half_window = DEFAULT_WINDOW_PX["full"] // 2
    for seed in seeds:
        rng = np.random.default_rng(seed)
        kind = KINDS[seed % len(KINDS)]
        T = plate_pose(
            LEFT,
            uv=rng.uniform(300.0, 720.0, size=2),
            distance_m=rng.uniform(0.45, 1.0),
            view_angle_deg=rng.uniform(0.0, 75.0),
            rng=rng,
        )
        error_m = rng.uniform(0.05, 0.08) if kind == "far_off" else rng.uniform(0.0, 0.012)
        T_predicted = perturb_pose(T, rng, translation_m=error_m, rotation_rad=0.02)
        hidden_in = int(rng.integers(2))
        shading = Shading(ring_step_dn=rng.uniform(300.0, 1400.0), texture_dn=rng.uniform(100, 900))
        results = []
        for index, camera in enumerate((LEFT, RIGHT)):
            hide = kind in ("occluded", "lookalike") and index == hidden_in
            fiducials = [PLATE, LOOKALIKE] if kind == "lookalike" and hide else [PLATE]
            occluded = [True, False] if kind == "lookalike" and hide else [hide]
            image = render(
                camera, fiducials, T, rng=rng, shading=shading, supersample=2, occluded=occluded
            )
            image = add_noise(image, rng, gain_e_per_dn=rng.uniform(1.0, 8.0))
            saturation = GLARE_DN if kind == "glare" else None
            if saturation is not None:
                image = np.minimum(image, saturation).astype(np.uint16)
            template = build_template(PLATE, T_predicted, camera)
            detection = detect_fiducial(image, template)
            truth = true_centre_uv(camera, PLATE, T)
            visible = template.ok and not hide
            reachable = np.all(np.abs(truth - template.centre_uv) < half_window - 1)
            results.append((image, template, detection, camera, truth, bool(visible and reachable)))
        uv = [r[2].detected_uv for r in results]
        gap = float(triangulate(LEFT, RIGHT, uv[0], uv[1]).ray_gap_m)
        for image, template, detection, camera, truth, can_detect in results:
            metrics = detection_metrics(
                image,
                template,
                detection,
                camera=camera,
                ray_gap_m=gap if np.isfinite(gap) else None,
                saturation_dn=GLARE_DN if kind == "glare" else None,
            )
            rows.append(metrics)
            correct.append(bool(is_correct(detection.detected_uv, truth, resolution="full")))
            detectable.append(can_detect)
            kinds.append(kind)
    return metrics_table(rows), np.array(correct), np.array(detectable), kinds


@pytest.fixture(scope="module")
def train_and_test():
    return labelled_scenes(range(0, 120)), labelled_scenes(range(1000, 1120))


def test_exported_names_exist() -> None:
    for name in acceptance_module.__all__:
        assert hasattr(acceptance_module, name)


def test_the_scenes_hold_both_kinds_of_detection(train_and_test) -> None:
    (table, correct, detectable, kinds), _ = train_and_test
    kinds_array = np.array(kinds)
    assert 0.15 < np.mean(~correct) < 0.5
    # Hidden plates cannot be found; visible ones nearly always are.
    assert not np.any(correct[~detectable & (kinds_array != "far_off")])
    assert np.mean(correct[(kinds_array == "visible") & detectable]) > 0.95
    assert np.mean(detectable[kinds_array == "far_off"]) < 0.5
    glare = (kinds_array == "glare") & (table["ok"] > 0)
    assert np.median(table["saturated_fraction"][glare]) > 0.2


def test_fitted_rule_meets_type1_target_on_held_out_scenes(train_and_test) -> None:
    (train, train_correct, _, _), (test, test_correct, test_detectable, _) = train_and_test
    rule = fit_acceptance(train, train_correct, target_type1=0.02, name="hazcam-full")
    assert rule.fitted_on["feasible"]
    assert rule.fitted_on["type1"] <= 0.02
    report = evaluate_acceptance(rule, test, test_correct, detectable=test_detectable)
    assert report.type1 <= 0.02  # measured 0.0
    assert report.detectable_acceptance >= 0.90  # measured 0.93
    assert report.n_accepted == report.n_false_positive + (report.n_correct - report.n_missed)


def test_guards_hold_type1_on_kinds_of_error_the_training_set_lacks(train_and_test) -> None:
    (train, train_correct, _, _), (test, test_correct, _, _) = train_and_test
    guarded = fit_acceptance(train, train_correct, target_type1=0.02)
    bare = fit_acceptance(
        train, train_correct, target_type1=0.02, guard_quantile=0.0, confidence=None
    )
    assert bare.fitted_on["type1"] <= 0.02  # on the training set both meet the target...
    guarded_test = evaluate_acceptance(guarded, test, test_correct)
    bare_test = evaluate_acceptance(bare, test, test_correct)
    assert bare_test.type1 > 0.02  # ...but without guards not on new data (measured 0.032)
    assert guarded_test.type1 < bare_test.type1


def test_default_target_is_five_percent_and_loosens_the_rule(train_and_test) -> None:
    (train, train_correct, _, _), _ = train_and_test
    strict = fit_acceptance(train, train_correct, target_type1=0.0)
    default = fit_acceptance(train, train_correct)
    assert default.target_type1 == 0.05
    assert default.fitted_on["type1"] <= 0.05
    assert strict.fitted_on["type1"] == 0.0
    assert default.fitted_on["n_accepted"] >= strict.fitted_on["n_accepted"]


def test_rates_follow_the_kvres_definitions() -> None:
    rule = AcceptanceRule("t", 1, 0.05, {"peak_score": Threshold("min", 0.5)})
    table = {"ok": [1, 1, 1, 1, 0], "peak_score": [0.9, 0.8, 0.7, 0.1, 0.9]}
    correct = [True, False, True, True, True]
    report = evaluate_acceptance(rule, table, correct, detectable=[True, True, True, True, False])
    assert report.n_accepted == 3
    assert report.type1 == pytest.approx(1 / 3)  # false positives / accepted
    assert report.type2 == pytest.approx(2 / 4)  # correct but rejected / correct
    assert report.detectable_acceptance == pytest.approx(2 / 4)


def test_nan_metrics_fail_their_threshold() -> None:
    rule = AcceptanceRule("t", 1, 0.05, {"ray_gap_mm": Threshold("max", 5.0)})
    verdicts = rule.accept({"ok": [1.0, 1.0, 1.0], "ray_gap_mm": [1.0, np.nan, 9.0]})
    assert verdicts.tolist() == [True, False, False]


def test_fit_separates_a_simple_labelled_set() -> None:
    rng = np.random.default_rng(0)
    good = rng.uniform(0.55, 1.0, 200)
    bad = rng.uniform(0.0, 0.5, 100)
    table = {"peak_score": np.r_[good, bad], "shift_px": rng.uniform(0, 5, 300)}
    correct = np.r_[np.ones(200, bool), np.zeros(100, bool)]
    rule = fit_acceptance(
        table, correct, target_type1=0.01, n_candidates=101, guard_quantile=0.0, confidence=None
    )
    assert set(rule.thresholds) == {"peak_score"}
    assert rule.thresholds["peak_score"].sense == "min"
    # Loosened as far as the 1% target allows: into the top of the wrong ones' range.
    assert 0.45 <= rule.thresholds["peak_score"].value <= 0.55
    assert 0.0 < rule.fitted_on["type1"] <= 0.01
    assert evaluate_acceptance(rule, table, correct).n_missed == 0
    guarded = fit_acceptance(
        table, correct, target_type1=0.01, guard_quantile=0.01, confidence=None
    )
    assert set(guarded.thresholds) == {"peak_score", "shift_px"}
    assert guarded.fitted_on["n_accepted"] >= 196


def test_fixed_threshold_is_kept_and_applies_during_the_fit() -> None:
    """A set limit stays as set and the rest is fitted around it: trained where no camera had
    moved, a fitted ray-gap limit rejects every detection of a camera that moves later."""
    rng = np.random.default_rng(1)
    n_good, n_bad = 300, 60
    # correct detections: small ray gaps; wrong ones: a low peak score or a gap of tens of mm
    gap = np.r_[rng.uniform(0.0, 1.5, n_good), rng.uniform(0.0, 1.5, 30), rng.uniform(30, 80, 30)]
    score = np.r_[rng.uniform(0.55, 1.0, n_good), rng.uniform(0, 0.5, 30), rng.uniform(0.55, 1, 30)]
    table = {"peak_score": score, "ray_gap_mm": gap}
    correct = np.r_[np.ones(n_good, bool), np.zeros(n_bad, bool)]
    moved = {"peak_score": rng.uniform(0.55, 1.0, 50), "ray_gap_mm": rng.uniform(4.0, 12.0, 50)}
    options: dict[str, Any] = {"target_type1": 0.01, "guard_quantile": 0.002, "confidence": None}
    free = fit_acceptance(table, correct, **options)
    assert free.thresholds["ray_gap_mm"].value < 2.0
    assert not np.any(free.accept(moved))
    limit = Threshold("max", 20.0)
    fixed = fit_acceptance(table, correct, fixed={"ray_gap_mm": limit}, **options)
    assert fixed.thresholds["ray_gap_mm"] == limit
    assert fixed.fitted_on["metrics"] == ["peak_score"]
    assert fixed.fitted_on["fixed"] == {"ray_gap_mm": {"max": 20.0}}
    report = evaluate_acceptance(fixed, table, correct)
    assert report.type1 <= 0.01 and report.n_accepted >= 0.98 * n_good
    assert np.all(fixed.accept(moved))
    with pytest.raises(ValueError, match="wrong sense"):
        fit_acceptance(table, correct, fixed={"ray_gap_mm": Threshold("min", 1.0)})
    with pytest.raises(ValueError, match="fixed has unknown metrics"):
        fit_acceptance(table, correct, fixed={"nope": limit})


def test_rule_round_trips_through_json(tmp_path: Path) -> None:
    rule = AcceptanceRule(
        "hazcam-full",
        3,
        0.02,
        {"view_angle_deg": Threshold("max", 62.5), "ring_contrast": Threshold("min", 0.12)},
        {"n": 320, "dataset": "drawn"},
    )
    path = tmp_path / "rule.json"
    write_rule(rule, path)
    data = json.loads(path.read_text())
    assert data["format"] == "kvres-acceptance"
    assert data["thresholds"] == {"view_angle_deg": {"max": 62.5}, "ring_contrast": {"min": 0.12}}
    assert read_rule(path) == rule
    assert rule_from_dict(rule_to_dict(rule)) == rule


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format": "other"}, "format is 'other', expected 'kvres-acceptance'"),
        ({"version": 0}, "version is 0, expected a positive integer"),
        ({"target_type1": 1.5}, "target_type1 is 1.5, expected a number in \\[0, 1\\)"),
        ({"thresholds": {"colour": {"max": 1}}}, "thresholds.colour is not a known metric"),
        ({"thresholds": {"shift_px": {"min": 1}}}, "thresholds.shift_px is \\{'min': 1\\}"),
    ],
)
def test_malformed_rules_name_the_field(change: dict[str, object], message: str) -> None:
    data = rule_to_dict(AcceptanceRule("r", 1, 0.05, {}))
    data.update(change)
    with pytest.raises(ConfigurationError, match=message):
        rule_from_dict(data, source="rule.json")


def test_unreadable_rule_file_names_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{\n  "name": \n}\n')
    with pytest.raises(ConfigurationError, match=r"broken\.json line 3: not valid JSON"):
        read_rule(path)


def test_every_metric_has_a_sense() -> None:
    from kvres_core.detection.metrics import METRIC_NAMES

    scalar = set(METRIC_NAMES) - {"normal_image_x_px", "normal_image_y_px"}
    assert scalar == set(METRIC_SENSE)


def test_fit_tightens_past_the_guards_when_they_miss_the_target() -> None:
    rng = np.random.default_rng(1)
    good = rng.uniform(0.3, 1.0, 300)
    bad = rng.uniform(0.0, 0.5, 100)  # two in five of them above the guard
    table = {"peak_score": np.r_[good, bad]}
    correct = np.r_[np.ones(300, bool), np.zeros(100, bool)]
    rule = fit_acceptance(table, correct, target_type1=0.02, guard_quantile=0.01)
    guard = float(np.quantile(good, 0.01))
    assert rule.fitted_on["feasible"] and rule.fitted_on["type1_bound"] <= 0.02
    assert rule.thresholds["peak_score"].value > guard + 0.1
    assert 0.45 <= rule.thresholds["peak_score"].value <= 0.55
    assert evaluate_acceptance(rule, table, correct).n_accepted >= 0.7 * 300
