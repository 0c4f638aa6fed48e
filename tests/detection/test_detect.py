"""Directed-edge correlation (KVRes eq. 3): fast maps, sign, accuracy, failures."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import kvres_core.detection.detector as detect_module
import kvres_core.detection.score_maps as score_maps_module
from kvres_core.detection.detector import (
    DEFAULT_CANDIDATE_RATIO,
    detect_fiducial,
    detect_fiducials,
    edge_points,
    sample_image,
    score_shifts,
)
from kvres_core.detection.fiducials import mbcp, triad
from kvres_core.detection.template import build_template, build_templates
from tests.fiducial_scenes import (
    add_noise,
    downsample,
    half_model,
    hazcam,
    perturb_pose,
    plate_pose,
    render,
    true_centre_uv,
)

CAMERA = hazcam()
PLATE = mbcp()


def scene(seed: int, *, view_max_deg: float = 50.0, error_m: float = 0.01, error_rad: float = 0.02):
    """A plate somewhere in the hazcam's view at arm range, and a perturbed prediction."""
    rng = np.random.default_rng(seed)
    T = plate_pose(
        CAMERA,
        uv=rng.uniform(250.0, 770.0, size=2),
        distance_m=rng.uniform(0.5, 0.9),
        view_angle_deg=rng.uniform(0.0, view_max_deg),
        rng=rng,
    )
    T_predicted = perturb_pose(T, rng, translation_m=error_m, rotation_rad=error_rad)
    return rng, T, T_predicted


def error_px(detection, camera, T) -> float:
    return float(np.linalg.norm(detection.detected_uv - true_centre_uv(camera, PLATE, T)))


def test_exported_names_exist() -> None:
    for module in (detect_module, score_maps_module):
        for name in module.__all__:
            assert hasattr(module, name), (module.__name__, name)


def test_sample_image_is_bilinear_with_pixel_centres_at_integers() -> None:
    image = np.arange(12.0).reshape(3, 4)  # value = 4 * line + sample
    uv = np.array([[0.0, 0.0], [1.5, 0.0], [2.25, 1.5], [3.0, 2.0]])
    np.testing.assert_allclose(sample_image(image, uv), 4 * uv[:, 1] + uv[:, 0])
    assert sample_image(image, [[-3.0, 0.0]]) == pytest.approx([0.0])  # nearest edge outside


def test_fast_maps_equal_the_direct_definition() -> None:
    rng, T, T_predicted = scene(1)
    image = add_noise(render(CAMERA, [PLATE], T, rng=rng), rng)
    template = build_template(PLATE, T_predicted, CAMERA)
    detection = detect_fiducial(image, template, window_px=15, clip_quantile=None, n_candidates=1)
    scale = template.n_samples * detection.contrast
    ox = oy = detection.coarse_offsets_px
    shifts = np.stack(np.meshgrid(ox, oy), axis=-1)
    direct = score_shifts(image, template, shifts) / scale
    np.testing.assert_allclose(detection.coarse_scores, direct, rtol=0, atol=1e-6)
    fine = np.stack(np.meshgrid(detection.fine_offsets_x_px, detection.fine_offsets_y_px), axis=-1)
    direct_fine = score_shifts(image, template, fine) / scale
    np.testing.assert_allclose(detection.fine_scores, direct_fine, rtol=0, atol=1e-12)
    assert detection.fine_scores.shape == (21, 21)
    assert detection.coarse_scores.shape == (15, 15)


def test_score_sign_is_highest_at_the_truth_and_flips_with_the_image() -> None:
    rng, T, _ = scene(2, error_m=0.0, error_rad=0.0)
    image = render(CAMERA, [PLATE], T, rng=rng, blur_sigma_px=0.0)
    template = build_template(PLATE, T, CAMERA)
    truth = score_shifts(image, template, [0.0, 0.0])
    shifted = score_shifts(image, template, [[1.0, 0.0], [0.0, -1.0], [3.0, 2.0]])
    assert truth > 0 and np.all(shifted < truth)
    assert score_shifts(-image, template, [0.0, 0.0]) == pytest.approx(-truth)
    points, weights = edge_points(template, edge_offset_px=1.0)
    assert points.shape == (2 * template.n_samples, 2)
    assert np.sum(weights) == 0.0


