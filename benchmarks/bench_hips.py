"""Time a HIPS refit of 500 poses on one core; print a table with the speed-up over scipy's
finite-difference Jacobian and the held-out result.

    .venv/bin/python benchmarks/bench_hips.py [--poses 500] [--repeats 3] [--seed 7]
        [--positions 69] [--grid-seed 5] [--table-only]

The data are Opportunity's rig (CAHVORE front hazcams, :func:`kvres_core.sim.mer_rig`) and
the lab bench (CAHVOR pair with a triad, :func:`kvres_core.sim.lab_rig`): commanded poses
from the simulator's sampler, kinematic fiducial centres from the nominal arm, detections =
projections through true cameras (the nominal ones turned by the landing shift or the
bench's effects, plus a few pixels of focal-length and principal-point error) with 0.2 px of
Gaussian noise; on MER the first 30 % of the poses are half resolution. Every refit frees
both cameras (:func:`kvres_core.hips.refit_camera_models`); each row is timed ``--repeats``
times and the best is shown. ``analytic`` is the module's Jacobian (analytic for the pose
and intrinsics, forward differences for O, R and E); ``numeric`` lets scipy difference every
parameter (``jac="2-point"``), the baseline of the ratio column. The held-out columns judge
the refit on 200 further poses: mean kinematic-vision residual with the nominal, the refitted
and the true models, and the calibration efficiency (true / refitted).

Then the HIPS paper's Table I on the lab scenario (``tests/lab_scenes.py``): the lab grid of
``--positions`` tool positions x 9 orientations (azimuth -0.25, 0, 0.25 rad times elevation
0, 0.25, 0.5 rad, :func:`kvres_core.sim.poses.lab_poses`), the poses whose three triad
fiducials the true cameras both see, split at random (seed ``--seed``) in the paper's
proportion of 213 training to 243 test poses; the bench's drifted cameras as above, 0.2 px
of noise. HIPS refits pose and intrinsics of both cameras on the training poses; the table
gives the mean +- standard deviation over the test poses of the absolute position (triad
centre), azimuth, elevation and orientation (angle between the normals) errors of the
vision-measured tool frame against the kinematic one, for the nominal, the HIPS and the true
models, and the cut of each mean (nominal / HIPS). ``--table-only`` skips the timing.

The targets are a refit of 500 poses in under 2 s on one core, and on the lab grid a cut of
the mean position error by at least 5x and of the mean orientation error by at least 1.5x.
"""

from __future__ import annotations

import os

# one core: BLAS threads would otherwise share the measurement with the rest of the machine
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kvres_core.arm.kinematics import fiducial_in_rover  # noqa: E402
from kvres_core.camera import half_resolution  # noqa: E402
from kvres_core.hips import refit_camera_models  # noqa: E402
from kvres_core.hips.compare import calibration_efficiency, evaluate_model_set  # noqa: E402
from kvres_core.hips.correspondences import Correspondences  # noqa: E402
from kvres_core.io.dataset import ModelSet  # noqa: E402
from kvres_core.sim import lab_rig, landing_shift, mer_rig, parse_effect, true_world  # noqa: E402
from kvres_core.sim.poses import sample_poses  # noqa: E402
from tests.lab_scenes import (  # noqa: E402
    LAB_EFFECTS,
    LENS_ERROR_PX,
    NOISE_PX,
    grid_table_one,
    lab_grid,
    lens_error,
)


def scene(
    rig_name: str, n_poses: int, seed: int
) -> tuple[Correspondences, Correspondences, ModelSet, ModelSet]:
    """(train, test, nominal, truth): ``n_poses`` training and 200 test poses."""
    rig = lab_rig() if rig_name == "lab" else mer_rig(rig_name)
    effects = (
        [parse_effect(e) for e in LAB_EFFECTS] if rig_name == "lab" else [landing_shift(rig_name)]
    )
    world = true_world(rig, effects, 0)
    truth = ModelSet(
        "truth",
        lens_error(world.left, LENS_ERROR_PX["left"]),
        lens_error(world.right, LENS_ERROR_PX["right"]),
    )
    rng = np.random.default_rng(seed)
    total = n_poses + 200
    angles = sample_poses(rig, {"placement": total}, rng).joint_angles
    fiducial = rig.fiducials[0]  # one fiducial per pose: a refit of n_poses detections
    points, _ = fiducial_in_rover(rig.arm, angles, fiducial.xyz_m, fiducial.normal)
    half = (np.arange(total) < 0.3 * total) & (rig_name != "lab")
    resolution = np.where(half, "half", "full")
    uv = []
    for model in (truth.left, truth.right):
        q = model.project(points)[0]
        q[half] = half_resolution(model).project(points[half])[0]
        uv.append(q + rng.normal(0.0, NOISE_PX, q.shape))
    data = Correspondences(
        pose_id=[f"p{k:04d}" for k in range(total)],
        fiducial=fiducial.name,
        sol=np.arange(total),
        resolution=resolution,
        points_in_rover=points,
        uv_left=uv[0],
        uv_right=uv[1],
    )
    test = np.arange(total) >= n_poses  # the sampler's order is random
    return data.select(~test), data.select(test), ModelSet("nominal", rig.left, rig.right), truth


