"""Commanded arm configurations: where operations put the arm, and where they do not.

Joint space is sampled uniformly inside the arm's limits and each sample classified with the
nominal arm and cameras:

- ``placement``: the fiducial centre lies 0.3-0.9 m from both cameras, projects at least
  ``margin_px`` inside both images, faces both cameras at most 65 degrees from head-on, is
  not hidden by the rover's deck or wheels, and the arm stays above the ground. On MER the
  Moessbauer plate faces the cameras when the MI (opposite it on the turret) points down at a
  target, so MER placements also ask for the MI
  axis within 40 degrees of straight down: "the MBCP shows when the MI is placed on a target";
- ``edge_on``: as a placement, but seen 68-84 degrees from head-on by at least one camera;
- ``out_of_view``: the arm in front of the rover, its fiducial centre outside at least one
  image (or behind the camera).

:func:`lab_poses` gives the lab grid: positions times tool orientations, solved by inverse
kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.camera import CameraModel
from kvres_core.sim.background import mer_rover_parts
from kvres_core.sim.world import Rig

__all__ = ["POSE_KINDS", "PoseSample", "lab_poses", "sample_poses"]


POSE_KINDS = ("placement", "edge_on", "out_of_view")
_MI_AXIS = np.array([0.0, 0.0, 1.0])  # the MI looks along the turret frame's z (MER_FACTS §4)


@dataclass(frozen=True)
class PoseSample:
    """Commanded joint angles (N, J) and what kind of pose each is."""

    joint_angles: FloatArray
    kinds: tuple[str, ...]


def _fiducial_geometry(rig: Rig, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    fk = forward_kinematics(rig.arm, q)
    tool = fk.T_rover_from_tool
    centre_in_tool = np.mean([f.xyz_m for f in rig.fiducials], axis=0)
    centre = tool[:, :3, :3] @ centre_in_tool + tool[:, :3, 3]
    normal = tool[:, :3, :3] @ rig.fiducials[0].unit_normal
    return centre, normal, fk.frames_in_rover


def _camera_checks(
    model: CameraModel, centre: FloatArray, normal: FloatArray, margin_px: float
) -> tuple[npt.NDArray[np.bool_], FloatArray, FloatArray]:
    """(inside the image with margin, distance in m, view angle in degrees) per sample."""
    rel = centre - model.c
    dist = np.linalg.norm(rel, axis=1)
    ahead = rel @ model.a > 0.05
    with np.errstate(invalid="ignore"):
        uv, _ = model.project(centre)
    inside = (
        ahead
        & np.all(np.isfinite(uv), axis=1)
        & (uv[:, 0] > margin_px)
        & (uv[:, 0] < model.xdim - 1 - margin_px)
        & (uv[:, 1] > margin_px)
        & (uv[:, 1] < model.ydim - 1 - margin_px)
    )
    cos_view = -np.einsum("ij,ij->i", rel, normal) / dist
    return inside, dist, np.degrees(np.arccos(np.clip(cos_view, -1.0, 1.0)))


def _behind_rover(model: CameraModel, centre: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether the rover's own parts (deck, wheels) hide each point (N, 3) from a camera."""
    rel = centre - model.c
    dist = np.linalg.norm(rel, axis=1)
    direction = rel / dist[:, None]
    origins = np.broadcast_to(model.c, centre.shape)
    hidden = np.zeros(len(centre), dtype=bool)
    for part in mer_rover_parts():
        hidden |= part.hit(origins, direction) < dist
    return hidden


def _classify(rig: Rig, q: FloatArray, margin_px: float) -> dict[str, npt.NDArray[np.bool_]]:
    centre, normal, frames = _fiducial_geometry(rig, q)
    ground = 0.294 if rig.style == "mars" else 0.35
    origins_z = frames[:, 1:, 2, 3]
    above = np.all(origins_z < ground - 0.06, axis=1) & (centre[:, 2] < ground - 0.05)
    # in front of the cameras and clear of the rover body (x beyond the front wheels)
    clear = (centre[:, 0] > rig.left.c[0] + 0.12) & (frames[:, -1, 0, 3] > rig.left.c[0] + 0.1)
    ok_l, dist_l, ang_l = _camera_checks(rig.left, centre, normal, margin_px)
    ok_r, dist_r, ang_r = _camera_checks(rig.right, centre, normal, margin_px)
    seen_l = _camera_checks(rig.left, centre, normal, 0.0)[0]
    seen_r = _camera_checks(rig.right, centre, normal, 0.0)[0]
    near = (dist_l > 0.3) & (dist_l < 0.9) & (dist_r > 0.3) & (dist_r < 0.9)
    good = above & clear & near & ok_l & ok_r
    if rig.style == "mars":
        good &= ~_behind_rover(rig.left, centre) & ~_behind_rover(rig.right, centre)
    worst = np.maximum(ang_l, ang_r)
    placement = good & (worst < 65.0)
    if rig.style == "mars":
        mi_axis = frames[:, -1, :3, :3] @ _MI_AXIS
        placement &= mi_axis[:, 2] > np.cos(np.radians(40.0))
    return {
        "placement": placement,
        "edge_on": good & (worst > 68.0) & (worst < 84.0),
        "out_of_view": above & clear & ~(seen_l & seen_r) & (centre[:, 0] < 1.6),
    }


