"""HIPS refit: recovery of the true cameras, held-out residual, Jacobian, weights, failures."""

from __future__ import annotations

import functools
import importlib
import json
from pathlib import Path

import numpy as np
import pytest

import kvres_core.hips as hips
import kvres_core.hips._problem as hips_problem
from kvres_core.arm.kinematics import fiducial_in_rover
from kvres_core.camera import (
    CAHV,
    CameraModel,
    CameraParametrisation,
    half_resolution,
    read_model,
)
from kvres_core.hips.compare import calibration_efficiency, evaluate_model_set
from kvres_core.hips.correspondences import Correspondences
from kvres_core.io.dataset import ModelSet
from kvres_core.sim import lab_rig, landing_shift, mer_rig, true_world
from kvres_core.sim.poses import sample_poses

NOISE_PX = 0.2


@functools.cache
def _placements(rig_name: str, n: int, seed: int) -> np.ndarray:
    rig = lab_rig() if rig_name == "lab" else mer_rig(rig_name)
    angles = sample_poses(rig, {"placement": n}, np.random.default_rng(seed)).joint_angles
    angles.setflags(write=False)
    return angles


def calibration_error(model: CameraModel, rng: np.random.Generator, size: float) -> CameraModel:
    """A model whose pose and intrinsics are off by about ``size`` (1: a few mrad, mm, px)."""
    par = CameraParametrisation.from_model(model, "pose+intrinsics")
    x = par.vector()
    x[0:3] += size * rng.normal(0.0, 0.002, 3)
    x[3:6] += size * rng.normal(0.0, 0.002, 3)
    x[6:10] += size * rng.normal(0.0, 3.0, 4)
    x[10] += size * rng.normal(0.0, 5e-4)
    return par.to_model(x)