def test_median_error_noise_free_full_resolution_within_five_hundredths_px() -> None:
    errors = []
    for seed in range(12):
        rng, T, T_predicted = scene(seed)
        image = render(CAMERA, [PLATE], T, rng=rng)
        detection = detect_fiducial(image, build_template(PLATE, T_predicted, CAMERA))
        assert detection.ok, detection.reason
        assert np.linalg.norm(detection.shift_px) > 1.0  # the prediction was really off
        errors.append(error_px(detection, CAMERA, T))
    assert np.median(errors) <= 0.05  # measured 0.027
    assert np.max(errors) <= 0.1


def test_median_error_with_realistic_noise_within_fifteen_hundredths_px() -> None:
    errors = []
    for seed in range(12):
        rng, T, T_predicted = scene(100 + seed)
        image = add_noise(render(CAMERA, [PLATE], T, rng=rng), rng, gain_e_per_dn=2.0)
        detection = detect_fiducial(image, build_template(PLATE, T_predicted, CAMERA))
        assert detection.ok, detection.reason
        errors.append(error_px(detection, CAMERA, T))
    assert np.median(errors) <= 0.15  # measured 0.04


def test_half_resolution_images_with_the_half_model() -> None:
    half = half_model(CAMERA)
    errors = []
    for seed in range(8):
        rng, T, T_predicted = scene(200 + seed)
        image = downsample(add_noise(render(CAMERA, [PLATE], T, rng=rng), rng))
        template = build_template(PLATE, T_predicted, half, resolution="half")
        detection = detect_fiducial(image, template)
        assert detection.ok, detection.reason
        assert detection.coarse_scores.shape == (21, 21)  # the half-resolution window
        errors.append(error_px(detection, half, T))
    assert np.median(errors) <= 0.1  # half-resolution pixels; measured 0.04


def test_detection_is_the_plate_centre_not_the_ellipse_centre() -> None:
    rng = np.random.default_rng(7)
    T = plate_pose(CAMERA, uv=(700.0, 650.0), distance_m=0.3, view_angle_deg=55.0, rng=rng)
    image = render(CAMERA, [PLATE], T, rng=rng)
    template = build_template(
        PLATE, perturb_pose(T, rng, translation_m=0.004, rotation_rad=0.01), CAMERA
    )
    detection = detect_fiducial(image, template)
    truth = true_centre_uv(CAMERA, PLATE, T)
    outer = template.uv[template.ring_index == 1] + detection.shift_px
    ellipse_centre = 0.5 * (outer.min(axis=0) + outer.max(axis=0))
    assert np.linalg.norm(ellipse_centre - truth) > 0.3
    assert np.linalg.norm(detection.detected_uv - truth) < 0.08


def test_normalised_scores_do_not_depend_on_exposure() -> None:
    rng, T, T_predicted = scene(5)
    image = render(CAMERA, [PLATE], T, rng=rng)
    template = build_template(PLATE, T_predicted, CAMERA)
    a = detect_fiducial(image, template)
    b = detect_fiducial(0.25 * image + 40.0, template)
    np.testing.assert_allclose(a.coarse_scores, b.coarse_scores, atol=1e-6)
    np.testing.assert_allclose(a.detected_uv, b.detected_uv, atol=1e-9)
    assert b.peak_score_raw == pytest.approx(0.25 * a.peak_score_raw)
    assert 0.5 < a.peak_score < 1.0  # blurred edges of the patch's full contrast


def test_eight_bit_and_sixteen_bit_images_give_the_same_point() -> None:
    rng, T, T_predicted = scene(6)
    image = render(CAMERA, [PLATE], T, rng=rng)
    template = build_template(PLATE, T_predicted, CAMERA)
    sixteen = detect_fiducial(add_noise(image, rng), template)
    eight = detect_fiducial(add_noise(image / 16.0, rng, bits=8, dtype=np.uint8), template)
    assert np.linalg.norm(sixteen.detected_uv - eight.detected_uv) < 0.1


