"""False-positive metrics of detections, and the correctness rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kvres_core.detection.metrics as metrics_module
from kvres_core.detection.detector import detect_fiducial
from kvres_core.detection.fiducials import mbcp
from kvres_core.detection.metrics import (
    METRIC_NAMES,
    detection_metrics,
    is_correct,
    is_detectable,
    metrics_table,
    ring_minor_radius_px,
    saturation_level,
)
from kvres_core.detection.template import build_template
from tests.fiducial_scenes import (
    HS_PX,
    add_noise,
    half_model,
    hazcam,
    perturb_pose,
    plate_pose,
    render,
)

CAMERA = hazcam()
PLATE = mbcp()


def detected(seed: int, *, view_angle_deg: float = 30.0, occluded: bool = False, **noise):
    rng = np.random.default_rng(seed)
    T = plate_pose(
        CAMERA, uv=(520.0, 480.0), distance_m=0.7, view_angle_deg=view_angle_deg, rng=rng
    )
    image = add_noise(render(CAMERA, [PLATE], T, rng=rng, occluded=[occluded]), rng, **noise)
    template = build_template(
        PLATE, perturb_pose(T, rng, translation_m=0.006, rotation_rad=0.01), CAMERA
    )
    return image, template, detect_fiducial(image, template)


def test_exported_names_exist() -> None:
    for name in metrics_module.__all__:
        assert hasattr(metrics_module, name)


def test_metrics_of_a_good_detection() -> None:
    image, template, detection = detected(1)
    m = detection_metrics(image, template, detection, camera=CAMERA, ray_gap_m=0.0012)
    assert m.ok
    assert m.view_angle_deg == pytest.approx(30.0, abs=1.0)  # the prediction turned 0.6 deg
    assert m.ray_gap_mm == pytest.approx(1.2)
    assert 0.5 < m.ring_contrast <= 1.0
    assert 0.8 < m.ring_balance <= 1.0
    assert m.aspect_ratio == template.aspect_ratio
    assert m.saturated_fraction == 0.0
    assert m.shift_px == pytest.approx(float(np.linalg.norm(detection.shift_px)))
    assert m.peak_score == detection.peak_score
    assert set(m.as_dict()) == {"ok", *METRIC_NAMES}


def test_a_missing_plate_shows_no_ring_contrast() -> None:
    image, template, detection = detected(2, occluded=True)
    m = detection_metrics(image, template, detection, camera=CAMERA)
    good = detection_metrics(*detected(2)[:3], camera=CAMERA)
    assert m.ring_contrast < 0.1 < 0.5 < good.ring_contrast
    assert m.peak_score < 0.25 * good.peak_score
    assert math.isnan(m.ray_gap_mm)


def test_normal_image_point_is_the_centre_seen_head_on_and_moves_off_when_turned() -> None:
    rng = np.random.default_rng(3)
    head_on = plate_pose(CAMERA, uv=(511.5, 511.5), distance_m=0.7, view_angle_deg=0.0, rng=rng)
    image = render(CAMERA, [PLATE], head_on, rng=rng)
    template = build_template(PLATE, head_on, CAMERA)
    m = detection_metrics(image, template, detect_fiducial(image, template), camera=CAMERA)
    assert m.normal_image_x_px == pytest.approx(511.5, abs=1e-3)
    assert m.normal_image_y_px == pytest.approx(511.5, abs=1e-3)
    assert m.normal_offset_px < 0.1
    image, template, detection = detected(3, view_angle_deg=30.0)
    turned = detection_metrics(image, template, detection, camera=CAMERA)
    # Roughly the focal length times tan(view angle) away (455 px x 0.58).
    assert 150.0 < turned.normal_offset_px < 400.0


def test_saturated_fraction_counts_clipped_reads() -> None:
    image, template, detection = detected(4)
    clipped = np.minimum(image, 1800).astype(np.uint16)
    m = detection_metrics(clipped, template, detection, camera=CAMERA, saturation_dn=1800)
    assert 0.3 < m.saturated_fraction < 1.0
    assert detection_metrics(image, template, detection, camera=CAMERA).saturated_fraction == 0.0


def test_saturation_level_by_type() -> None:
    assert saturation_level(np.zeros(3, np.uint8)) == 255.0
    assert saturation_level(np.array([4000], np.uint16)) == 4095.0
    assert saturation_level(np.array([40000], np.uint16)) == 65535.0
    assert saturation_level(np.zeros(3)) == math.inf


def test_failed_detection_keeps_template_metrics_only() -> None:
    image, template, _ = detected(5)
    flat = np.full_like(image, 900)
    detection = detect_fiducial(flat, template)
    m = detection_metrics(flat, template, detection, camera=CAMERA, ray_gap_m=0.002)
    assert not m.ok
    assert math.isfinite(m.view_angle_deg) and m.aspect_ratio == template.aspect_ratio
    assert math.isnan(m.peak_score) and math.isnan(m.ring_contrast) and math.isnan(m.shift_px)


def test_metrics_table_has_a_column_per_metric() -> None:
    image, template, detection = detected(6)
    rows = [detection_metrics(image, template, detection, camera=CAMERA)] * 3
    table = metrics_table(rows)
    assert set(table) == {"ok", *METRIC_NAMES}
    assert table["ok"].tolist() == [1.0, 1.0, 1.0]
    assert table["peak_score"].shape == (3,)


def test_mismatched_detection_and_template_raise() -> None:
    image, _, detection = detected(7)
    other = build_template(mbcp(name="other"), np.eye(4), CAMERA)
    with pytest.raises(ValueError, match="detection is of fiducial 'mbcp' but template of 'other'"):
        detection_metrics(image, other, detection, camera=CAMERA)


def test_is_correct_tolerance_by_resolution() -> None:
    truth = np.array([100.0, 200.0])
    detections = np.array([[100.0, 200.9], [100.7, 200.7], [np.nan, np.nan], [100.0, 200.4]])
    assert is_correct(detections, truth, resolution="full").tolist() == [True, True, False, True]
    assert is_correct(detections, truth, resolution="half").tolist() == [False, False, False, True]
    assert is_correct(detections, truth, resolution="full", tolerance_px=0.3).tolist() == [
        False,
        False,
        False,
        False,
    ]
    with pytest.raises(ValueError, match="resolution must be 'full' or 'half'"):
        is_correct(detections, truth, resolution="quarter")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="detected_uv must have shape"):
        is_correct(np.zeros((2, 3)), truth, resolution="full")


def test_ring_minor_radius_is_the_pinhole_size_shrunk_by_the_view_angle() -> None:
    camera = hazcam(pitch_deg=0.0)  # looking along rover +x
    centre = np.array([0.8, 0.0, 0.0])
    facing = np.array([-1.0, 0.0, 0.0])
    head_on = ring_minor_radius_px(camera, centre, facing, 0.0095)
    assert head_on == pytest.approx(HS_PX * 0.0095 / 0.8, rel=1e-9)
    angles = np.radians([30.0, 60.0, 75.0])
    normals = np.stack([-np.cos(angles), np.zeros(3), np.sin(angles)], axis=1)
    oblique = ring_minor_radius_px(camera, centre, normals, 0.0095)
    assert oblique.shape == (3,)
    # Perspective: the far side of a tilted ring is nearer the centre's image, by ~r/d tan.
    assert np.all(oblique < head_on * np.cos(angles))
    np.testing.assert_allclose(oblique, head_on * np.cos(angles), rtol=0.015)
    half = ring_minor_radius_px(half_model(camera), centre, facing, 0.0095)
    assert half == pytest.approx(head_on / 2, rel=1e-9)
    with pytest.raises(ValueError, match="radius_m must be positive"):
        ring_minor_radius_px(camera, centre, facing, 0.0)


def test_is_detectable_needs_every_clause() -> None:
    detectable = is_detectable(
        visible=[True, False, True, True, True, True],
        view_angle_deg=[40.0, 40.0, 75.0, 76.0, 40.0, np.nan],
        inner_minor_px=[3.0, 3.0, 3.0, 3.0, 1.4, 3.0],
    )
    assert detectable.tolist() == [True, False, True, False, False, False]
    assert is_detectable(visible=True, view_angle_deg=40.0, inner_minor_px=1.4, min_minor_px=1.0)
