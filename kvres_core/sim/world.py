"""Simulated rigs (an arm, a stereo pair, fiducials) and the true world under effects.

``mer_rig("mera" | "merb")`` is a MER rover's IDD with the Moessbauer tool and its front
hazcam pair: the left camera is the real MER-1 FHAZ-L CAHVORE model (MER_FACTS §2; Opportunity
= ``merb``), the right one that model moved 0.10 m along rover +y and turned slightly (the
real right models were never published). Spirit (``mera``) uses the same lens, displaced by a
few millimetres and milliradians. ``lab_rig()`` is a HIPS-style bench: the same 5-joint arm
in front of a narrower CAHVOR stereo pair, with a triad of ring fiducials on the tool.

:func:`true_world` applies :mod:`~kvres_core.sim.effects` at a sol: the truth the images are
rendered from, which equals the nominal rig when no effect is present.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import ArmModel, RigidPose, apply_arm_changes, mer_arm
from kvres_core.camera import CAHV, CAHVOR, CAHVORE, CameraModel, rotate_model, translate_model
from kvres_core.detection.fiducials import Fiducial, mbcp, triad
from kvres_core.errors import ConfigurationError
from kvres_core.sim.effects import Effect, effects_at

__all__ = [
    "MER1_FHAZ_LEFT",
    "Rig",
    "TrueWorld",
    "camera_pair_midpoint",
    "lab_rig",
    "mer_rig",
    "true_world",
]


#: The real MER-1 (Opportunity) front hazcam left model, SN 120 (reference/README.md).
MER1_FHAZ_LEFT = CAHVORE(
    c=[0.609331, -0.041064, -0.233849],
    a=[0.703447, -0.005161, 0.710729],
    h=[351.362, 452.204, 353.494],
    v=[35.8065, -1.75143, 682.705],
    o=[0.704402, -0.006062, 0.709775],
    r=[3e-06, -0.012015, -0.007525],
    e=[0.001442, 0.001522, 0.000483],
    mtype=3,
    mparm=0.37,
    xdim=1024,
    ydim=1024,
)


@dataclass(frozen=True, eq=False)
class Rig:
    """An arm, a stereo pair and the fiducials on the arm's tool.

    Parameters
    ----------
    name : str
        ``mera``, ``merb`` or ``lab``.
    arm : ArmModel
        Nominal arm model (what arm.json ships).
    left, right : CameraModel
        Nominal full-resolution camera models (the ``atlo`` set).
    fiducials : tuple of Fiducial
        Targets in the tool frame (dataset.json).
    style : str
        Background: ``"mars"`` (terrain and wheels) or ``"lab"``.
    instruments : tuple of (length_m, angle_rad, radius_m)
        Bodies on the turret other than the fiducial's own: cylinders from the turret origin
        along (sin angle, 0, cos angle) of the last DH frame (MER tools, MER_FACTS §4).
    plate_radius_m : float
        Radius of the plate each fiducial is painted on.
    link_radius_m : float
        Radius of the arm's links when drawn.
    """

    name: str
    arm: ArmModel
    left: CameraModel
    right: CameraModel
    fiducials: tuple[Fiducial, ...]
    style: str = "mars"
    instruments: tuple[tuple[float, float, float], ...] = ()
    plate_radius_m: float = 0.025
    head_radius_m: float = 0.032
    head_length_m: float = 0.06
    hub_radius_m: float = 0.055
    link_radius_m: float = 0.022

    def cameras(self) -> tuple[CameraModel, CameraModel]:
        return self.left, self.right


@dataclass(frozen=True, eq=False)
class TrueWorld:
    """The truth at one sol: arm, cameras and fiducials as they really are."""

    arm: ArmModel
    left: CameraModel
    right: CameraModel
    fiducials: tuple[Fiducial, ...]


def camera_pair_midpoint(left: CameraModel, right: CameraModel) -> FloatArray:
    """Midpoint of the two camera centres, rover frame (the ``head`` rotation centre)."""
    return np.asarray(0.5 * (left.c + right.c), dtype=np.float64)


def _move(model: CameraModel, rotvec: Sequence[float], shift: Sequence[float]) -> CameraModel:
    moved = rotate_model(model, np.asarray(rotvec, dtype=np.float64))
    return translate_model(moved, np.asarray(shift, dtype=np.float64))


def mer_rig(
    rover: str = "merb",
    *,
    inner_radius_m: float = 0.0095,
    outer_radius_m: float = 0.019,
) -> Rig:
    """The MER IDD with the Moessbauer tool and the front hazcam pair of ``rover``.

    Parameters
    ----------
    rover : str
        ``"mera"`` (Spirit) or ``"merb"`` (Opportunity).
    inner_radius_m, outer_radius_m : float
        MBCP ring radii (never published, MER_FACTS §4: configuration).
    """
    key = rover.lower()
    if key not in ("mera", "merb"):
        raise ConfigurationError(f"rig must be 'mera' or 'merb', got {rover!r}")
    arm = mer_arm(key, tool="mb")
    if key == "merb":
        left: CameraModel = MER1_FHAZ_LEFT
        right = _move(left, (0.0012, -0.0021, 0.0035), (0.0003, 0.1002, -0.0004))
    else:
        left = _move(MER1_FHAZ_LEFT, (-0.0018, 0.0026, -0.0011), (-0.0015, 0.0008, 0.0012))
        right = _move(left, (-0.0009, 0.0016, -0.0027), (-0.0002, 0.0996, 0.0005))
    # The MER turret's other instruments (MI, RAT, APXS) around the Moessbauer head.
    instruments = ((0.105, 0.0, 0.03), (0.13, 1.570796, 0.045), (0.105, 4.7124, 0.03))
    plate = mbcp(inner_radius_m=inner_radius_m, outer_radius_m=outer_radius_m)
    return Rig(
        key,
        arm,
        left,
        right,
        (plate,),
        "mars",
        instruments,
        plate_radius_m=1.3 * outer_radius_m,
        head_radius_m=1.3 * outer_radius_m + 0.007,
    )


def _cahv_looking(c: Sequence[float], look: Sequence[float], focal_px: float, size: int) -> CAHV:
    """A CAHV camera at ``c`` looking along ``look``, image x to the right (rover +y side)."""
    a = np.asarray(look, dtype=np.float64)
    a /= np.linalg.norm(a)
    down = np.array([0.0, 0.0, 1.0])
    right = np.cross(down, a)
    right /= np.linalg.norm(right)
    image_down = np.cross(a, right)
    centre = (size - 1) / 2.0
    h = focal_px * right + centre * a
    v = focal_px * image_down + centre * a
    return CAHV(c=np.asarray(c, dtype=np.float64), a=a, h=h, v=v, xdim=size, ydim=size)


def lab_rig(*, baseline_m: float = 0.2) -> Rig:
    """A HIPS-style lab bench: a 5-joint arm in front of a stereo pair, a triad on the tool.

    The arm is the Spirit IDD geometry on a bench; the cameras are CAHVOR models with a 70
    degree field of view, 0.2 m apart, 1 m behind and above the arm's base, looking down 30
    degrees. The lab frame follows the rover frame's convention (+x forward, +z down).
    """
    arm = mer_arm("mera", tool="mb")
    arm = dataclasses.replace(arm, base=RigidPose(xyz_m=(0.9, 0.0, 0.0), rpy_rad=(0.0, 0.0, 0.0)))
    look = (np.cos(np.radians(30.0)), 0.0, np.sin(np.radians(30.0)))
    models = []
    for y in (-baseline_m / 2.0, baseline_m / 2.0):
        cahv = _cahv_looking((0.0, y, -0.6), look, 730.0, 1024)
        models.append(
            CAHVOR(
                c=cahv.c,
                a=cahv.a,
                h=cahv.h,
                v=cahv.v,
                o=cahv.a,
                r=[0.0, -0.02, 0.004],
                xdim=1024,
                ydim=1024,
            )
        )
    fiducials = triad(spacing_m=0.06, ring_radii_m=(0.006, 0.012))
    return Rig(
        "lab",
        arm,
        models[0],
        models[1],
        tuple(fiducials),
        "lab",
        (),
        plate_radius_m=0.016,
        head_radius_m=0.055,
        head_length_m=0.03,
        hub_radius_m=0.05,
    )


def _camera_effect(
    left: CameraModel, right: CameraModel, effect: Effect, value: FloatArray
) -> tuple[CameraModel, CameraModel]:
    which = str(effect.param("camera"))
    if effect.cause == "camera_rotation":
        if which == "head":
            mid = camera_pair_midpoint(left, right)
            return rotate_model(left, value, about=mid), rotate_model(right, value, about=mid)
        if which == "left":
            return rotate_model(left, value), right
        return left, rotate_model(right, value)
    if which == "head":
        return translate_model(left, value), translate_model(right, value)
    if which == "left":
        return translate_model(left, value), right
    return left, translate_model(right, value)


def true_world(
    rig: Rig,
    effects: Sequence[Effect],
    sol: float,
    factors: Mapping[str, float] | None = None,
) -> TrueWorld:
    """The true arm, cameras and fiducials at ``sol`` (and pose ``factors``) under ``effects``.

    ``factors`` ({name: value}: ``temperature_c``, ``lmst_h``, ``roll_rad``, ``pitch_rad``,
    ``joint1`` ...) are needed by driven effects; without them the world is checked only
    (driven effects count at their reference).

    Raises
    ------
    ConfigurationError
        When an effect names a joint the arm does not have or a fiducial the rig lacks.
    """
    left, right = rig.left, rig.right
    fiducials = list(rig.fiducials)
    joint_offset: dict[int, float] = {}
    compliance: dict[int, float] = {}
    link: dict[tuple[int, str], float] = {}
    base_rot = np.zeros(3)
    base_shift = np.zeros(3)
    for effect in effects:
        if "joint" in dict(effect.params) and int(effect.param("joint")) > rig.arm.n_joints:
            raise ConfigurationError(
                f"effect {effect.cause}: joint is {effect.param('joint')}, the {rig.name} arm "
                f"has joints 1..{rig.arm.n_joints}"
            )
        drv = effect.driver or ""
        if drv.startswith("joint") and int(drv[5:]) > rig.arm.n_joints:
            raise ConfigurationError(
                f"effect {effect.cause}: driver is {drv!r}, the {rig.name} arm has joints "
                f"1..{rig.arm.n_joints}"
            )
        if effect.cause == "tool_offset":
            names = [f.name for f in rig.fiducials]
            if effect.param("fiducial") not in names:
                raise ConfigurationError(
                    f"effect tool_offset: fiducial is {effect.param('fiducial')!r}, the "
                    f"{rig.name} rig has {', '.join(names)}"
                )
    if factors is None:  # validation only: driven effects at their reference
        effects = [dataclasses.replace(e, driver=None, per_unit=None) for e in effects]
    for effect, value in effects_at(effects, sol, factors):
        cause = effect.cause
        if cause in ("camera_rotation", "camera_translation"):
            left, right = _camera_effect(left, right, effect, value)
        elif cause == "joint_offset":
            j = int(effect.param("joint"))
            joint_offset[j] = joint_offset.get(j, 0.0) + float(value[0])
        elif cause == "joint_compliance":
            j = int(effect.param("joint"))
            compliance[j] = compliance.get(j, 0.0) + float(value[0])
        elif cause == "link_length":
            key = (int(effect.param("joint")), str(effect.param("term")))
            link[key] = link.get(key, 0.0) + float(value[0])
        elif cause == "tool_offset":
            name = effect.param("fiducial")
            fiducials = [
                dataclasses.replace(f, xyz_m=f.xyz_m + value) if f.name == name else f
                for f in fiducials
            ]
        elif cause == "base_rotation":
            base_rot = base_rot + value
        elif cause == "base_translation":
            base_shift = base_shift + value
    arm = rig.arm
    if joint_offset or compliance or link or np.any(base_rot) or np.any(base_shift):
        arm = apply_arm_changes(
            arm,
            joint_offset=joint_offset or None,
            compliance=compliance or None,
            link=link or None,
            base_rotation=base_rot if np.any(base_rot) else None,
            base_translation=base_shift if np.any(base_shift) else None,
        )
    return TrueWorld(arm, left, right, tuple(fiducials))