def test_every_fiducial_of_a_triad_in_both_images_of_a_pair() -> None:
    fiducials = triad()
    left = hazcam(c=(0.0, -0.05, 0.0))
    right = hazcam(c=(0.0, 0.05, 0.0))
    rng = np.random.default_rng(11)
    T = plate_pose(left, uv=(480.0, 560.0), distance_m=0.6, view_angle_deg=20.0, rng=rng)
    T_predicted = perturb_pose(T, rng, translation_m=0.008, rotation_rad=0.01)
    for camera in (left, right):
        image = add_noise(render(camera, fiducials, T, rng=rng), rng)
        templates = build_templates(fiducials, T_predicted, camera)
        detections = detect_fiducials(image, templates, window_px=31)
        for fiducial, detection in zip(fiducials, detections, strict=True):
            truth = camera.project(T[:3, :3] @ fiducial.xyz_m + T[:3, 3])[0]
            assert detection.ok, detection.reason
            assert np.linalg.norm(detection.detected_uv - truth) < 0.1


def test_plate_beyond_the_window_is_not_ok() -> None:
    rng, T, _ = scene(8, error_m=0.0, error_rad=0.0)
    image = render(CAMERA, [PLATE], T, rng=rng, margin_px=80)
    template = build_template(PLATE, T, CAMERA)
    offset = np.array([30.0, 0.0])
    moved = replace(template, uv=template.uv + offset, centre_uv=template.centre_uv + offset)
    narrow = detect_fiducial(image, moved, window_px=21)
    wide = detect_fiducial(image, moved, window_px=81)
    # The narrow window holds only a part of a ring: a weak peak as good as its runner-up.
    assert np.linalg.norm(narrow.shift_px - [-30.0, 0.0]) > 5.0
    assert narrow.peak_score < 0.2 * wide.peak_score
    assert narrow.second_peak_ratio > 0.8 or not narrow.ok
    wide = detect_fiducial(image, moved, window_px=81)
    assert wide.ok
    np.testing.assert_allclose(wide.shift_px, [-30.0, 0.0], atol=0.05)


def test_window_overlapping_the_image_border_masks_impossible_shifts() -> None:
    rng = np.random.default_rng(9)
    T = plate_pose(CAMERA, uv=(30.0, 500.0), distance_m=0.8, view_angle_deg=10.0, rng=rng)
    image = render(CAMERA, [PLATE], T, rng=rng)
    detection = detect_fiducial(image, build_template(PLATE, T, CAMERA))
    assert detection.ok
    assert np.isnan(detection.coarse_scores[:, 0]).all()
    assert np.isfinite(detection.coarse_scores[:, -1]).all()
    assert error_px(detection, CAMERA, T) < 0.05


def test_expected_failures_are_values() -> None:
    _, T, _ = scene(10)
    template = build_template(PLATE, T, CAMERA)
    flat = detect_fiducial(np.full((1024, 1024), 700, dtype=np.uint16), template)
    assert not flat.ok and flat.reason == "the image is flat around the prediction"
    assert np.isnan(flat.detected_uv).all()
    hidden = build_template(PLATE, T @ np.diag([1.0, -1.0, -1.0, 1.0]), CAMERA)
    unseen = detect_fiducial(np.zeros((1024, 1024)), hidden)
    assert not unseen.ok and "seen from behind" in unseen.reason


