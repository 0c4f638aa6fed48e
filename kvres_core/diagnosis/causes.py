"""Candidate causes of a kinematic-vision residual, as parametric changes to the nominal world.

A :class:`World` is what the prediction of a measurement needs: the arm model, the camera
models at both resolutions and the targets (fiducial centres in the tool frame). A
:class:`Cause` names one entry of the diagnosis vocabulary (``spec/dataset-v1.md``, cause
table) with its parameters, and :func:`apply_cause` changes a world by a value of that cause,
in the spec's sign convention: the value says what happened to the world relative to the
nominal model.

=======================  ======================  ====================  =====================
cause                    params                  estimate              applied as
=======================  ======================  ====================  =====================
``camera_rotation``      camera: left/right/head ``rotation_rad`` (3)  rotate_model about C
                                                                       (head: about the
                                                                       midpoint of the Cs)
``camera_translation``   camera                  ``translation_m`` (3) translate_model
``joint_offset``         joint (1-based)         ``offset_rad``        theta_offset += value
``joint_compliance``     joint                   ``compliance_rad_     compliance += value
                                                 per_nm``
``link_length``          joint, term: a/d        ``delta_m``           a or d += value
``tool_offset``          fiducial                ``translation_m`` (3) target += value (tool
                                                                       frame)
``base_rotation``                                ``rotation_rad`` (3)  R_base <- exp(r) R_base
``base_translation``                             ``translation_m`` (3) base position += value
=======================  ======================  ====================  =====================

A :class:`~kvres_core.diagnosis.measurements.Measurements` batch (re-exported here) holds, per pose,
the commanded joint angles, the sol and either the image positions of a target in both cameras
or its 3D position in the rover frame. :func:`predict` gives what a world predicts for them,
:func:`cause_jacobian` the derivative of that prediction with respect to a cause's value
(central differences, exact for a quadratic), on which the fits of
:mod:`kvres_core.diagnosis.diagnose` are built.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.arm.jacobian import fiducial_jacobian_params
from kvres_core.arm.kinematics import ArmModel, apply_arm_changes, fiducial_in_rover
from kvres_core.camera import CameraModel, half_resolution, rotate_model, translate_model
from kvres_core.detection.fiducials import Fiducial
from kvres_core.diagnosis.measurements import Measurements
from kvres_core.geometry.stereo import triangulate

__all__ = [
    "CAUSE_KINDS",
    "Cause",
    "CauseKind",
    "Measurements",
    "World",
    "apply_cause",
    "apply_causes",
    "candidate_causes",
    "cause_jacobian",
    "cause_jacobians",
    "predict",
    "predict_changed",
    "residual_3d",
    "target_points",
    "world_from_models",
]


@dataclass(frozen=True)
class CauseKind:
    """One row of the cause vocabulary: its parameters, estimate key and size.

    ``step`` is the finite-difference step (and the scale of the fitted parameters): about the
    size of a real effect, in the estimate's unit.
    """

    params: tuple[str, ...]
    estimate: str
    size: int
    step: float
    cameras: bool = False


CAUSE_KINDS: Mapping[str, CauseKind] = {
    "camera_rotation": CauseKind(("camera",), "rotation_rad", 3, 1e-3, cameras=True),
    "camera_translation": CauseKind(("camera",), "translation_m", 3, 1e-3, cameras=True),
    "joint_offset": CauseKind(("joint",), "offset_rad", 1, 1e-3),
    "joint_compliance": CauseKind(("joint",), "compliance_rad_per_nm", 1, 1e-4),
    "link_length": CauseKind(("joint", "term"), "delta_m", 1, 1e-3),
    "tool_offset": CauseKind(("fiducial",), "translation_m", 3, 1e-3),
    "base_rotation": CauseKind((), "rotation_rad", 3, 1e-3),
    "base_translation": CauseKind((), "translation_m", 3, 1e-3),
}
_CAMERAS = ("left", "right", "head")


@dataclass(frozen=True)
class Cause:
    """A cause of the vocabulary and its parameters: ``Cause.make("joint_offset", joint=3)``.

    ``params`` is a tuple of (name, value) pairs sorted by name; use :meth:`make` to build one
    from keywords.
    """

    cause: str
    params: tuple[tuple[str, str | int], ...] = ()

    def __post_init__(self) -> None:
        if self.cause not in CAUSE_KINDS:
            raise ValueError(f"cause must be one of {sorted(CAUSE_KINDS)}, got {self.cause!r}")
        names = tuple(sorted(k for k, _ in self.params))
        if names != tuple(sorted(self.kind.params)):
            raise ValueError(f"{self.cause} takes params {self.kind.params}, got {tuple(names)}")
        object.__setattr__(self, "params", tuple(sorted(self.params)))
        values = dict(self.params)
        if "camera" in values and values["camera"] not in _CAMERAS:
            raise ValueError(f"camera must be one of {_CAMERAS}, got {values['camera']!r}")
        if "term" in values and values["term"] not in ("a", "d"):
            raise ValueError(f"term must be 'a' or 'd', got {values['term']!r}")
        if "joint" in values and not (isinstance(values["joint"], int) and values["joint"] >= 1):
            raise ValueError(f"joint must be a 1-based joint number, got {values['joint']!r}")

    @classmethod
    def make(cls, cause: str, **params: str | int) -> Cause:
        return cls(cause, tuple(sorted(params.items())))

    @property
    def kind(self) -> CauseKind:
        return CAUSE_KINDS[self.cause]

    @property
    def size(self) -> int:
        return self.kind.size

    def param(self, name: str) -> str | int:
        return dict(self.params)[name]

    @property
    def label(self) -> str:
        """``joint_offset(joint=3)``: a short readable name."""
        inner = ",".join(f"{k}={v}" for k, v in self.params)
        return f"{self.cause}({inner})"

    def estimate_dict(self, value: npt.ArrayLike) -> dict[str, float | list[float]]:
        """``{estimate key: value}`` as the report writes it (a float, or a list of 3)."""
        flat = np.atleast_1d(np.asarray(value, dtype=np.float64))
        out: float | list[float] = float(flat[0]) if self.size == 1 else [float(x) for x in flat]
        return {self.kind.estimate: out}


@dataclass(frozen=True, eq=False)
class World:
    """The models a prediction is made with.

    Attributes
    ----------
    arm : ArmModel
    left, right : CameraModel
        Full-resolution models.
    half_left, half_right : CameraModel
        Models of half-resolution images.
    targets : tuple of (name, (3,) ndarray)
        Target points (fiducial centres, or tool origins) in the tool frame, metres.
    """

    arm: ArmModel
    left: CameraModel | None
    right: CameraModel | None
    half_left: CameraModel | None
    half_right: CameraModel | None
    targets: tuple[tuple[str, FloatArray], ...]

    def target(self, name: str) -> FloatArray:
        for key, xyz in self.targets:
            if key == name:
                return xyz
        raise ValueError(f"fiducial must be one of {[k for k, _ in self.targets]}, got {name!r}")

    def cameras(self, half: bool) -> tuple[CameraModel, CameraModel]:
        pair = (self.half_left, self.half_right) if half else (self.left, self.right)
        if pair[0] is None or pair[1] is None:
            raise ValueError("this world has no camera models (a points-only diagnosis)")
        return pair[0], pair[1]


def world_from_models(
    arm: ArmModel,
    fiducials: Sequence[Fiducial] | Mapping[str, npt.ArrayLike],
    *,
    left: CameraModel | None = None,
    right: CameraModel | None = None,
    half_left: CameraModel | None = None,
    half_right: CameraModel | None = None,
) -> World:
    """A :class:`World` from an arm, fiducials (or ``{name: xyz_in_tool}``) and cameras.

    Half-resolution models default to :func:`~kvres_core.camera.half_resolution` of the full
    ones.
    """
    if isinstance(fiducials, Mapping):
        targets = tuple(
            (str(k), as_float_array(v, (3,), name=f"fiducials[{k!r}]"))
            for k, v in fiducials.items()
        )
    else:
        targets = tuple((f.name, np.asarray(f.xyz_m, dtype=np.float64)) for f in fiducials)
    if not targets:
        raise ValueError("fiducials must name at least one target")
    if (left is None) != (right is None):
        raise ValueError("left and right must be given together, or neither")
    if left is not None and right is not None:
        half_left = half_left if half_left is not None else half_resolution(left)
        half_right = half_right if half_right is not None else half_resolution(right)
    return World(arm, left, right, half_left, half_right, targets)


# --- changing the world ---------------------------------------------------------------------


def _move_cameras(
    world: World, which: str, rotvec: FloatArray | None, shift: FloatArray | None
) -> World:
    if world.left is None or world.right is None:
        raise ValueError("camera causes need a world with camera models")
    pivot = None
    if which == "head":
        pivot = 0.5 * (world.left.c + world.right.c)

    def move(model: CameraModel | None, side: str) -> CameraModel | None:
        if model is None or which not in (side, "head"):
            return model
        if rotvec is not None:
            model = rotate_model(model, rotvec, about=pivot)
        if shift is not None:
            model = translate_model(model, shift)
        return model

    return dataclasses.replace(
        world,
        left=move(world.left, "left"),
        right=move(world.right, "right"),
        half_left=move(world.half_left, "left"),
        half_right=move(world.half_right, "right"),
    )


def apply_cause(world: World, cause: Cause, value: npt.ArrayLike) -> World:
    """The world changed by ``value`` of ``cause`` (spec sign convention, see module docs).

    Parameters
    ----------
    world : World
    cause : Cause
    value : (k,) array_like
        k = ``cause.size`` (1 or 3), in the unit of the cause's estimate key.
    """
    # a private copy: values may be read-only views, which scipy's rotations refuse
    v = np.array(
        as_float_array(
            np.atleast_1d(np.asarray(value, dtype=np.float64)), (cause.size,), name="value"
        )
    )
    name = cause.cause
    if name == "camera_rotation":
        return _move_cameras(world, str(cause.param("camera")), v, None)
    if name == "camera_translation":
        return _move_cameras(world, str(cause.param("camera")), None, v)
    if name == "tool_offset":
        fid = str(cause.param("fiducial"))
        world.target(fid)  # validates the name
        targets = tuple((k, xyz + v if k == fid else xyz) for k, xyz in world.targets)
        return dataclasses.replace(world, targets=targets)
    arm: ArmModel = world.arm
    if name in ("joint_offset", "joint_compliance", "link_length"):
        joint = int(cause.param("joint"))
        if joint > arm.n_joints:
            raise ValueError(f"joint must be 1..{arm.n_joints} for this arm, got {joint}")
        if name == "joint_offset":
            arm = apply_arm_changes(arm, joint_offset={joint: float(v[0])})
        elif name == "joint_compliance":
            arm = apply_arm_changes(arm, compliance={joint: float(v[0])})
        else:
            arm = apply_arm_changes(arm, link={(joint, str(cause.param("term"))): float(v[0])})
    elif name == "base_rotation":
        arm = apply_arm_changes(arm, base_rotation=v)
    else:
        arm = apply_arm_changes(arm, base_translation=v)
    return dataclasses.replace(world, arm=arm)


def apply_causes(world: World, changes: Iterable[tuple[Cause, npt.ArrayLike]]) -> World:
    """Apply several (cause, value) changes in order (non-zero values only)."""
    for cause, value in changes:
        if np.any(np.asarray(value) != 0.0):
            world = apply_cause(world, cause, value)
    return world


def candidate_causes(world: World, *, kind: str = "image") -> tuple[Cause, ...]:
    """Every cause of the vocabulary that applies to ``world`` and measurements of ``kind``.

    Camera causes need image measurements; link terms with no effect on the kinematics (none
    in a DH chain) are kept, degenerate columns are dropped later by the fit.
    """
    if kind not in ("image", "points"):
        raise ValueError(f"kind must be 'image' or 'points', got {kind!r}")
    out: list[Cause] = []
    if kind == "image" and world.left is not None:
        for cam in _CAMERAS:
            out.append(Cause.make("camera_rotation", camera=cam))
        for cam in _CAMERAS:
            out.append(Cause.make("camera_translation", camera=cam))
    joints = range(1, world.arm.n_joints + 1)
    out += [Cause.make("joint_offset", joint=j) for j in joints]
    out += [Cause.make("joint_compliance", joint=j) for j in joints]
    out += [Cause.make("link_length", joint=j, term=t) for j in joints for t in ("a", "d")]
    out += [Cause.make("tool_offset", fiducial=name) for name, _ in world.targets]
    out += [Cause.make("base_rotation"), Cause.make("base_translation")]
    return tuple(out)


# --- predictions ----------------------------------------------------------------------------


def target_points(world: World, meas: Measurements) -> FloatArray:
    """Each measurement's target in the rover frame by the world's arm, (N, 3) metres."""
    out = np.empty((meas.n, 3))
    names = np.asarray(meas.fiducial, dtype=object)
    for name in sorted(set(meas.fiducial)):
        rows = names == name
        att = None if meas.attitude_rad is None else meas.attitude_rad[rows]
        points, _ = fiducial_in_rover(
            world.arm,
            meas.joint_angles[rows],
            world.target(name),
            (0.0, 0.0, 1.0),
            attitude_rad=att,
        )
        out[rows] = points
    return out


def predict(world: World, meas: Measurements) -> FloatArray:
    """What ``world`` predicts for ``meas``: (N, 4) image positions or (N, 3) points.

    Image rows are [u_left, v_left, u_right, v_right] through the full- or half-resolution
    models of each row's image.
    """
    points = target_points(world, meas)
    return points if meas.kind == "points" else _project(world, meas, points)


def _project(world: World, meas: Measurements, points: FloatArray) -> FloatArray:
    out = np.empty((meas.n, 4))
    half = np.asarray(meas.half, dtype=bool)
    for flag in (False, True):
        rows = half == flag
        if not np.any(rows):
            continue
        left, right = world.cameras(flag)
        uv_l, _ = left.project(points[rows])
        uv_r, _ = right.project(points[rows])
        out[rows] = np.concatenate([uv_l, uv_r], axis=1)
    return out


def cause_jacobian(
    world: World, meas: Measurements, cause: Cause, *, step: float | None = None
) -> FloatArray:
    """d prediction / d value of ``cause`` at ``world``, (N, D, k), by central differences.

    ``step`` defaults to the cause's :attr:`CauseKind.step`; central differences are exact for
    a prediction quadratic in the value, and effects of real size are nearly linear.
    """
    h = cause.kind.step if step is None else float(step)
    if not (np.isfinite(h) and h > 0.0):
        raise ValueError(f"step must be a positive number, got {step!r}")
    points = target_points(world, meas) if cause.kind.cameras else None

    def evaluate(changed: World) -> FloatArray:
        # camera causes leave the arm alone: project the same points
        return predict(changed, meas) if points is None else _project(changed, meas, points)

    cols = []
    for axis in range(cause.size):
        e = np.zeros(cause.size)
        e[axis] = h
        plus = evaluate(apply_cause(world, cause, e))
        minus = evaluate(apply_cause(world, cause, -e))
        cols.append((plus - minus) / (2.0 * h))
    return np.stack(cols, axis=-1)


def _grouped(
    world: World,
    meas: Measurements,
    changes: Sequence[tuple[Cause, npt.ArrayLike]],
    evaluate: Callable[[World, Measurements], FloatArray],
    width: int,
) -> FloatArray:
    """``evaluate`` per group of rows that share the values of ``changes``."""
    values = [
        (c, np.broadcast_to(np.asarray(v, dtype=np.float64), (meas.n, c.size))) for c, v in changes
    ]
    if not values:
        return evaluate(world, meas)
    stacked = np.concatenate([v for _, v in values], axis=1)
    keys, inverse = np.unique(stacked, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    out = np.full((meas.n, width), np.nan)
    for g in range(keys.shape[0]):
        rows = np.flatnonzero(inverse == g)
        changed = apply_causes(world, [(c, v[rows[0]]) for c, v in values])
        out[rows] = evaluate(changed, meas.subset(rows))
    return out


def predict_changed(
    world: World, meas: Measurements, changes: Sequence[tuple[Cause, npt.ArrayLike]]
) -> FloatArray:
    """:func:`predict` with per-measurement values of causes applied to ``world``.

    ``changes`` is a sequence of (Cause, (N, k) array_like); rows with equal values share one
    changed world (a model extended by step or drifting causes).
    """
    return _grouped(world, meas, changes, predict, meas.dims)


def residual_3d(
    world: World,
    meas: Measurements,
    changes: Sequence[tuple[Cause, npt.ArrayLike]] = (),
) -> FloatArray:
    """The kinematic-vision residual of each measurement in the rover frame, (N, 3) metres.

    Vision (the triangulation of the measured image positions through the world's cameras,
    or the measured point itself) minus the kinematic target position (KVRes eq. 1). NaN where
    a triangulation fails or a number is missing.

    Parameters
    ----------
    world : World
    meas : Measurements
    changes : sequence of (Cause, (N, k) array_like)
        Per-measurement values of causes applied to ``world`` first (see
        :func:`predict_changed`).
    """

    def evaluate(w: World, sub: Measurements) -> FloatArray:
        return _vision(w, sub) - target_points(w, sub)

    return _grouped(world, meas, changes, evaluate, 3)


def _vision(world: World, meas: Measurements) -> FloatArray:
    if meas.points_m is not None:
        return meas.points_m
    if meas.uv_left is None or meas.uv_right is None:  # pragma: no cover - by construction
        raise RuntimeError("image measurements without image positions")
    out = np.full((meas.n, 3), np.nan)
    half = np.asarray(meas.half, dtype=bool)
    for flag in (False, True):
        rows = half == flag
        if np.any(rows):
            left, right = world.cameras(flag)
            tri = triangulate(left, right, meas.uv_left[rows], meas.uv_right[rows])
            points = np.where(tri.ok[:, None], tri.points, np.nan)
            out[rows] = points
    return out


#: Parameter groups of :mod:`kvres_core.arm.jacobian` that give each arm cause's columns.
_ARM_GROUPS = {
    "joint_offset": "joint_offset",
    "joint_compliance": "compliance",
    "base_rotation": "base_rotation",
    "base_translation": "base_translation",
    "tool_offset": "tool_translation",
}


def _arm_group(cause: Cause) -> tuple[str, int | None]:
    if cause.cause == "link_length":
        return f"link_{cause.param('term')}", int(cause.param("joint"))
    group = _ARM_GROUPS[cause.cause]
    return group, int(cause.param("joint")) if "joint" in cause.kind.params else None


def _projection_jacobians(
    world: World, meas: Measurements, points: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """d uv / d point of each row's images, (N, 4, 3), and each row's camera centres (N, 2, 3)."""
    duv = np.empty((meas.n, 4, 3))
    centres = np.empty((meas.n, 2, 3))
    half = np.asarray(meas.half, dtype=bool)
    for flag in (False, True):
        rows = half == flag
        if np.any(rows):
            left, right = world.cameras(flag)
            _, _, j_l = left.project(points[rows], jacobian=True)
            _, _, j_r = right.project(points[rows], jacobian=True)
            duv[rows] = np.concatenate([j_l, j_r], axis=1)
            centres[rows] = np.stack([left.c, right.c])
    return duv, centres


def _camera_jacobian(
    world: World, cause: Cause, points: FloatArray, duv: FloatArray, centres: FloatArray
) -> FloatArray:
    """d uv / d value of a camera cause, (N, 4, 3), analytic.

    Turning a camera by r about a pivot p moves its image of X as turning X by -r about p
    does: X' = p + exp(-r) (X - p), so dX'/dr = [X - p]_x at r = 0; moving a camera by t
    is moving X by -t. ``head`` turns both about the midpoint of the full-resolution Cs,
    as :func:`apply_cause` does.
    """
    which = str(cause.param("camera"))
    out = np.zeros((points.shape[0], 4, 3))
    for i, side in enumerate(("left", "right")):
        if which not in (side, "head"):
            continue
        j = duv[:, 2 * i : 2 * i + 2, :]
        if cause.cause == "camera_translation":
            out[:, 2 * i : 2 * i + 2, :] = -j
            continue
        if which == "head":
            if world.left is None or world.right is None:
                raise ValueError("camera causes need a world with camera models")
            pivot = np.broadcast_to(0.5 * (world.left.c + world.right.c), points.shape)
        else:
            pivot = centres[:, i, :]
        v = points - pivot
        zero = np.zeros(v.shape[0])
        # [v]_x, the cross-product matrix of v, row by row
        skew_v = np.stack(
            [
                np.stack([zero, -v[:, 2], v[:, 1]], axis=-1),
                np.stack([v[:, 2], zero, -v[:, 0]], axis=-1),
                np.stack([-v[:, 1], v[:, 0], zero], axis=-1),
            ],
            axis=1,
        )
        out[:, 2 * i : 2 * i + 2, :] = j @ skew_v
    return out


def cause_jacobians(
    world: World, meas: Measurements, causes: Sequence[Cause]
) -> dict[Cause, FloatArray]:
    """d prediction / d value of every cause, {cause: (N, D, k)}.

    Arm causes use the analytic Jacobians of :func:`kvres_core.arm.jacobian.
    fiducial_jacobian_params` chained with the cameras' projection Jacobians (one forward
    kinematics per target for all of them); camera causes chain the projection Jacobians
    with the motion of the point relative to the camera (:func:`_camera_jacobian`), which
    :func:`cause_jacobian` checks by central differences.
    """
    out: dict[Cause, FloatArray] = {}
    arm_causes = [c for c in causes if not c.kind.cameras]
    camera_causes = [c for c in causes if c.kind.cameras]
    duv = None
    if meas.kind == "image" and (camera_causes or arm_causes):
        points = target_points(world, meas)
        duv, centres = _projection_jacobians(world, meas, points)
        for cause in camera_causes:
            out[cause] = _camera_jacobian(world, cause, points, duv, centres)
    elif camera_causes:
        raise ValueError("camera causes need image measurements")
    if not arm_causes:
        return out
    groups: tuple[str, ...] = ("joint_offset", "compliance", "link_a", "link_d")
    groups += ("base_rotation", "base_translation", "tool_translation")
    n_j = world.arm.n_joints
    dp = np.zeros((meas.n, 3, 4 * n_j + 9))
    names = np.asarray(meas.fiducial, dtype=object)
    for name in sorted(set(meas.fiducial)):
        rows = names == name
        att = None if meas.attitude_rad is None else meas.attitude_rad[rows]
        jac, _ = fiducial_jacobian_params(
            world.arm, meas.joint_angles[rows], world.target(name), params=groups, attitude_rad=att
        )
        dp[rows] = jac
    chained = dp if duv is None else duv @ dp
    start = {g: i * n_j for i, g in enumerate(groups[:4])}
    start.update({g: 4 * n_j + 3 * i for i, g in enumerate(groups[4:])})
    for cause in arm_causes:
        group, joint = _arm_group(cause)
        if cause.cause == "tool_offset" and str(cause.param("fiducial")) not in set(meas.fiducial):
            out[cause] = np.zeros((meas.n, meas.dims, 3))
            continue
        at = start[group] + (joint - 1 if joint is not None else 0)
        col = chained[:, :, at : at + cause.size].copy()
        if cause.cause == "tool_offset":  # only the rows of that target move
            col[names != str(cause.param("fiducial"))] = 0.0
        out[cause] = col
    return out
