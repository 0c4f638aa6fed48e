"""The arm, turret and plates at one pose, and whether a camera sees each plate.

:func:`build_scene` turns the true arm at a pose into the primitives the renderer ray-casts
(links, turret, instruments, the head and its fiducial plates, and an occluding bar when the
pose's :class:`PlateLook` asks for one); :func:`fiducial_truth` projects a plate's true centre
through a camera model and decides whether that camera sees it (in the image, facing it, not
hidden by the arm or the rover's parts).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.camera import CameraModel
from kvres_core.detection.fiducials import plane_basis
from kvres_core.sim.scene import Cylinder, Plate, Primitive, Sphere
from kvres_core.sim.world import Rig, TrueWorld

__all__ = ["FiducialTruth", "PlateLook", "build_scene", "fiducial_truth"]


@dataclass(frozen=True)
class PlateLook:
    """How the plates look in one pose (nuisances that change the pattern).

    ``contrast_scale`` < 1 is dust on the plate; ``highlight`` and ``shadow`` are as in
    :class:`~kvres_core.sim.scene.Plate`; ``occluder`` puts a cable-like bar between the
    plate and the cameras, covering about that fraction of the plate's radius.
    """

    contrast_scale: float = 1.0
    highlight: tuple[float, float, float, float] | None = None
    shadow: tuple[float, float, float] | None = None
    occluder: float | None = None


@dataclass(frozen=True)
class FiducialTruth:
    """Where a fiducial really is, and how one camera sees it."""

    name: str
    xyz_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    uv: tuple[float, float] | None
    in_image: bool
    facing: bool
    view_angle_deg: float
    occluded: bool

    @property
    def visible(self) -> bool:
        return bool(self.in_image and self.facing and not self.occluded)


def build_scene(
    rig: Rig,
    world: TrueWorld,
    joint_angles: npt.ArrayLike,
    *,
    attitude_rad: npt.ArrayLike | None = None,
    look: PlateLook = PlateLook(),
) -> tuple[list[Primitive], list[Plate]]:
    """The arm, turret and plates at one pose (true arm), rover frame.

    Returns
    -------
    primitives : list of Primitive
        Everything to ray-cast, plates included.
    plates : list of Plate
        The fiducial plates, in the order of ``world.fiducials``.
    """
    q = np.asarray(joint_angles, dtype=np.float64).reshape(1, -1)
    fk = forward_kinematics(world.arm, q, attitude_rad=attitude_rad)
    frames = fk.frames_in_rover[0]
    tool = fk.T_rover_from_tool[0]
    r_tool, t_tool = tool[:3, :3], tool[:3, 3]
    plates: list[Plate] = []
    for fid in world.fiducials:
        centre = r_tool @ fid.xyz_m + t_tool
        normal = r_tool @ fid.unit_normal
        u, _ = plane_basis(fid.unit_normal)
        plates.append(
            Plate(
                fid,
                centre,
                normal,
                r_tool @ u,
                rig.plate_radius_m,
                contrast=0.34 * look.contrast_scale,
                highlight=look.highlight,
                shadow=look.shadow,
            )
        )
    prims: list[Primitive] = list(plates)
    face = np.mean([p.centre for p in plates], axis=0)
    n = plates[0].normal
    prims.append(
        Cylinder(
            face - 0.0015 * n,
            face - rig.head_length_m * n,
            rig.head_radius_m,
            albedo=0.5,
            cap_albedo=0.3,
        )
    )
    turret = frames[-1]
    hub = turret[:3, 3]
    prims.append(Sphere(hub, rig.hub_radius_m, albedo=0.45))
    for length, angle, radius in rig.instruments:
        axis = turret[:3, :3] @ np.array([np.sin(angle), 0.0, np.cos(angle)])
        prims.append(Cylinder(hub, hub + length * axis, radius, albedo=0.55, cap_albedo=0.35))
    origins = frames[:, :3, 3]
    for a, b in itertools.pairwise(origins):
        if np.linalg.norm(b - a) > 0.03:
            prims.append(Cylinder(a, b, rig.link_radius_m, albedo=0.32))
    if look.occluder is not None:
        mid = 0.5 * (world.left.c + world.right.c)
        view = mid - plates[0].centre
        view /= np.linalg.norm(view)
        side = np.cross(view, n)
        side /= max(float(np.linalg.norm(side)), 1e-9)
        along = np.cross(view, side)
        centre = plates[0].centre + 0.05 * view + (1.0 - look.occluder) * rig.plate_radius_m * side
        prims.append(Cylinder(centre - 0.08 * along, centre + 0.08 * along, 0.006, albedo=0.25))
    return prims, plates


def fiducial_truth(
    model: CameraModel,
    plate: Plate,
    primitives: Sequence[Primitive],
    *,
    occluders: Sequence[Primitive] = (),
) -> FiducialTruth:
    """Project a plate's true centre and decide whether the camera sees it.

    The plate is occluded when any of ``primitives`` (but itself) or ``occluders`` (the
    rover's parts) lies on the ray to its centre.
    """
    centre = plate.centre
    (uv_arr, _rng) = model.project(centre)
    uv = (float(uv_arr[0]), float(uv_arr[1]))
    to_cam = model.c - centre
    dist = float(np.linalg.norm(to_cam))
    cos_view = float(plate.normal @ to_cam) / dist
    ahead = float((centre - model.c) @ model.a) > 0.0
    finite = bool(np.all(np.isfinite(uv_arr)))
    in_image = (
        ahead and finite and -0.5 <= uv[0] <= model.xdim - 0.5 and -0.5 <= uv[1] <= model.ydim - 0.5
    )
    occluded = False
    if in_image:
        origin, direction = model.unproject(np.asarray(uv))
        d = direction / np.linalg.norm(direction)
        reach = float(np.linalg.norm(centre - origin))
        for prim in (*primitives, *occluders):
            if prim is plate:
                continue
            t = prim.hit(origin.reshape(1, 3), d.reshape(1, 3))[0]
            if t < reach - 1e-4:
                occluded = True
                break
    return FiducialTruth(
        name=plate.fiducial.name,
        xyz_m=(float(centre[0]), float(centre[1]), float(centre[2])),
        normal=(float(plate.normal[0]), float(plate.normal[1]), float(plate.normal[2])),
        uv=uv if finite else None,
        in_image=bool(in_image),
        facing=bool(cos_view > np.cos(np.radians(85.0))),
        view_angle_deg=float(np.degrees(np.arccos(np.clip(cos_view, -1.0, 1.0)))),
        occluded=occluded,
    )