def test_clear_peak_has_low_second_peak_ratio_and_positive_sharpness() -> None:
    rng, T, T_predicted = scene(12)
    image = add_noise(render(CAMERA, [PLATE], T, rng=rng), rng)
    detection = detect_fiducial(image, build_template(PLATE, T_predicted, CAMERA))
    assert detection.second_peak_ratio < 0.5
    assert detection.peak_sharpness > 0.1
    assert detection.peak_score == pytest.approx(np.nanmax(detection.fine_scores), abs=0.01)
    assert detection.peak_score >= np.nanmax(detection.coarse_scores)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"window_px": 40}, "window_px must be an odd integer >= 3, got 40"),
        ({"edge_offset_px": 0.0}, "edge_offset_px must be positive"),
        ({"subpixel_step_px": 2.0}, "subpixel_step_px must be positive and at most"),
    ],
)
def test_bad_options_raise(kwargs: dict[str, float], message: str) -> None:
    _, T, _ = scene(0)
    template = build_template(PLATE, T, CAMERA)
    with pytest.raises(ValueError, match=message):
        detect_fiducial(np.zeros((1024, 1024)), template, **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="image must have shape"):
        detect_fiducial(np.zeros((4, 4, 3)), template)


def test_edge_offset_is_a_keyword_that_moves_the_read_points() -> None:
    _, T, _ = scene(0)
    template = build_template(PLATE, T, CAMERA)
    points, _ = edge_points(template, edge_offset_px=2.0)
    gap = np.linalg.norm(points[: template.n_samples] - points[template.n_samples :], axis=1)
    np.testing.assert_allclose(gap, 4.0)
    assert math.isclose(
        detect_fiducial(np.eye(1024), template, edge_offset_px=2.0).edge_offset_px, 2.0
    )


@pytest.mark.parametrize("step", [0.1, 0.25, 0.15])
def test_fine_map_equals_the_direct_definition_for_any_step_and_layout(step: float) -> None:
    # 1/N steps take the table path, others the general one; a non-contiguous image and a
    # plate at the border take the cropping branches.
    rng = np.random.default_rng(21)
    T = plate_pose(CAMERA, uv=(14.0, 500.0), distance_m=0.9, view_angle_deg=10.0, rng=rng)
    image = add_noise(render(CAMERA, [PLATE], T, rng=rng), rng)
    template = build_template(PLATE, T, CAMERA, margin_px=0.0)
    for layout in (image, np.asfortranarray(image)):
        detection = detect_fiducial(layout, template, window_px=9, subpixel_step_px=step)
        scale = template.n_samples * detection.contrast
        fine = np.stack(
            np.meshgrid(detection.fine_offsets_x_px, detection.fine_offsets_y_px), axis=-1
        )
        direct = score_shifts(image, template, fine) / scale
        np.testing.assert_allclose(detection.fine_scores, direct, rtol=0, atol=1e-12)


def test_fine_map_equals_the_direct_definition_when_the_peak_is_on_the_window_edge() -> None:
    # The fine grid then reaches beyond the searched patch: its pixels come from the image.
    rng, T, _ = scene(8, error_m=0.0, error_rad=0.0)
    image = render(CAMERA, [PLATE], T, rng=rng, margin_px=80)
    template = build_template(PLATE, T, CAMERA)
    offset = np.array([8.0, 0.0])
    moved = replace(template, uv=template.uv + offset, centre_uv=template.centre_uv + offset)
    detection = detect_fiducial(image, moved, window_px=9)
    assert detection.integer_shift_px[0] == -4  # on the edge, the plate lying beyond it
    assert not detection.ok
    scale = moved.n_samples * detection.contrast
    fine = np.stack(np.meshgrid(detection.fine_offsets_x_px, detection.fine_offsets_y_px), axis=-1)
    direct = score_shifts(image, moved, fine) / scale
    np.testing.assert_allclose(detection.fine_scores, direct, rtol=0, atol=1e-12)


