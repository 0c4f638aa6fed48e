"""Templates: ring points projected with the predicted pose (KVRes eqs. 1-2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kvres_core.detection.template as template_module
from kvres_core.camera import CAHV
from kvres_core.detection.fiducials import Fiducial, Ring, mbcp, triad
from kvres_core.detection.template import build_template, build_templates, view_geometry
from kvres_core.errors import ConfigurationError
from kvres_core.transforms import apply_transform, make_transform, rot_x
from tests.fiducial_scenes import hazcam, plate_pose

FOCAL = 500.0
CAMERA = CAHV([0, 0, 0], [0, 0, 1], [FOCAL, 0, 256], [0, FOCAL, 256], xdim=512, ydim=512)


def facing_pose(distance_m: float, tilt_rad: float = 0.0, xy_m: tuple[float, float] = (0, 0)):
    """Tool z pointing back at the camera (along -z), tilted about x."""
    rotation = np.diag([1.0, -1.0, -1.0]) @ rot_x(tilt_rad)
    return make_transform(rotation, [xy_m[0], xy_m[1], distance_m])


def test_exported_names_exist() -> None:
    for name in template_module.__all__:
        assert hasattr(template_module, name)


def test_head_on_plate_projects_to_circles_of_focal_times_radius_over_distance() -> None:
    template = build_template(mbcp(), facing_pose(0.7), CAMERA)
    assert template.ok and template.reason == ""
    np.testing.assert_allclose(template.centre_uv, [256.0, 256.0], atol=1e-12)
    np.testing.assert_allclose(template.ring_radius_px, FOCAL * np.array([0.0095, 0.019]) / 0.7)
    radius = np.linalg.norm(template.uv - template.centre_uv, axis=1)
    expected = FOCAL * np.where(template.ring_index == 0, 0.0095, 0.019) / 0.7
    np.testing.assert_allclose(radius, expected, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(template.direction, axis=1), 1.0)
    np.testing.assert_allclose(template.direction * radius[:, None], template.uv - 256.0)
    assert set(template.polarity[template.ring_index == 0]) == {1.0}
    assert set(template.polarity[template.ring_index == 1]) == {-1.0}
    assert template.aspect_ratio == pytest.approx(1.0, abs=1e-9)
    assert template.view_angle_rad == pytest.approx(0.0, abs=1e-9)


def test_sample_count_follows_projected_circumference() -> None:
    one = build_template(mbcp(), facing_pose(0.7), CAMERA, samples_per_px=1.0)
    two = build_template(mbcp(), facing_pose(0.7), CAMERA, samples_per_px=2.0)
    for ring in (0, 1):
        circumference = 2 * math.pi * one.ring_radius_px[ring]
        assert abs(np.sum(one.ring_index == ring) - circumference) <= 1.0
        assert abs(np.sum(two.ring_index == ring) - 2 * circumference) <= 1.0
    far = build_template(mbcp(), facing_pose(3.0), CAMERA, min_samples=24)
    assert np.sum(far.ring_index == 0) == 24  # 2 pi 1.6 px < 24: the floor applies


def test_oblique_plate_aspect_ratio_is_cosine_of_view_angle() -> None:
    template = build_template(mbcp(), facing_pose(2.0, math.radians(60.0)), CAMERA)
    assert template.ok
    assert math.degrees(template.view_angle_rad) == pytest.approx(60.0, abs=1e-6)
    assert template.aspect_ratio == pytest.approx(0.5, abs=2e-3)


def test_centre_is_the_projected_plate_centre_not_the_ellipse_centre() -> None:
    # Near and oblique: perspective moves the ellipse's centre away from the centre's image.
    template = build_template(mbcp(), facing_pose(0.25, math.radians(55.0)), CAMERA)
    outer = template.uv[template.ring_index == 1]
    ellipse_centre = 0.5 * (outer.min(axis=0) + outer.max(axis=0))
    assert np.linalg.norm(ellipse_centre - template.centre_uv) > 0.5
    uv, _ = CAMERA.project(apply_transform(facing_pose(0.25, math.radians(55.0)), [0, 0, 0]))
    np.testing.assert_allclose(template.centre_uv, uv, atol=1e-12)


@pytest.mark.parametrize(
    ("pose", "reason"),
    [
        (make_transform(np.eye(3), [0, 0, 0.7]), "seen from behind"),
        (facing_pose(-0.7), "behind the camera"),
        (facing_pose(0.7, math.radians(85.0)), "too obliquely"),
        (facing_pose(0.7, xy_m=(0.35, 0.0)), "not wholly in view"),
        (facing_pose(5.0), "too small"),
    ],
)
def test_invisible_plates_are_values_with_a_reason(pose: np.ndarray, reason: str) -> None:
    template = build_template(mbcp(), pose, CAMERA)
    assert not template.ok
    assert reason in template.reason
    assert template.n_samples == 0
    assert template.size_px == 0.0


def test_view_geometry_measures_angle_from_plate_to_camera() -> None:
    normal = np.array([0.0, math.sin(0.3), -math.cos(0.3)])
    uv, origin, angle = view_geometry(CAMERA, [0.0, 0.0, 1.0], normal)
    np.testing.assert_allclose(uv, [256.0, 256.0])
    np.testing.assert_allclose(origin, [0.0, 0.0, 0.0])
    assert angle == pytest.approx(0.3, abs=1e-12)


def test_templates_for_a_triad_are_centred_on_each_fiducial() -> None:
    fiducials = triad()
    T = facing_pose(0.8)
    templates = build_templates(fiducials, T, CAMERA, samples_per_px=1.5)
    assert [t.fiducial_name for t in templates] == ["triad1", "triad2", "triad3"]
    for fiducial, t in zip(fiducials, templates, strict=True):
        uv, _ = CAMERA.project(apply_transform(T, fiducial.xyz_m))
        np.testing.assert_allclose(t.centre_uv, uv, atol=1e-12)
        assert t.ok


def test_hazcam_view_of_a_plate_at_arm_range() -> None:
    rng = np.random.default_rng(3)
    camera = hazcam()
    T = plate_pose(camera, uv=(511.5, 511.5), distance_m=0.7, view_angle_deg=40.0, rng=rng)
    template = build_template(mbcp(), T, camera)
    assert template.ok
    assert math.degrees(template.view_angle_rad) == pytest.approx(40.0, abs=1e-6)
    # On the axis, 19 mm at 0.7 m with 455 px focal length, foreshortened by cos 40 deg along
    # one axis (off the axis a wide-angle view stretches it radially as well).
    assert 455 * 0.019 / 0.7 * 0.75 < template.ring_radius_px[1] < 455 * 0.019 / 0.7 * 1.05
    assert template.aspect_ratio == pytest.approx(math.cos(math.radians(40.0)), abs=0.02)


def test_bad_arguments_raise_naming_them() -> None:
    with pytest.raises(ValueError, match="T_rover_from_tool must have shape \\(4, 4\\)"):
        build_template(mbcp(), np.eye(3), CAMERA)
    with pytest.raises(ValueError, match="resolution must be 'full' or 'half'"):
        build_template(mbcp(), facing_pose(0.7), CAMERA, resolution="quarter")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="samples_per_px must be positive"):
        build_template(mbcp(), facing_pose(0.7), CAMERA, samples_per_px=0.0)
    unsized = CAHV([0, 0, 0], [0, 0, 1], [FOCAL, 0, 256], [0, FOCAL, 256])
    with pytest.raises(ConfigurationError, match="pass image_size"):
        build_template(mbcp(), facing_pose(0.7), unsized)
    template = build_template(mbcp(), facing_pose(0.7), unsized, image_size=(512, 512))
    assert template.ok


def test_single_ring_fiducial_of_negative_polarity() -> None:
    dark_dot = Fiducial("dot", np.zeros(3), np.array([0.0, 0.0, 1.0]), (Ring(0.01, -1),))
    template = build_template(dark_dot, facing_pose(0.5), CAMERA)
    assert template.ok
    assert set(template.polarity) == {-1.0}
    assert template.ring_radius_px == pytest.approx([FOCAL * 0.01 / 0.5])


def _reference_rings(fiducial, T, camera, *, samples_per_px=1.0, min_samples=16, max_samples=2048):
    """The template's points, ring by ring, as first written (one projection per ring and
    pass, nothing cached): what the batched, cached build must reproduce."""
    from kvres_core.detection.fiducials import plane_basis

    u, v = plane_basis(fiducial.normal)

    def ring_points(j, n):
        t = 2.0 * np.pi * np.arange(n) / n
        radius = fiducial.rings[j].radius_m
        in_tool = fiducial.xyz_m + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        return apply_transform(T, in_tool)

    centre_uv = camera.project(apply_transform(T, fiducial.xyz_m))[0]
    uv_parts, radii = [], []
    for j in range(len(fiducial.rings)):
        coarse, _ = camera.project(ring_points(j, min_samples))
        circumference = float(
            np.sum(np.linalg.norm(np.diff(coarse, axis=0, append=coarse[:1]), axis=-1))
        )
        n = int(np.clip(math.ceil(samples_per_px * circumference), min_samples, max_samples))
        ring_uv = np.asarray(camera.project(ring_points(j, n))[0])
        radii.append(float(np.mean(np.linalg.norm(ring_uv - centre_uv, axis=-1))))
        uv_parts.append(ring_uv)
    return np.concatenate(uv_parts), np.array(radii)


@pytest.mark.parametrize("fiducial", [mbcp(), *triad()], ids=lambda f: f.name)
def test_batched_cached_build_matches_the_ring_by_ring_reference(fiducial: Fiducial) -> None:
    camera = CAMERA
    rng = np.random.default_rng(12)
    checked = 0
    for distance in np.linspace(0.4, 1.6, 12):
        T = facing_pose(float(distance), tilt_rad=float(rng.uniform(-0.8, 0.8)))
        for samples_per_px in (0.5, 1.0, 3.0):
            built = build_template(fiducial, T, camera, samples_per_px=samples_per_px)
            if not built.ok:
                continue
            uv, radii = _reference_rings(fiducial, T, camera, samples_per_px=samples_per_px)
            assert built.uv.shape == uv.shape
            np.testing.assert_allclose(built.uv, uv, rtol=0, atol=1e-12)
            np.testing.assert_allclose(built.ring_radius_px, radii, rtol=1e-12, atol=0)
            polarity = [fiducial.rings[j].polarity for j in built.ring_index]
            assert built.polarity.tolist() == polarity
            checked += 1
    assert checked >= 12
    # Built again (the ring points now from the cache): the very same template.
    again = build_template(fiducial, T, camera)
    first = build_template(fiducial, T, camera)
    assert np.array_equal(again.uv, first.uv) and np.array_equal(again.direction, first.direction)
