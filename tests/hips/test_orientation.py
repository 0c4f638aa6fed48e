"""Triad orientation: rigid fit, azimuth/elevation, errors, and the HIPS Table I analogue."""

from __future__ import annotations

import numpy as np
import pytest

import kvres_core.geometry.orientation as orientation
import kvres_core.hips.triad as triad
from kvres_core.arm.kinematics import fiducial_in_rover
from kvres_core.hips.compare import calibration_efficiency, evaluate_model_set
from kvres_core.hips.correspondences import Correspondences
from kvres_core.sim import lab_rig
from kvres_core.transforms import matrix_from_rotvec
from tests import lab_scenes

from .test_hips import _placements


def test_fit_rigid_recovers_a_batch_of_motions():
    rng = np.random.default_rng(1)
    source = rng.normal(size=(5, 4, 3))
    rotation = matrix_from_rotvec(rng.normal(size=(5, 3)))
    translation = rng.normal(size=(5, 3))
    target = np.einsum("nij,nkj->nki", rotation, source) + translation[:, None]
    r, t = orientation.fit_rigid(source, target)
    np.testing.assert_allclose(r, rotation, atol=1e-12)
    np.testing.assert_allclose(t, translation, atol=1e-12)


def test_fit_rigid_of_a_mirrored_triangle_is_still_a_rotation():
    source = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    mirrored = source * np.array([1.0, -1.0, 1.0])
    r, _ = orientation.fit_rigid(source, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)
    nan = orientation.fit_rigid(source, np.full((3, 3), np.nan))[0]
    assert np.all(np.isnan(nan))
    with pytest.raises(ValueError, match="at least 3 points"):
        orientation.fit_rigid(source[:2], source[:2])


def test_azimuth_elevation_follow_the_rover_frame():
    az, el = orientation.azimuth_elevation(
        np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    )
    np.testing.assert_allclose(np.degrees(az), [0.0, 90.0, 0.0, 0.0], atol=1e-12)
    # +z is down: a direction pointing down has positive elevation
    np.testing.assert_allclose(np.degrees(el), [0.0, 0.0, 45.0, -90.0], atol=1e-12)


def test_orientation_errors_of_a_known_tilt_and_shift():
    r_k = matrix_from_rotvec(np.array([0.3, -0.2, 0.1]))
    t_k = np.array([1.0, 0.2, 0.1])
    tilt = matrix_from_rotvec(np.array([0.0, 0.0, 0.02]))  # about rover z: pure azimuth
    errors = orientation.orientation_errors(
        tilt @ r_k,
        t_k + np.array([0.003, 0.0, -0.004]),
        r_k,
        t_k,
        point_in_tool=(0.0, 0.0, 0.0),
        normal_in_tool=(0.0, 0.0, 2.0),
    )
    assert errors.position_m == pytest.approx(0.005)
    assert errors.azimuth_rad == pytest.approx(0.02)
    assert errors.elevation_rad == pytest.approx(0.0, abs=1e-12)
    n = r_k @ [0.0, 0.0, 1.0]
    # turning by 0.02 rad about z tilts the normal by 0.02 times its horizontal share
    assert errors.orientation_rad == pytest.approx(0.02 * np.hypot(n[0], n[1]), rel=1e-4)


def test_orientation_errors_wrap_azimuth_across_pi():
    r_k = matrix_from_rotvec(np.array([0.0, -np.pi / 2, 0.0]))  # tool z along rover -x
    turn = matrix_from_rotvec(np.array([0.0, 0.0, 0.01]))
    errors = orientation.orientation_errors(turn @ r_k, np.zeros(3), r_k, np.zeros(3))
    assert errors.azimuth_rad == pytest.approx(0.01)


# --- the lab scenario: HIPS Table I --------------------------------------------------------------

# The benchmark uses the whole grid of 69 positions; 24 of them (216 poses) keep the test's
# inverse kinematics near 15-20 s on a busy machine.
N_POSITIONS = 24


@pytest.fixture(scope="module")
def grid() -> lab_scenes.LabGrid:
    return lab_scenes.lab_grid(n_positions=N_POSITIONS, seed=5)


@pytest.fixture(scope="module")
def table(grid):
    rows, split, refit = lab_scenes.grid_table_one(grid, split_seed=3)
    assert refit.ok and refit.model_set is not None, refit.reason
    test = grid.data.select(split.test)
    sets = {"nominal": grid.nominal, "hips": refit.model_set, "truth": grid.truth}
    evaluations = {name: evaluate_model_set(test, ms) for name, ms in sets.items()}
    return rows, evaluations, split