def test_clipping_and_ring_support_resist_a_glint() -> None:
    # Half-resolution plates with a bright spot (1.5 x the image's peak, sigma 1 px) one inner
    # ring radius from the centre: measured, the plain search's median error is 0.23 px and
    # the default one's 0.11 px, better on every seed.
    half = half_model(CAMERA)
    plain, robust = [], []
    for seed in range(8):
        rng, T, T_predicted = scene(500 + seed)
        image = downsample(render(CAMERA, [PLATE], T, rng=rng)).astype(np.float64)
        truth = true_centre_uv(half, PLATE, T)
        template = build_template(PLATE, T_predicted, half, resolution="half")
        angle = rng.uniform(0.0, 2.0 * np.pi)
        spot = truth + float(np.min(template.ring_radius_px)) * np.array(
            [np.cos(angle), np.sin(angle)]
        )
        yy, xx = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
        glint = np.exp(-((xx - spot[0]) ** 2 + (yy - spot[1]) ** 2) / 2.0)
        image = add_noise(image + 1.5 * image.max() * glint, rng)
        found = detect_fiducial(image, template, clip_quantile=None, n_candidates=1)
        plain.append(float(np.linalg.norm(found.detected_uv - truth)))
        found = detect_fiducial(image, template)
        robust.append(float(np.linalg.norm(found.detected_uv - truth)))
    assert np.median(robust) <= 0.6 * np.median(plain)
    assert max(robust) < 0.3
    assert np.all(np.array(robust) < np.array(plain))


def ghost_scene(seed: int, *, gain: float = 1.6, dx_px: int = 12):
    """A plate and, ``dx_px`` to its right, a copy ``gain`` times as contrasted with its inner
    ring missing: a few strong edges that outscore the whole plate."""
    rng, T, T_predicted = scene(seed)
    image = render(CAMERA, [PLATE], T, rng=rng).astype(np.float64)
    truth = true_centre_uv(CAMERA, PLATE, T)
    template = build_template(PLATE, T_predicted, CAMERA)
    yy, xx = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    outside = np.hypot(xx - truth[0] - dx_px, yy - truth[1]) > np.min(template.ring_radius_px) + 1.5
    ghost = (np.roll(image, dx_px, axis=1) - np.median(image)) * outside
    return add_noise(image + gain * ghost, rng), template, truth


def test_candidates_are_weighed_only_when_the_runner_up_is_close() -> None:
    # Measured on seeds 700-707 (four run here): the copy is the highest peak (the highest
    # alone is 12 px off) and its runner-up, the plate, scores 0.8-0.94 of it; ring support
    # finds the plate.
    for seed in range(700, 704):
        image, template, truth = ghost_scene(seed)
        highest = detect_fiducial(image, template, n_candidates=1)
        assert np.linalg.norm(highest.detected_uv - truth) > 10.0
        assert highest.second_peak_ratio >= DEFAULT_CANDIDATE_RATIO
        found = detect_fiducial(image, template)
        assert np.linalg.norm(found.detected_uv - truth) < 0.3
        # a gate above the runner-up's share takes the highest peak as it is
        gated = detect_fiducial(image, template, candidate_ratio=1.0)
        np.testing.assert_array_equal(gated.detected_uv, highest.detected_uv)
    # A clear peak (runner-up well under the gate): the same as the highest alone.
    rng, T, T_predicted = scene(3)
    image = add_noise(render(CAMERA, [PLATE], T, rng=rng), rng)
    template = build_template(PLATE, T_predicted, CAMERA)
    found = detect_fiducial(image, template)
    assert found.second_peak_ratio < DEFAULT_CANDIDATE_RATIO
    np.testing.assert_array_equal(
        found.detected_uv, detect_fiducial(image, template, n_candidates=1).detected_uv
    )


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"candidate_ratio": -0.1}, "candidate_ratio"),
        ({"candidate_ratio": 1.5}, "candidate_ratio"),
        ({"clip_quantile": 0.2}, "clip_quantile"),
        ({"clip_quantile": 1.5}, "clip_quantile"),
        ({"n_candidates": 0}, "n_candidates"),
        ({"n_candidates": 2.0}, "n_candidates"),
    ],
)
def test_robust_search_options_are_checked(options, message) -> None:
    rng, T, T_predicted = scene(3)
    image = render(CAMERA, [PLATE], T, rng=rng)
    template = build_template(PLATE, T_predicted, CAMERA)
    with pytest.raises(ValueError, match=message):
        detect_fiducial(image, template, **options)
