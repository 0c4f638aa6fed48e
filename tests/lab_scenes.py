"""The lab scenario of the HIPS paper's Table I, for the orientation tests and the benchmark.

The bench is the simulator's ``lab`` rig (a 5-joint arm, a CAHVOR stereo pair, a triad of
ring fiducials on the tool). Its poses are the lab grid (:func:`kvres_core.sim.poses.lab_poses`:
tool positions times 3 azimuths x 3 elevations of the tool's normal, 69 x 9 in the paper's
setup). The truth is the bench after its calibration drifted: the simulator's camera effects
(:data:`LAB_EFFECTS`, the head turned by a few mrad, the right camera turned, the left moved
by 2-3 mm) and lens errors of a few pixels in focal length and principal point
(:data:`LENS_ERROR_PX`). The nominal models are the rig's calibration.

A pose is *usable* when all three fiducials are visible in both true cameras: in the image,
facing the camera, and not hidden behind the arm or turret (the simulator's
:func:`~kvres_core.sim.render.fiducial_truth` on the true scene). Detections are the
projections of the true fiducial centres through the true cameras plus Gaussian noise; the
kinematic points are the arm model's. Usable poses are split at random in the paper's
proportion, 213 training to 243 test poses (:func:`paper_split`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kvres_core.arm.kinematics import fiducial_in_rover
from kvres_core.camera import CameraModel, CameraParametrisation
from kvres_core.detection.fiducials import Fiducial
from kvres_core.hips import refit_camera_models
from kvres_core.hips.correspondences import Correspondences, Split, random_split
from kvres_core.hips.triad import table_one, triad_errors
from kvres_core.io.dataset import ModelSet
from kvres_core.sim import lab_rig, parse_effect, true_world
from kvres_core.sim.poses import lab_poses
from kvres_core.sim.render import build_scene, fiducial_truth

NOISE_PX = 0.2
#: The cameras turned and moved after the bench's calibration (the simulator's effects) ...
LAB_EFFECTS = (
    "camera_rotation:camera=head,rotation_rad=[0.0015,-0.002,0.001]",
    "camera_rotation:camera=right,rotation_rad=[-0.002,0.003,-0.0015]",
    "camera_translation:camera=left,translation_m=[0.002,-0.002,0.0015]",
)
#: ... and their lenses differ from the calibration by a few pixels (hs, hc, vs, vc).
LENS_ERROR_PX = {"left": (4.0, -3.0, 3.0, 2.5), "right": (-4.0, 3.0, -5.0, -3.0)}
#: The HIPS paper's Table I split: training and test poses.
PAPER_TRAIN, PAPER_TEST = 213, 243


def lens_error(model: CameraModel, step: Sequence[float]) -> CameraModel:
    """``model`` with ``step`` px added to (hs, hc, vs, vc)."""
    par = CameraParametrisation.from_model(model, "pose+intrinsics")
    x = par.vector()
    x[6:10] += np.asarray(step, dtype=np.float64)
    return par.to_model(x)


def lab_truth() -> tuple[ModelSet, ModelSet]:
    """(nominal, truth): the lab rig's calibration and its drifted cameras."""
    rig = lab_rig()
    world = true_world(rig, [parse_effect(e) for e in LAB_EFFECTS], 0)
    truth = ModelSet(
        "truth",
        lens_error(world.left, LENS_ERROR_PX["left"]),
        lens_error(world.right, LENS_ERROR_PX["right"]),
    )
    return ModelSet("nominal", rig.left, rig.right), truth


@functools.cache
def _grid(n_positions: int, seed: int) -> tuple[np.ndarray, tuple[tuple[int, float, float], ...]]:
    q, labels = lab_poses(lab_rig(), np.random.default_rng(seed), n_positions=n_positions)
    q.setflags(write=False)
    return q, tuple(labels)


def usable(joint_angles: np.ndarray, truth: ModelSet) -> np.ndarray:
    """(M,) bool: all three fiducials visible in both true cameras at each pose (M, J)."""
    rig = lab_rig()
    world = true_world(rig, [parse_effect(e) for e in LAB_EFFECTS], 0)
    ok = np.ones(len(joint_angles), dtype=bool)
    for k, q in enumerate(joint_angles):
        primitives, plates = build_scene(rig, world, q)
        ok[k] = all(
            fiducial_truth(model, plate, primitives).visible
            for model in (truth.left, truth.right)
            for plate in plates
        )
    return ok


@dataclass(frozen=True, eq=False)
class LabGrid:
    """The usable poses of the lab grid (three rows each) and the models that saw them."""

    data: Correspondences
    nominal: ModelSet
    truth: ModelSet
    fiducials: tuple[Fiducial, ...]
    n_positions: int
    n_grid: int  # poses of the grid, usable or not

    @property
    def n_usable(self) -> int:
        return int(self.data.poses.size)


def lab_grid(
    *, n_positions: int = 69, seed: int = 5, noise_px: float = NOISE_PX, noise_seed: int = 1
) -> LabGrid:
    """The lab scenario: ``n_positions`` x 9 grid poses, detections of the usable ones."""
    rig = lab_rig()
    nominal, truth = lab_truth()
    q, labels = _grid(n_positions, seed)
    keep = usable(q, truth)
    q = q[keep]
    names = [
        f"l{pos:03d}_az{az:+.2f}_el{el:.2f}"
        for (pos, az, el), k in zip(labels, keep, strict=True)
        if k
    ]
    points = np.concatenate(
        [fiducial_in_rover(rig.arm, q, f.xyz_m, f.normal)[0] for f in rig.fiducials]
    )
    rng = np.random.default_rng(noise_seed)
    uv = [
        m.project(points)[0] + rng.normal(0.0, noise_px, (len(points), 2))
        for m in (truth.left, truth.right)
    ]
    n = len(q)
    data = Correspondences(
        pose_id=names * len(rig.fiducials),
        fiducial=np.repeat([f.name for f in rig.fiducials], n),
        sol=np.zeros(len(points), dtype=np.int64),
        resolution="full",
        points_in_rover=points,
        uv_left=uv[0],
        uv_right=uv[1],
        data_set="lab",
    )
    return LabGrid(data, nominal, truth, rig.fiducials, n_positions, len(labels))


def paper_split(data: Correspondences, *, seed: int) -> Split:
    """A random split by pose in the Table I proportion (213 train : 243 test)."""
    n_train = round(data.poses.size * PAPER_TRAIN / (PAPER_TRAIN + PAPER_TEST))
    return random_split(data, seed=seed, n_train=n_train)


def grid_table_one(grid: LabGrid, *, split_seed: int = 3) -> tuple[dict[str, Any], Split, Any]:
    """(Table I rows, split, refit result): nominal, HIPS and true models on the test split.

    HIPS refits pose and intrinsics of both cameras on the training split from the nominal
    models; the rows are :func:`kvres_core.geometry.orientation.table_one` of the test split.
    """
    split = paper_split(grid.data, seed=split_seed)
    train, test = grid.data.select(split.train), grid.data.select(split.test)
    refit = refit_camera_models(train, grid.nominal, subset="pose+intrinsics")
    if refit.model_set is None:
        return {}, split, refit
    sets = {"nominal": grid.nominal, "hips": refit.model_set, "truth": grid.truth}
    rows = table_one({k: triad_errors(test, m, grid.fiducials) for k, m in sets.items()})
    return rows, split, refit