def sample_poses(
    rig: Rig,
    counts: dict[str, int],
    rng: np.random.Generator,
    *,
    margin_px: float = 60.0,
    batch: int = 20000,
    max_batches: int = 60,
) -> PoseSample:
    """Draw ``counts[kind]`` poses of each kind in :data:`POSE_KINDS`, in a shuffled order.

    Raises
    ------
    RuntimeError
        When ``max_batches`` batches of samples do not yield enough poses of a kind (a rig
        whose cameras cannot see its arm).
    """
    unknown = sorted(set(counts) - set(POSE_KINDS))
    if unknown:
        raise ValueError(f"counts has unknown pose kind {unknown[0]!r}, expected {POSE_KINDS}")
    lo = np.array([j.min_rad for j in rig.arm.joints])
    hi = np.array([j.max_rad for j in rig.arm.joints])
    found: dict[str, list[FloatArray]] = {k: [] for k in counts}
    have = dict.fromkeys(counts, 0)
    for _ in range(max_batches):
        if all(have[k] >= counts[k] for k in counts):
            break
        q = rng.uniform(lo, hi, size=(batch, len(lo)))
        masks = _classify(rig, q, margin_px)
        for kind in counts:
            need = counts[kind] - have[kind]
            if need > 0:
                picked = q[masks[kind]][:need]
                found[kind].append(picked)
                have[kind] += len(picked)
    short = [k for k in counts if have[k] < counts[k]]
    if short:
        raise RuntimeError(f"could not find {counts[short[0]]} {short[0]} poses for {rig.name}")
    angles = [np.concatenate(found[k]) if found[k] else np.zeros((0, len(lo))) for k in counts]
    kinds = [k for k in counts for _ in range(counts[k])]
    all_q = np.concatenate(angles) if angles else np.zeros((0, len(lo)))
    order = rng.permutation(len(kinds))
    return PoseSample(all_q[order], tuple(kinds[i] for i in order))


def _approach(az: float, el: float, normal: FloatArray) -> FloatArray:
    """Unit vector: ``normal`` turned by azimuth (about rover z) and elevation (tilted up)."""
    base_az = np.arctan2(normal[1], normal[0])
    base_el = np.arctan2(-normal[2], np.hypot(normal[0], normal[1]))
    a, e = base_az + az, base_el + el
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e)])


