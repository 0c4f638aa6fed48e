"""The benchmark's alternative detectors: NCC with a rendered template, Canny + fitEllipse."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import kvres_core.detection.baselines as baselines_module
from kvres_core.detection.acceptance import METRIC_SENSE
from kvres_core.detection.baselines import detect_ellipse, detect_ncc, render_template
from kvres_core.detection.fiducials import mbcp
from kvres_core.detection.template import build_template
from tests.fiducial_scenes import (
    add_noise,
    hazcam,
    perturb_pose,
    plate_pose,
    render,
    true_centre_uv,
)

CAMERA = hazcam()
PLATE = mbcp()


def scene(seed: int, *, view_deg: float = 25.0, noise: bool = True):
    rng = np.random.default_rng(seed)
    T = plate_pose(
        CAMERA,
        uv=rng.uniform(300.0, 700.0, size=2),
        distance_m=rng.uniform(0.5, 0.8),
        view_angle_deg=view_deg,
        rng=rng,
    )
    image = render(CAMERA, [PLATE], T, rng=rng)
    if noise:
        image = add_noise(image, rng)
    predicted = perturb_pose(T, rng, translation_m=0.006, rotation_rad=0.01)
    return image, build_template(PLATE, predicted, CAMERA), true_centre_uv(CAMERA, PLATE, T)


def polygon_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_exported_names_exist() -> None:
    for name in baselines_module.__all__:
        assert hasattr(baselines_module, name)


def test_rendered_template_has_the_rings_levels_and_areas() -> None:
    _, template, _ = scene(0, noise=False)
    patch, origin = render_template(template, margin_px=3.0)
    centre = np.round(template.centre_uv - origin).astype(int)
    # MBCP: outer ring polarity -1 (darker inside it), inner +1: surround 0, annulus -1, disc 0.
    assert patch[centre[1], centre[0]] == pytest.approx(0.0, abs=1e-6)
    assert patch[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert patch.min() == pytest.approx(-1.0, abs=1e-6)
    # Anti-aliased: the annulus' area in pixels is its summed darkness, to a fraction of a
    # pixel per unit of perimeter.
    inner, outer = (polygon_area(template.uv[template.ring_index == j]) for j in (0, 1))
    assert -patch.sum() == pytest.approx(outer - inner, rel=0.01)
    edge = patch[(patch > -0.99) & (patch < -0.01)]
    assert edge.size > 0  # grey pixels on the edges


@pytest.mark.parametrize("seed", range(4))
def test_ncc_finds_a_clean_plate_within_half_a_pixel(seed: int) -> None:
    image, template, truth = scene(seed)
    detection = detect_ncc(image, template)
    assert detection.ok, detection.reason
    assert np.linalg.norm(template.centre_uv - truth) > 1.0  # the prediction was really off
    assert np.linalg.norm(detection.detected_uv - truth) < 0.5
    assert 0.8 < detection.score <= 1.0
    assert detection.second_peak_ratio < 0.8
    assert detection.peak_sharpness > 0.0


@pytest.mark.parametrize("seed", range(4))
def test_ellipse_fit_finds_a_clean_plate_within_a_pixel(seed: int) -> None:
    image, template, truth = scene(seed)
    detection = detect_ellipse(image, template)
    assert detection.ok, detection.reason
    assert detection.n_rings_found >= 1
    assert np.linalg.norm(detection.detected_uv - truth) < 1.0
    assert detection.score > 0.7  # most template points near an edge
    assert 0.0 < detection.ring_balance <= 1.0


def test_ellipse_centre_is_biased_on_oblique_views_and_the_correction_removes_it() -> None:
    rng = np.random.default_rng(7)
    T = plate_pose(CAMERA, uv=(700.0, 650.0), distance_m=0.3, view_angle_deg=55.0, rng=rng)
    image = render(CAMERA, [PLATE], T, rng=rng)
    template = build_template(
        PLATE, perturb_pose(T, rng, translation_m=0.004, rotation_rad=0.01), CAMERA
    )
    truth = true_centre_uv(CAMERA, PLATE, T)
    plain = detect_ellipse(image, template)
    corrected = detect_ellipse(image, template, offset_correction=True)
    assert plain.ok and corrected.ok
    assert np.linalg.norm(plain.detected_uv - truth) > 0.3
    assert np.linalg.norm(corrected.detected_uv - truth) < 0.5 * np.linalg.norm(
        plain.detected_uv - truth
    )


def test_metrics_use_the_acceptance_names() -> None:
    image, template, _ = scene(1)
    for detection in (detect_ncc(image, template), detect_ellipse(image, template)):
        metrics = detection.metrics()
        assert set(metrics) - {"ok"} <= set(METRIC_SENSE)
        assert metrics["ok"] == 1.0
        assert metrics["shift_px"] == pytest.approx(float(np.hypot(*detection.shift_px)))


def test_expected_failures_are_values() -> None:
    image, template, _ = scene(2)
    hidden = build_template(PLATE, np.diag([1.0, -1.0, -1.0, 1.0]) @ np.eye(4), CAMERA)
    flat = np.full((1024, 1024), 700, dtype=np.uint16)
    moved = replace(
        template,
        uv=template.uv - template.centre_uv + [5.0, 5.0],
        centre_uv=np.array([5.0, 5.0]),
    )
    for detector in (detect_ncc, detect_ellipse):
        assert not detector(image, hidden).ok
        unseen = detector(flat, template)
        assert not unseen.ok and unseen.reason == "the image is flat around the prediction"
        assert np.isnan(unseen.detected_uv).all()
        edge = detector(image, moved)
        assert not edge.ok and edge.reason == "the search window leaves the image"
    empty = detect_ellipse(np.zeros((1024, 1024)) + np.eye(1024), template)
    assert not empty.ok and empty.reason == "no edge contour fits a ring"


def test_bad_arguments_raise() -> None:
    image, template, _ = scene(3)
    for detector in (detect_ncc, detect_ellipse):
        with pytest.raises(ValueError, match="window_px must be an odd integer >= 3, got 40"):
            detector(image, template, window_px=40)
        with pytest.raises(ValueError, match="image must have shape"):
            detector(np.zeros((4, 4, 3)), template)
    with pytest.raises(ValueError, match="template must be ok"):
        render_template(build_template(PLATE, np.diag([1.0, -1.0, -1.0, 1.0]), CAMERA))