def test_lab_grid_is_positions_times_orientations_with_the_triad_in_view(grid):
    assert grid.n_grid == 9 * N_POSITIONS
    # the grid's placements face the cameras: a few turned-away poses at most are lost
    assert 0.9 * grid.n_grid <= grid.n_usable <= grid.n_grid
    poses, counts = np.unique(grid.data.pose_id, return_counts=True)
    assert poses.size == grid.n_usable and np.all(counts == 3)
    assert {p.split("_")[1] for p in poses} == {"az-0.25", "az+0.00", "az+0.25"}
    assert {p.split("_")[2] for p in poses} == {"el0.00", "el0.25", "el0.50"}
    # every detection lies inside both images
    for uv in (grid.data.uv_left, grid.data.uv_right):
        assert np.all((uv > -0.5) & (uv < 1023.5))


def test_usable_drops_a_pose_whose_triad_faces_away(grid):
    q = lab_scenes._grid(N_POSITIONS, 5)[0][:2].copy()
    q[1, 4] += np.pi  # half a turn of the last joint: the plates' normal points along +x
    np.testing.assert_array_equal(lab_scenes.usable(q, grid.truth), [True, False])


def test_table_one_split_follows_the_paper_proportion(table, grid):
    rows, _, split = table
    n = grid.n_usable
    assert split.n_train_poses == round(n * 213 / 456)
    assert split.n_train_poses + split.n_test_poses == n
    assert rows["nominal"]["poses"] == rows["hips"]["poses"] == split.n_test_poses


def test_table_one_hips_cuts_position_and_orientation_errors(table):
    rows, _, _ = table
    nominal, hips = rows["nominal"], rows["hips"]
    # measured (24 positions, 213 usable, 99 / 114): position 4.48 -> 0.51 mm (8.7x),
    # orientation 2.82 -> 1.46 deg (1.9x); the true models give 0.51 mm and 1.46 deg. Over
    # 3 noise seeds x 6 split seeds the cuts ranged 6.6-9.1x and 1.8-2.1x, HIPS over the
    # true models 0.99-1.09 (position) and 0.99-1.01 (orientation).
    assert nominal["position_mm"]["mean"] >= 5.0 * hips["position_mm"]["mean"]
    assert nominal["orientation_deg"]["mean"] >= 1.5 * hips["orientation_deg"]["mean"]
    # HIPS is at the floor the detection noise sets
    assert hips["position_mm"]["mean"] < 1.15 * rows["truth"]["position_mm"]["mean"]
    assert hips["orientation_deg"]["mean"] < 1.05 * rows["truth"]["orientation_deg"]["mean"]
    for key in ("position_mm", "azimuth_deg", "elevation_deg", "orientation_deg"):
        assert np.isfinite(hips[key]["std"]) and hips[key]["std"] > 0.0


def test_lab_calibration_efficiency(table):
    _, evaluations, _ = table
    assert calibration_efficiency(evaluations["truth"], evaluations["hips"]) >= 0.9


def _exact_lab(n_poses: int = 30):
    """Rows of ``n_poses`` random lab placements, projected exactly through the true models."""
    rig = lab_rig()
    _, truth = lab_scenes.lab_truth()
    angles = _placements("lab", n_poses, 11)
    points = np.concatenate(
        [fiducial_in_rover(rig.arm, angles, f.xyz_m, f.normal)[0] for f in rig.fiducials]
    )
    exact = Correspondences(
        pose_id=[f"l{k:03d}" for k in range(n_poses)] * 3,
        fiducial=np.repeat([f.name for f in rig.fiducials], n_poses),
        sol=np.zeros(len(points), dtype=np.int64),
        resolution="full",
        points_in_rover=points,
        uv_left=truth.left.project(points)[0],
        uv_right=truth.right.project(points)[0],
    )
    return exact, truth, rig.fiducials


def test_triad_errors_vanish_with_exact_data_and_the_true_models():
    exact, truth, fiducials = _exact_lab(30)
    result = triad.triad_errors(exact, truth, fiducials)
    assert result.pose_id.size == 30
    assert np.max(result.errors.position_m) < 1e-9
    assert np.max(result.errors.orientation_rad) < 1e-8
    # a pose missing one fiducial is left out
    partial = exact.select(~((exact.pose_id == "l004") & (exact.fiducial == "triad2")))
    assert "l004" not in triad.triad_errors(partial, truth, fiducials).pose_id
    with pytest.raises(ValueError, match="three distinct fiducials"):
        triad.triad_errors(exact, truth, fiducials[:2])


def test_exported_names_exist():
    for name in orientation.__all__:
        assert hasattr(orientation, name), name