def print_table_one(n_positions: int, grid_seed: int, split_seed: int) -> dict[str, float]:
    """The HIPS paper's Table I on the lab grid (``tests/lab_scenes.py``); returns the cuts."""
    start = time.perf_counter()
    grid = lab_grid(n_positions=n_positions, seed=grid_seed)
    solved_s = time.perf_counter() - start
    rows, split, refit = grid_table_one(grid, split_seed=split_seed)
    print(
        f"Table I analogue, lab grid: {grid.n_positions} positions x 9 orientations = "
        f"{grid.n_grid} poses ({solved_s:.1f} s), {grid.n_usable} usable (triad visible in "
        f"both true cameras); random split {split.n_train_poses} train / {split.n_test_poses} "
        f"test (paper 213 / 243); {NOISE_PX} px detection noise"
    )
    if not rows:
        print(f"the refit failed: {refit.reason}")
        return {}
    keys = ("position_mm", "azimuth_deg", "elevation_deg", "orientation_deg")
    print(f"{'models':8} {'poses':>5} " + " ".join(f"{k:>17}" for k in keys))
    for name, row in rows.items():
        cells = [f"{row[k]['mean']:7.3f} +- {row[k]['std']:6.3f}" for k in keys]
        print(f"{name:8} {row['poses']:5d} " + " ".join(f"{c:>17}" for c in cells))
    cuts = {k: rows["nominal"][k]["mean"] / rows["hips"][k]["mean"] for k in keys}
    print(
        "nominal / HIPS mean: "
        + ", ".join(f"{k.split('_')[0]} {v:.2f}x" for k, v in cuts.items())
        + " (targets: position >= 5x, orientation >= 1.5x): "
        + ("met" if cuts["position_mm"] >= 5.0 and cuts["orientation_deg"] >= 1.5 else "NOT met")
    )
    return cuts


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--positions", type=int, default=69, help="lab grid positions")
    parser.add_argument("--grid-seed", type=int, default=5, help="seed of the lab grid")
    parser.add_argument("--table-only", action="store_true", help="only Table I")
    args = parser.parse_args(argv)
    if args.table_only:
        cuts = print_table_one(args.positions, args.grid_seed, args.seed)
        return 0 if cuts and cuts["position_mm"] >= 5.0 and cuts["orientation_deg"] >= 1.5 else 1

    header = (
        f"{'rig':5} {'model':8} {'subset':16} {'jacobian':9} {'poses':>5} {'params':>6} "
        f"{'nfev':>5} {'time_s':>7} {'ratio':>6} {'rms_px':>7} {'nominal_mm':>10} "
        f"{'hips_mm':>8} {'true_mm':>8} {'eff':>6}"
    )
    print(header)
    print("-" * len(header))
    worst = 0.0
    for rig_name in ("merb", "lab"):
        train, test, nominal, truth = scene(rig_name, args.poses, args.seed)
        nominal_mm = float(np.nanmean(evaluate_model_set(test, nominal).residual_mm))
        oracle = evaluate_model_set(test, truth)
        for subset in ("pose", "pose+intrinsics", "all"):
            baseline = float("nan")
            for jacobian in ("numeric", "analytic"):
                times = []
                for _ in range(args.repeats):
                    start = time.perf_counter()
                    result = refit_camera_models(
                        train,
                        nominal,
                        subset=subset,  # type: ignore[arg-type]
                        jacobian=jacobian,  # type: ignore[arg-type]
                    )
                    times.append(time.perf_counter() - start)
                best = min(times)
                if jacobian == "numeric":
                    baseline = best
                else:
                    worst = max(worst, best)
                if not result.ok or result.model_set is None:
                    print(f"{rig_name:5} {subset:16} {jacobian:9} failed: {result.reason}")
                    continue
                fitted = evaluate_model_set(test, result.model_set)
                left, right = result.left, result.right
                assert left is not None and right is not None
                print(
                    f"{rig_name:5} {type(nominal.left).__name__:8} {subset:16} {jacobian:9} "
                    f"{len(train):5d} {len(left.names):6d} {left.nfev + right.nfev:5d} "
                    f"{best:7.3f} {baseline / best:6.2f} "
                    f"{0.5 * (left.rms_after_px + right.rms_after_px):7.3f} "
                    f"{nominal_mm:10.2f} {np.nanmean(fitted.residual_mm):8.2f} "
                    f"{np.nanmean(oracle.residual_mm):8.2f} "
                    f"{calibration_efficiency(oracle, fitted):6.3f}"
                )
    print()
    print_table_one(args.positions, args.grid_seed, args.seed)
    print()
    print(
        f"slowest analytic refit of {args.poses} poses: {worst:.3f} s "
        f"(target < 2 s): {'met' if worst < 2.0 else 'NOT met'}"
    )
    return 0 if worst < 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