def observe(
    points: np.ndarray,
    truth: ModelSet,
    resolution: np.ndarray,
    rng: np.random.Generator,
    sigma_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Detections: true projections at each row's resolution plus Gaussian noise."""
    out = []
    for full in (truth.left, truth.right):
        uv = full.project(points)[0]
        half = resolution == "half"
        uv[half] = half_resolution(full).project(points[half])[0]
        out.append(uv + rng.normal(0.0, sigma_px, uv.shape))
    return out[0], out[1]


def mer_scene(
    *,
    n_poses: int = 360,
    seed: int = 7,
    sigma_px: float = NOISE_PX,
    half_fraction: float = 0.3,
) -> tuple[Correspondences, ModelSet, ModelSet]:
    """(data, nominal, truth) on Opportunity's rig: the landing shift and calibration error.

    Poses are sorted by sol over 0..899; the first ``half_fraction`` are half resolution.
    """
    rig = mer_rig("merb")
    rng = np.random.default_rng(seed)
    world = true_world(rig, [landing_shift("merb")], 0)
    truth = ModelSet(
        "truth",
        calibration_error(world.left, rng, 1.0),
        calibration_error(world.right, rng, 1.0),
    )
    angles = _placements("merb", n_poses, seed)
    plate = rig.fiducials[0]
    points, _ = fiducial_in_rover(rig.arm, angles, plate.xyz_m, plate.normal)
    sols = np.sort(rng.integers(0, 900, n_poses))
    resolution = np.where(np.arange(n_poses) < half_fraction * n_poses, "half", "full")
    uv_l, uv_r = observe(points, truth, resolution, rng, sigma_px)
    data = Correspondences(
        pose_id=[f"p{k:04d}" for k in range(n_poses)],
        fiducial="mbcp",
        sol=sols,
        resolution=resolution,
        points_in_rover=points,
        uv_left=uv_l,
        uv_right=uv_r,
        data_set="alpha",
    )
    return data, ModelSet("atlo", rig.left, rig.right), truth


@pytest.fixture(scope="module")
def scene() -> tuple[Correspondences, ModelSet, ModelSet]:
    return mer_scene()


def _halves(data: Correspondences) -> tuple[Correspondences, Correspondences]:
    train = np.arange(len(data)) % 3 != 0
    return data.select(train), data.select(~train)


# --- the refit ---------------------------------------------------------------------------------


def test_refit_cuts_held_out_residual_to_the_noise_floor(scene):
    data, nominal, truth = scene
    train, test = _halves(data)
    result = hips.refit_camera_models(train, nominal, subset="pose+intrinsics")
    assert result.ok, result.reason
    assert result.model_set is not None
    nominal_mm = np.nanmean(evaluate_model_set(test, nominal).residual_mm)
    oracle = evaluate_model_set(test, truth)
    fitted = evaluate_model_set(test, result.model_set)
    hips_mm = np.nanmean(fitted.residual_mm)
    # measured: nominal 13.5 mm, HIPS 1.1 mm, oracle 1.1 mm (efficiency 0.99)
    assert nominal_mm > 5.0 * hips_mm
    assert calibration_efficiency(oracle, fitted) >= 0.9
    assert result.after["mean_mm"] < result.before["mean_mm"] / 5.0
    for fit in (result.left, result.right):
        assert fit is not None
        assert fit.ok
        assert fit.rms_before_px > 1.0
        # two Gaussian components of 0.2 px: RMS length 0.28 px
        assert fit.rms_after_px == pytest.approx(np.sqrt(2) * NOISE_PX, rel=0.15)
        assert fit.warnings == ()


def test_refit_recovers_the_true_models_within_their_standard_errors(scene):
    data, nominal, truth = scene
    result = hips.refit_camera_models(data, nominal, subset="pose+intrinsics")
    points = data.points_in_rover
    for fit, start, true in (
        (result.left, nominal.left, truth.left),
        (result.right, nominal.right, truth.right),
    ):
        assert fit is not None
        # the true parameters around the same start: a fit to noise-free projections
        exact = hips.fit_camera(start, points, true.project(points)[0], subset="pose+intrinsics")
        assert exact.rms_after_px < 1e-6
        z = (fit.vector - exact.vector) / fit.stderr
        assert np.all(np.abs(z) < 4.5), dict(zip(fit.names, z.round(2), strict=True))


def test_pose_refit_finds_the_landing_shift_of_the_right_camera():
    rig = mer_rig("merb")
    shift = landing_shift("merb")
    world = true_world(rig, [shift], 0)
    angles = _placements("merb", 360, 7)
    plate = rig.fiducials[0]
    points, _ = fiducial_in_rover(rig.arm, angles, plate.xyz_m, plate.normal)
    rng = np.random.default_rng(8)
    uv = world.right.project(points)[0] + rng.normal(0.0, NOISE_PX, (len(points), 2))
    # C stays where it was: with it free, its trade-off with the turn costs 0.2 mrad
    fit = hips.fit_camera(
        rig.right, points, uv, subset="pose", fixed=("c_x", "c_y", "c_z"), camera="right"
    )
    assert fit.names == ("rot_x", "rot_y", "rot_z")
    turned = fit.vector - fit.start
    assert np.all(np.abs(turned - np.asarray(shift.estimate)) < 4.0 * fit.stderr)
    np.testing.assert_allclose(turned, shift.estimate, atol=5e-5)


def test_standard_errors_match_the_scatter_of_repeated_fits():
    rig = mer_rig("merb")
    angles = _placements("merb", 360, 7)[:120]
    plate = rig.fiducials[0]
    points, _ = fiducial_in_rover(rig.arm, angles, plate.xyz_m, plate.normal)
    par = CameraParametrisation.from_model(rig.right, "pose")
    true = par.to_model(par.vector() + np.array([0.002, -0.001, 0.001, 0.003, -0.002, 0.001]))
    clean = true.project(points)[0]
    rng = np.random.default_rng(2)
    fits = [
        hips.fit_camera(rig.right, points, clean + rng.normal(0, NOISE_PX, clean.shape),
                        subset="pose")
        for _ in range(40)
    ]  # fmt: skip
    scatter = np.std([f.vector for f in fits], axis=0, ddof=1)
    reported = np.median([f.stderr for f in fits], axis=0)
    # 40 draws estimate a standard deviation to about 11%
    np.testing.assert_allclose(scatter / reported, 1.0, atol=0.35)
    corr = fits[0].correlation
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert np.max(np.abs(corr - np.eye(6))) > 0.5  # C and the rotation trade off here


def test_analytic_and_numeric_jacobians_find_the_same_fit(scene):
    data, nominal, _ = scene
    train, _ = _halves(data)
    kw = {"resolution": train.resolution, "subset": "all"}
    analytic = hips.fit_camera(nominal.right, train.points_in_rover, train.uv_right, **kw)
    numeric = hips.fit_camera(
        nominal.right, train.points_in_rover, train.uv_right, jacobian="numeric", **kw
    )
    assert analytic.ok and numeric.ok
    assert analytic.rms_after_px == pytest.approx(numeric.rms_after_px, rel=1e-6)
    np.testing.assert_allclose(analytic.stderr, numeric.stderr, rtol=1e-3)
    uv_a = analytic.model.project(train.points_in_rover)[0]
    uv_n = numeric.model.project(train.points_in_rover)[0]
    assert np.max(np.abs(uv_a - uv_n)) < 1e-4


@pytest.mark.parametrize("rig_name", ["merb", "lab"])
def test_problem_jacobian_agrees_with_central_differences(rig_name):
    """CAHVORE (MER hazcam) and CAHVOR (lab) models, every parameter, away from the start."""
    rig = mer_rig("merb") if rig_name == "merb" else lab_rig()
    angles = _placements(rig_name, 360 if rig_name == "merb" else 120, 7)[:40]
    fid = rig.fiducials[0]
    points, _ = fiducial_in_rover(rig.arm, angles, fid.xyz_m, fid.normal)
    par = CameraParametrisation.from_model(rig.left, "all")
    x = par.vector()
    x[3:6] += [0.02, -0.03, 0.015]  # the SO(3) left Jacobian matters away from zero
    x[par.names.index("hs")] += 3.0
    resolution = np.where(np.arange(40) % 2 == 0, "half", "full")
    scale, offset = hips_problem.resolution_maps(resolution, 40)
    uv = rig.left.project(points)[0]
    problem = hips_problem.Problem(par, points, uv, scale, offset, np.linspace(0.5, 2.0, 40), 1e-6)
    jac = problem.jacobian(x)
    numeric = np.zeros_like(jac)
    for i in range(par.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        numeric[:, i] = (problem.residuals(up) - problem.residuals(down)) / (2 * h)
    relative = np.max(np.abs(jac - numeric), axis=0) / np.max(np.abs(numeric), axis=0)
    assert np.all(relative < 1e-5), dict(zip(par.names, relative, strict=True))


def test_half_resolution_detections_refit_the_full_resolution_model(scene):
    data, nominal, truth = scene
    half = data.select(data.resolution == "half")
    full = data.select(data.resolution == "full")
    assert len(half) > 80
    result = hips.refit_camera_models(half, nominal, subset="pose+intrinsics")
    assert result.ok
    assert result.model_set is not None
    # judged on the full-resolution rows, which the fit never saw
    oracle = evaluate_model_set(full, truth)
    fitted = evaluate_model_set(full, result.model_set)
    assert calibration_efficiency(oracle, fitted) > 0.8
    # the half models of the new set are the derived ones
    assert result.model_set.half_right == half_resolution(result.model_set.right)


# --- weights and losses --------------------------------------------------------------------------


def test_robust_loss_resists_false_detections(scene):
    data, nominal, truth = scene
    train, test = _halves(data)
    rng = np.random.default_rng(3)
    bad = rng.uniform(size=len(train)) < 0.1
    uv_r = train.uv_right.copy()
    uv_r[bad] += rng.normal(0.0, 25.0, (int(bad.sum()), 2))
    spoiled = Correspondences(
        pose_id=train.pose_id, fiducial=train.fiducial, sol=train.sol,
        resolution=train.resolution, points_in_rover=train.points_in_rover,
        uv_left=train.uv_left, uv_right=uv_r,
    )  # fmt: skip
    oracle = evaluate_model_set(test, truth)
    plain = hips.refit_camera_models(spoiled, nominal, loss="linear")
    robust = hips.refit_camera_models(spoiled, nominal, loss="soft_l1", loss_scale_px=0.5)
    assert plain.model_set is not None and robust.model_set is not None
    eff_plain = calibration_efficiency(oracle, evaluate_model_set(test, plain.model_set))
    eff_robust = calibration_efficiency(oracle, evaluate_model_set(test, robust.model_set))
    # measured: 0.6 with the squared loss, 0.97 with soft_l1
    assert eff_robust >= 0.9
    assert eff_plain < eff_robust - 0.1
    assert robust.provenance["loss"] == "soft_l1"


def test_target_weights_fit_the_work_volume_around_the_target():
    """A pose-only refit cannot absorb a focal-length error everywhere; weighted towards a
    target it absorbs it there, which is what HIPS positioning needs."""
    data, nominal, _ = mer_scene(half_fraction=0.0)
    rig = mer_rig("merb")
    par = CameraParametrisation.from_model(rig.right, "pose+intrinsics")
    x = par.vector()
    x[par.names.index("hs")] += 5.0
    truth = ModelSet("truth", rig.left, par.to_model(x))
    uv_l, uv_r = observe(data.points_in_rover, truth, data.resolution, np.random.default_rng(4),
                         NOISE_PX)  # fmt: skip
    data = Correspondences(
        pose_id=data.pose_id, fiducial=data.fiducial, sol=data.sol, resolution="full",
        points_in_rover=data.points_in_rover, uv_left=uv_l, uv_right=uv_r,
    )  # fmt: skip
    points = data.points_in_rover
    target = points[int(np.argmin(points[:, 1]))]  # at the edge of the work volume
    weights = hips.target_weights(points, target, radius_m=0.2)
    near = np.linalg.norm(points - target, axis=1) < 0.2
    assert 10 < near.sum() < len(data) / 10
    plain = hips.refit_camera_models(data, nominal, subset="pose")
    aimed = hips.refit_camera_models(
        data, nominal, subset="pose", weights=weights, weights_description="target"
    )
    assert plain.model_set is not None and aimed.model_set is not None
    near_plain = np.nanmean(evaluate_model_set(data, plain.model_set).residual_mm[near])
    near_aimed = np.nanmean(evaluate_model_set(data, aimed.model_set).residual_mm[near])
    # measured: 26 mm near the target with unity weights, 5.4 mm with the emphasis
    assert near_aimed < 0.4 * near_plain
    assert aimed.provenance["weights"] == "target"


def test_online_weights_along_an_approach_place_the_target_better():
    """On-line HIPS: the images taken on the way to a target, weighted up as the arm nears it,
    make the cameras right where the target is; HIPS then designates it more accurately."""
    data, nominal, _ = mer_scene(half_fraction=0.0)
    rig = mer_rig("merb")
    par = CameraParametrisation.from_model(rig.right, "pose+intrinsics")
    x = par.vector()
    x[par.names.index("hs")] += 5.0
    truth = ModelSet("truth", rig.left, par.to_model(x))
    known = data.points_in_rover
    target = known[int(np.argmin(known[:, 1]))]
    path = known.mean(axis=0) + np.linspace(0.0, 1.0, 16)[:, None] * (target - known.mean(axis=0))
    points = np.concatenate([known, path])
    step = np.concatenate([np.zeros(len(known)), np.arange(1, 17)])
    uv_l, uv_r = observe(points, truth, np.full(len(points), "full"), np.random.default_rng(4),
                         NOISE_PX)  # fmt: skip
    approach = Correspondences(
        pose_id=[f"q{k}" for k in range(len(points))], fiducial="mbcp",
        sol=np.zeros(len(points), dtype=np.int64), resolution="full", points_in_rover=points,
        uv_left=uv_l, uv_right=uv_r,
    )  # fmt: skip
    pixels = (truth.left.project(target)[0], truth.right.project(target)[0])
    error_mm = {}
    for growth in (1.0, 1.5):
        weights = hips.approach_weights(step, growth=growth)
        result = hips.refit_camera_models(approach, nominal, subset="pose", weights=weights)
        assert result.model_set is not None
        placed = hips.designate_target(result.model_set, *pixels)
        error_mm[growth] = 1000.0 * float(np.linalg.norm(placed.points - target))
    # measured: 32 mm with unity weights, 8.4 mm growing by 1.5 per image
    assert error_mm[1.5] < 0.5 * error_mm[1.0]


def test_target_and_approach_weights_values():
    points = np.array([[1.0, 0.0, 0.0], [1.1, 0.0, 0.0], [2.0, 0.0, 0.0]])
    w = hips.target_weights(points, [1.0, 0.0, 0.0], radius_m=0.1, floor=0.01)
    np.testing.assert_allclose(w, [1.01, 0.01 + np.exp(-0.5), 0.01 + np.exp(-50.0)])
    steps = hips.approach_weights([0, 1, 2, 3], growth=2.0)
    np.testing.assert_allclose(steps, [0.125, 0.25, 0.5, 1.0])
    with pytest.raises(ValueError, match="growth must be >= 1"):
        hips.approach_weights([0, 1], growth=0.5)
    with pytest.raises(ValueError, match="radius_m must be a positive"):
        hips.target_weights(points, [0, 0, 0], radius_m=0.0)


# --- what the data cannot tell, and failures -------------------------------------------------


def _plane_facing(model: CameraModel, rng: np.random.Generator, n: int = 80) -> np.ndarray:
    """Points on a 0.3 m square 0.8 m in front of the camera, parallel to its image plane."""
    a = model.a / np.linalg.norm(model.a)
    u = np.cross(a, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    st = rng.uniform(-0.15, 0.15, (n, 2))
    return np.asarray(model.c + 0.8 * a + st[:, :1] * u + st[:, 1:] * v)


def test_unconstrained_parameters_are_named_in_warnings():
    """Points on a plane parallel to the image plane cannot tell a CAHV camera's principal
    point and focal lengths from its position (the plane's image is a homography: 8 numbers
    for 11 parameters)."""
    rig = mer_rig("merb")
    rng = np.random.default_rng(5)
    cahv = CAHV(rig.right.c, rig.right.a, rig.right.h, rig.right.v, xdim=1024, ydim=1024)
    points = _plane_facing(cahv, rng)
    uv = cahv.project(points)[0] + rng.normal(0.0, NOISE_PX, (len(points), 2))
    fit = hips.fit_camera(cahv, points, uv, subset="pose+intrinsics", camera="right")
    assert fit.ok
    assert len(fit.warnings) == 3  # one per null direction
    assert all(w.startswith("right camera: the data do not constrain") for w in fit.warnings)
    named = {n for n in fit.names if any(n in w.split(":")[1] for w in fit.warnings)}
    assert {"c_x", "c_y", "c_z", "hc", "vc"} <= named
    assert np.all(np.isinf(fit.stderr[[fit.names.index(n) for n in named]]))
    assert np.all(np.isfinite(fit.stderr[[fit.names.index(n) for n in ("rot_z", "theta")]]))
    assert fit.condition > 1e6
    # the same camera and subset, with points at many depths: no warning
    spread = points + rng.uniform(-0.2, 0.2, (len(points), 1)) * cahv.a
    uv = cahv.project(spread)[0] + rng.normal(0.0, NOISE_PX, (len(points), 2))
    fit = hips.fit_camera(cahv, spread, uv, subset="pose+intrinsics", camera="right")
    assert fit.warnings == ()
    assert fit.condition < 1e4


def test_too_few_detections_fail_as_a_value(scene):
    data, nominal, _ = scene
    few = data.select(np.arange(4))
    result = hips.refit_camera_models(few, nominal, subset="pose+intrinsics")
    assert not result.ok
    assert result.model_set is None
    assert "left camera: 4 usable detections, at least 11 needed" in result.reason
    assert result.left is not None and not result.left.ok
    assert result.before["count"] == 4


def test_missing_detections_are_left_out_per_camera(scene):
    data, nominal, _ = scene
    uv_r = data.uv_right.copy()
    uv_r[::2] = np.nan
    gappy = Correspondences(
        pose_id=data.pose_id, fiducial=data.fiducial, sol=data.sol, resolution=data.resolution,
        points_in_rover=data.points_in_rover, uv_left=data.uv_left, uv_right=uv_r,
    )  # fmt: skip
    result = hips.refit_camera_models(gappy, nominal, subset="pose")
    assert result.left is not None and result.right is not None
    assert result.left.n_points == len(data)
    assert result.right.n_points == len(data) // 2


def test_invalid_options_raise(scene):
    data, nominal, _ = scene
    with pytest.raises(ValueError, match="loss must be one of"):
        hips.refit_camera_models(data, nominal, loss="square")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"weights must have shape \(360,\)"):
        hips.refit_camera_models(data, nominal, weights=np.ones(3))
    with pytest.raises(ValueError, match="weights must be >= 0"):
        hips.refit_camera_models(data, nominal, weights=-np.ones(len(data)))
    with pytest.raises(ValueError, match="subset must be one of"):
        hips.refit_camera_models(data, nominal, subset="everything")  # type: ignore[arg-type]


# --- the new model set, the target, the held-out report -----------------------------------------


def test_result_carries_provenance_and_saves_as_jpl_files(scene, tmp_path: Path):
    data, nominal, _ = scene
    result = hips.refit_camera_models(
        data, nominal, subset="pose", name="hips1",
        provenance={"window": {"sol_max": 600}, "job": 12, "date": "2026-01-02T03:04:05+00:00"},
    )  # fmt: skip
    assert result.model_set is not None
    record = result.provenance
    assert record["from_model_set"] == "atlo"
    assert record["subset"] == "pose"
    assert record["weights"] == "unity"
    assert record["window"] == {"sol_max": 600}
    assert record["job"] == 12
    assert record["date"] == "2026-01-02T03:04:05+00:00"
    assert record["resolutions"] == ["full", "half"]
    json.dumps(result.as_dict())  # JSON-ready
    written = hips.save_model_set(result.model_set, tmp_path / "hips1", provenance=record)
    names = sorted(str(p.relative_to(tmp_path)) for p in written)
    assert names == [
        "hips1/half/left.cahvore",
        "hips1/half/right.cahvore",
        "hips1/left.cahvore",
        "hips1/provenance.json",
        "hips1/right.cahvore",
    ]
    back = read_model(tmp_path / "hips1" / "right.cahvore")
    points = data.points_in_rover
    # the files hold 9 decimals: the projections agree to about 1e-5 px
    diff = back.project(points)[0] - result.model_set.right.project(points)[0]
    assert np.max(np.abs(diff)) < 1e-4
    half = read_model(tmp_path / "hips1" / "half" / "right.cahvore")
    assert half.xdim == 512
    assert json.loads((tmp_path / "hips1" / "provenance.json").read_text())["job"] == 12


def test_designate_target_triangulates_the_chosen_pixels(scene):
    _, _, truth = scene
    target = np.array([[0.95, 0.05, 0.12], [1.05, -0.2, 0.05]])
    picked = hips.designate_target(
        truth, truth.left.project(target)[0], truth.right.project(target)[0]
    )
    assert picked.ok.all()
    np.testing.assert_allclose(picked.points, target, atol=1e-9)
    half = hips.designate_target(
        truth,
        truth.half_left.project(target)[0],
        truth.half_right.project(target)[0],
        resolution="half",
    )
    np.testing.assert_allclose(half.points, target, atol=1e-9)


def test_held_out_refit_reports_the_later_mission(scene):
    data, nominal, _ = scene
    held = hips.held_out_refit(data, nominal, subset="pose+intrinsics")
    assert held.report is not None
    report = held.report
    assert set(report) == {"from_model_set", "new_model_set", "train", "test"}
    assert report["from_model_set"] == "atlo"
    assert report["new_model_set"] == "refit"
    sol_max = report["train"]["sol_max"]
    assert np.mean(data.sol <= sol_max) == pytest.approx(0.6, abs=0.02)
    assert report["train"]["poses"] + report["test"]["poses"] == len(data)
    assert report["test"]["mean_mm_after"] < report["test"]["mean_mm_before"] / 5.0
    assert held.refit.provenance["window"]["kind"] == "time"


def test_held_out_refit_without_enough_poses_gives_no_report(scene):
    data, nominal, _ = scene
    held = hips.held_out_refit(data.select(np.arange(12)), nominal, min_train_poses=10)
    assert held.report is None
    assert not held.refit.ok
    n_train = int(np.sum(held.split.train))
    assert 0 < n_train < 10
    assert held.refit.reason == (
        f"{n_train} training and {12 - n_train} test poses; at least 10 and 1 needed"
    )
    assert held.test_before["count"] == 12 - n_train


@pytest.mark.parametrize("module", ["", ".weights", ".fit", ".pair", ".held_out", "._problem"])
def test_exported_names_exist(module):
    imported = importlib.import_module("kvres_core.hips" + module)
    for name in imported.__all__:
        assert hasattr(imported, name), name