def _tool_point(
    rig: Rig, q: FloatArray, centre_in_tool: FloatArray, normal_in_tool: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rigid-arm fiducial centre (3,), normal (3,) and their Jacobian (6, J) at ``q`` (J,).

    Joint j turns about the z axis of DH frame j-1 through its origin o: the centre moves by
    z x (p - o) and the normal by z x n per radian; the normal's rows carry the residual's
    weight of 0.1.
    """
    fk = forward_kinematics(rig.arm, q[None, :], deflection=False)
    tool = fk.T_rover_from_tool[0]
    p = tool[:3, :3] @ centre_in_tool + tool[:3, 3]
    n = tool[:3, :3] @ normal_in_tool
    frames = fk.frames_in_rover[0, :-1]
    axes, origins = frames[:, :3, 2], frames[:, :3, 3]
    jac = np.concatenate([np.cross(axes, p - origins).T, 0.1 * np.cross(axes, n).T])
    return p, n, jac


def lab_poses(
    rig: Rig,
    rng: np.random.Generator,
    *,
    n_positions: int = 69,
    azimuths_rad: tuple[float, ...] = (-0.25, 0.0, 0.25),
    elevations_rad: tuple[float, ...] = (0.0, 0.25, 0.5),
    max_rounds: int = 200,
) -> tuple[FloatArray, list[tuple[int, float, float]]]:
    """The lab grid: ``n_positions`` tool positions times each (azimuth, elevation).

    Each position is that of a placement pose drawn by :func:`sample_poses`; its fiducial
    normal there (which faces the cameras) is then turned by each azimuth (about the vertical)
    and elevation (upwards), and the arm solved for the same position with the turned normal by
    bounded least squares on the rigid arm (analytic Jacobian), started from the drawn pose and
    then from the previous orientation's solution. An orientation is
    kept when the solution reaches the target to 0.1 mm and 0.1 mrad; a position is kept when
    all its orientations are.

    Placements are drawn in rounds of 4 per missing position, up to ``max_rounds`` rounds:
    few placements reach every default orientation (the first, 0.25 rad to the left, is often
    beyond the shoulder's limit), so the last missing positions may need many rounds. The
    rounds are the same for any limit, so a grid found within fewer rounds does not depend on
    ``max_rounds``.

    Returns
    -------
    joint_angles : (M, J) ndarray
    labels : list of (position index, azimuth, elevation)

    Raises
    ------
    RuntimeError
        When ``max_rounds`` rounds do not give ``n_positions`` positions (with the defaults,
        a chance of some 1e-13).
    """
    if max_rounds < 1:
        raise ValueError(f"max_rounds must be >= 1, got {max_rounds!r}")
    lo = np.array([j.min_rad for j in rig.arm.joints])
    hi = np.array([j.max_rad for j in rig.arm.joints])
    centre_in_tool = np.mean([f.xyz_m for f in rig.fiducials], axis=0)
    normal_in_tool = rig.fiducials[0].unit_normal
    out_q: list[FloatArray] = []
    labels: list[tuple[int, float, float]] = []
    index = 0
    for _ in range(max_rounds):
        if index >= n_positions:
            break
        draws = sample_poses(rig, {"placement": 4 * (n_positions - index)}, rng)
        for q0 in draws.joint_angles:
            if index >= n_positions:
                break
            solutions = _orientations(
                rig, q0, (lo, hi), centre_in_tool, normal_in_tool, azimuths_rad, elevations_rad
            )
            if len(solutions) == len(azimuths_rad) * len(elevations_rad):
                for q, az, el in solutions:
                    out_q.append(q)
                    labels.append((index, az, el))
                index += 1
    if index < n_positions:
        raise RuntimeError(
            f"found only {index} of {n_positions} lab positions in "
            f"max_rounds={max_rounds} rounds of draws"
        )
    return np.asarray(out_q), labels


def _orientations(
    rig: Rig,
    q0: FloatArray,
    bounds: tuple[FloatArray, FloatArray],
    centre_in_tool: FloatArray,
    normal_in_tool: FloatArray,
    azimuths_rad: tuple[float, ...],
    elevations_rad: tuple[float, ...],
) -> list[tuple[FloatArray, float, float]]:
    """The arm solved for the tool position of ``q0`` with its normal turned by each
    (azimuth, elevation), in order, until one does not reach the target."""
    tool0 = forward_kinematics(rig.arm, q0[None, :], deflection=False).T_rover_from_tool[0]
    target = tool0[:3, :3] @ centre_in_tool + tool0[:3, 3]
    normal0 = tool0[:3, :3] @ normal_in_tool
    solutions = []
    lo, hi = bounds
    start = np.clip(q0, lo, hi)
    memo: dict[bytes, tuple[FloatArray, ...]] = {}

    def point(
        q: FloatArray, memo: dict[bytes, tuple[FloatArray, ...]] = memo
    ) -> tuple[FloatArray, ...]:
        # the solver asks for the residual and the Jacobian at the same q: one FK
        key = q.tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = _tool_point(rig, q, centre_in_tool, normal_in_tool)
        return memo[key]

    for az in azimuths_rad:
        for el in elevations_rad:
            n_goal = _approach(az, el, normal0)

            def residual(
                q: FloatArray, n_goal: FloatArray = n_goal, target: FloatArray = target
            ) -> FloatArray:
                p, n, _ = point(q)
                return np.concatenate([p - target, 0.1 * (n - n_goal)])

            def jacobian(q: FloatArray) -> FloatArray:
                return point(q)[2]

            fit = least_squares(
                residual,
                start,
                jac=jacobian,
                bounds=(lo, hi),
                xtol=1e-12,
                ftol=1e-12,
                max_nfev=100,
            )
            if np.all(np.abs(fit.fun[:3]) < 1e-4) and np.all(np.abs(fit.fun[3:]) < 1e-5):
                solutions.append((fit.x, az, el))
                start = fit.x  # the next orientation is a small turn from this one
            else:
                break
        if len(solutions) < len(elevations_rad) * (azimuths_rad.index(az) + 1):
            break
    return solutions
