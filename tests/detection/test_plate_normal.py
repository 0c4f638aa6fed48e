"""The plate's normal measured from its rings in both images, and the orientation residual."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.detection.detector import detect_fiducial
from kvres_core.detection.ellipse_normal import ellipse_normal
from kvres_core.detection.fiducials import mbcp
from kvres_core.detection.plate_normal import measure_plate_normal
from kvres_core.detection.template import build_template
from kvres_core.geometry.orientation import normal_residual
from kvres_core.geometry.stereo import triangulate
from kvres_core.transforms import apply_transform
from tests.fiducial_scenes import add_noise, hazcam, perturb_pose, plate_pose, render

FIDUCIAL = mbcp()
LEFT = hazcam(c=(0.0, -0.05, 0.0))
RIGHT = hazcam(c=(0.0, 0.05, 0.0))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b))))


def _scene(view_angle_deg: float, seed: int, *, distance_m: float = 0.8) -> dict:
    """A rendered stereo pair of the plate, the truth, and a start 3 degrees off."""
    rng = np.random.default_rng(seed)
    T = plate_pose(
        LEFT, uv=(512.0, 600.0), distance_m=distance_m, view_angle_deg=view_angle_deg, rng=rng
    )
    images = [add_noise(render(c, [FIDUCIAL], T, rng=rng), rng) for c in (LEFT, RIGHT)]
    start = perturb_pose(T, rng, translation_m=0.002, rotation_rad=np.radians(3.0))
    return {
        "images": images,
        "truth": T[:3, :3] @ FIDUCIAL.unit_normal,
        "centre": apply_transform(T, FIDUCIAL.xyz_m),
        "T_start": start,
        "start": start[:3, :3] @ FIDUCIAL.unit_normal,
    }


def _detected_centre(scene: dict) -> np.ndarray:
    templates = [build_template(FIDUCIAL, scene["T_start"], c) for c in (LEFT, RIGHT)]
    found = [detect_fiducial(i, t) for i, t in zip(scene["images"], templates, strict=True)]
    assert all(f.ok for f in found)
    tri = triangulate(LEFT, RIGHT, found[0].detected_uv, found[1].detected_uv)
    return np.asarray(tri.points)


@pytest.mark.parametrize(("view_angle_deg", "max_error_deg"), [(30.0, 1.2), (50.0, 0.6)])
def test_measure_oblique_plate_recovers_normal_to_a_fraction_of_a_degree(
    view_angle_deg: float, max_error_deg: float
) -> None:
    errors, start_errors = [], []
    for seed in range(3):
        scene = _scene(view_angle_deg, seed)
        result = measure_plate_normal(
            scene["images"],
            [LEFT, RIGHT],
            FIDUCIAL,
            centre_in_rover=_detected_centre(scene),
            normal_in_rover=scene["start"],
        )
        assert result.ok and result.observable, result.observability
        assert abs(np.linalg.norm(result.normal_in_rover) - 1.0) < 1e-12
        errors.append(_angle_deg(result.normal_in_rover, scene["truth"]))
        start_errors.append(_angle_deg(scene["start"], scene["truth"]))
        assert 0.0 < result.stderr_rad < np.radians(1.0)
        assert result.n_inliers > 0.8 * result.n_points
    assert max(errors) < max_error_deg
    assert np.median(errors) < 0.25 * np.median(start_errors)


def test_measure_standard_error_grows_towards_face_on() -> None:
    # the fit's own error (the shared edge-model term, which follows the ring's size and bend
    # in the image rather than the view angle, left out)
    stderr = []
    for angle in (15.0, 30.0, 55.0):
        scene = _scene(angle, 7)
        result = measure_plate_normal(
            scene["images"],
            [LEFT, RIGHT],
            FIDUCIAL,
            centre_in_rover=scene["centre"],
            normal_in_rover=scene["start"],
            systematic_px=0.0,
            curvature_px2=0.0,
        )
        assert result.ok
        stderr.append(result.stderr_rad)
    assert stderr[0] > stderr[1] > stderr[2]


def test_measure_face_on_plate_is_flagged_not_observable() -> None:
    scene = _scene(2.0, 3)
    result = measure_plate_normal(
        scene["images"],
        [LEFT, RIGHT],
        FIDUCIAL,
        centre_in_rover=scene["centre"],
        normal_in_rover=scene["start"],
    )
    assert result.ok and not result.observable
    assert result.observability.startswith("the plate is too face-on")


def test_measure_small_plate_is_flagged_not_observable() -> None:
    scene = _scene(40.0, 4, distance_m=2.5)
    result = measure_plate_normal(
        scene["images"],
        [LEFT, RIGHT],
        FIDUCIAL,
        centre_in_rover=scene["centre"],
        normal_in_rover=scene["start"],
        min_radius_px=6.0,
    )
    assert not result.observable
    assert "too small" in result.observability or not result.ok


def test_measure_plate_out_of_view_fails_as_a_value() -> None:
    scene = _scene(40.0, 5)
    behind = np.array([-1.0, 0.0, 0.0])  # behind both cameras
    result = measure_plate_normal(
        scene["images"],
        [LEFT, RIGHT],
        FIDUCIAL,
        centre_in_rover=behind,
        normal_in_rover=scene["start"],
    )
    assert not result.ok and not result.observable
    assert result.reason == "the plate does not project into both images"
    assert np.all(np.isnan(result.normal_in_rover))


def test_measure_bad_input_raises() -> None:
    scene = _scene(40.0, 6)
    with pytest.raises(ValueError, match="images and cameras must be two each, got 1 and 2"):
        measure_plate_normal(
            scene["images"][:1],
            [LEFT, RIGHT],
            FIDUCIAL,
            centre_in_rover=scene["centre"],
            normal_in_rover=scene["start"],
        )
    with pytest.raises(ValueError, match="normal_in_rover must be non-zero"):
        measure_plate_normal(
            scene["images"],
            [LEFT, RIGHT],
            FIDUCIAL,
            centre_in_rover=scene["centre"],
            normal_in_rover=[0.0, 0.0, 0.0],
        )


def test_ellipse_baseline_is_coarser_than_the_ring_fit() -> None:
    scene = _scene(45.0, 8)
    templates = [build_template(FIDUCIAL, scene["T_start"], c) for c in (LEFT, RIGHT)]
    base = ellipse_normal(scene["images"], [LEFT, RIGHT], templates, normal_in_rover=scene["start"])
    fitted = measure_plate_normal(
        scene["images"],
        [LEFT, RIGHT],
        FIDUCIAL,
        centre_in_rover=scene["centre"],
        normal_in_rover=scene["start"],
    )
    base_error = _angle_deg(base, scene["truth"])
    assert base_error < 15.0  # it does find the plate's facing, roughly
    assert _angle_deg(fitted.normal_in_rover, scene["truth"]) < base_error


def test_normal_residual_angle_and_parts() -> None:
    kinematic = np.array([1.0, 0.0, 0.0])
    turned = np.array([np.cos(0.1), np.sin(0.1), 0.0])  # 0.1 rad more azimuth
    r = normal_residual(turned, kinematic)
    assert float(r.angle_rad) == pytest.approx(0.1)
    assert float(r.azimuth_rad) == pytest.approx(0.1)
    assert float(r.elevation_rad) == pytest.approx(0.0, abs=1e-15)
    down = np.array([np.cos(0.05), 0.0, np.sin(0.05)])  # +z is down: positive elevation
    r = normal_residual(np.stack([down, kinematic]), np.stack([kinematic, kinematic]))
    assert r.angle_rad.shape == (2,)
    assert r.elevation_rad[0] == pytest.approx(0.05)
    assert r.angle_rad[1] == 0.0
    with pytest.raises(ValueError, match="kinematic must have shape"):
        normal_residual(np.zeros((2, 3)), np.zeros(3))


def test_edge_width_is_read_from_the_profile_not_its_pixel_kinks() -> None:
    from scipy.special import erf

    from kvres_core.detection._ring_geometry import locate_edges

    # a straight edge (bright left of x = 20.3) blurred by sigma = 0.8 px, sampled on pixels
    sigma, e = 0.8, 0.75
    x = np.arange(48.0)
    row = 100.0 + 50.0 * (1.0 - erf((x - 20.3) / (np.sqrt(2.0) * sigma)))
    image = np.tile(row, (40, 1))
    uv = np.array([[20.0, y] for y in np.linspace(10.0, 30.0, 9)])
    normal = np.tile([1.0, 0.0], (uv.shape[0], 1))
    offset, valid, width2 = locate_edges(
        image, uv, normal, np.ones(uv.shape[0]), half_width_px=2.0, edge_offset_px=e
    )
    assert np.all(valid) and np.all(np.abs(offset - 0.3) < 0.1)
    # the analytic step profile D(s) = erf-difference, its curvature over the same span
    span = 0.5

    def profile(s: float) -> float:
        return float(erf((s + e) / (np.sqrt(2) * sigma)) - erf((s - e) / (np.sqrt(2) * sigma)))

    curvature = (profile(span) - 2 * profile(0.0) + profile(-span)) / span**2
    expected = -profile(0.0) / curvature
    # read over one 0.05 px grid step, the kinks of the interpolated profile made it 8x smaller
    np.testing.assert_allclose(width2, expected, rtol=0.2)


def test_half_resolution_standard_errors_cover_the_errors() -> None:
    from tests.fiducial_scenes import downsample, half_model

    left, right = half_model(LEFT), half_model(RIGHT)
    rng = np.random.default_rng(21)
    z, radii = [], []
    for _ in range(10):
        angle = rng.uniform(30.0, 55.0)
        T = plate_pose(LEFT, uv=(512.0, 600.0), distance_m=0.55, view_angle_deg=angle, rng=rng)
        images = [
            add_noise(downsample(render(c, [FIDUCIAL], T, rng=rng)), rng) for c in (LEFT, RIGHT)
        ]
        truth = T[:3, :3] @ FIDUCIAL.unit_normal
        start = perturb_pose(T, rng, translation_m=0.002, rotation_rad=np.radians(2.0))
        result = measure_plate_normal(
            images, [left, right], FIDUCIAL, centre_in_rover=apply_transform(start, FIDUCIAL.xyz_m),
            normal_in_rover=start[:3, :3] @ FIDUCIAL.unit_normal,
        )  # fmt: skip
        assert result.ok and result.observable
        error = result.tangent_basis @ truth  # the truth's tilt from the measured normal
        z.append(error / np.sqrt(np.diag(result.covariance_rad2)))
        radii.append(float(np.mean(result.radius_px)))
    within = np.abs(np.array(z)) <= 2.0
    assert 6.0 < np.median(radii) < 9.0  # outer rings of about 7 px, as in the missions
    # about 95 % expected (drawn plates are kinder than the missions' ones: there a constant
    # 0.04 px edge error covered 57-86 %, here it covers these 20 too)
    assert np.count_nonzero(within) >= 17


def test_edge_model_error_grows_with_the_rings_curvature() -> None:
    from kvres_core.detection.plate_normal import DEFAULT_CURVATURE_PX2

    scene = _scene(40.0, seed=5)
    kw = {"centre_in_rover": _detected_centre(scene), "normal_in_rover": scene["start"]}
    plain = measure_plate_normal(
        scene["images"], [LEFT, RIGHT], FIDUCIAL, systematic_px=0.0, curvature_px2=0.0, **kw
    )
    shipped = measure_plate_normal(scene["images"], [LEFT, RIGHT], FIDUCIAL, **kw)
    radius = float(np.mean(shipped.radius_px))
    added = (DEFAULT_CURVATURE_PX2 / radius) ** 2 / radius**2  # (edge px / radius px)^2
    np.testing.assert_allclose(
        shipped.covariance_rad2 - plain.covariance_rad2, added * np.eye(2), rtol=1e-6, atol=1e-12
    )
    with pytest.raises(ValueError, match=r"curvature_px2 must be >= 0, got 0\.0 and -1\.0"):
        measure_plate_normal(scene["images"], [LEFT, RIGHT], FIDUCIAL, curvature_px2=-1.0, **kw)
