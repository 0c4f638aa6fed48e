"""Rotations and rigid transforms, vectorised over leading axes.

Conventions (``spec/dataset-v1.md``): ``rpy_rad`` = [r, p, y] gives R = Rz(y) · Ry(p) · Rx(r);
a rotation vector is axis times angle (right hand). ``T_a_from_b`` is a 4x4 homogeneous
transform taking points in frame b to frame a.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray

__all__ = [
    "apply_transform",
    "invert_transform",
    "make_transform",
    "matrix_from_rotvec",
    "matrix_from_rpy",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotvec_from_matrix",
    "rpy_from_matrix",
    "skew",
]


def _axis_rotation(angle: npt.ArrayLike, axis: int) -> FloatArray:
    theta = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((*theta.shape, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rot_x(angle: npt.ArrayLike) -> FloatArray:
    """Rotation about x by ``angle`` (radians), shape (..., 3, 3)."""
    return _axis_rotation(angle, 0)


def rot_y(angle: npt.ArrayLike) -> FloatArray:
    """Rotation about y by ``angle`` (radians), shape (..., 3, 3)."""
    return _axis_rotation(angle, 1)


def rot_z(angle: npt.ArrayLike) -> FloatArray:
    """Rotation about z by ``angle`` (radians), shape (..., 3, 3)."""
    return _axis_rotation(angle, 2)


def matrix_from_rpy(rpy_rad: npt.ArrayLike) -> FloatArray:
    """R = Rz(y) · Ry(p) · Rx(r) from ``rpy_rad`` (..., 3)."""
    rpy = as_float_array(rpy_rad, ("*", 3), name="rpy_rad")
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def rpy_from_matrix(rotation: npt.ArrayLike) -> FloatArray:
    """Inverse of :func:`matrix_from_rpy` (pitch in [-pi/2, pi/2])."""
    r = as_float_array(rotation, ("*", 3, 3), name="rotation")
    flat = r.reshape(-1, 3, 3)
    ypr = Rotation.from_matrix(flat).as_euler("ZYX")
    return np.asarray(ypr[:, ::-1].reshape(*r.shape[:-2], 3), dtype=np.float64)


def matrix_from_rotvec(rotvec: npt.ArrayLike) -> FloatArray:
    """Rotation matrix (..., 3, 3) of rotation vectors (..., 3) (axis times angle)."""
    v = as_float_array(rotvec, ("*", 3), name="rotvec")
    flat = Rotation.from_rotvec(v.reshape(-1, 3)).as_matrix()
    return np.asarray(flat.reshape(*v.shape[:-1], 3, 3), dtype=np.float64)


def rotvec_from_matrix(rotation: npt.ArrayLike) -> FloatArray:
    """Rotation vector (..., 3) of rotation matrices (..., 3, 3)."""
    r = as_float_array(rotation, ("*", 3, 3), name="rotation")
    flat = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec()
    return np.asarray(flat.reshape(*r.shape[:-2], 3), dtype=np.float64)


def skew(vector: npt.ArrayLike) -> FloatArray:
    """Cross-product matrix [v]x with [v]x @ w = v x w, shape (..., 3, 3)."""
    v = as_float_array(vector, ("*", 3), name="vector")
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def make_transform(rotation: npt.ArrayLike, translation: npt.ArrayLike) -> FloatArray:
    """4x4 transforms (..., 4, 4) from rotations (..., 3, 3) and translations (..., 3)."""
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    lead = np.broadcast_shapes(r.shape[:-2], t.shape[:-1])
    out = np.zeros((*lead, 4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def invert_transform(transform: npt.ArrayLike) -> FloatArray:
    """Inverse of rigid transforms (..., 4, 4)."""
    t = as_float_array(transform, ("*", 4, 4), name="transform")
    r_t = np.swapaxes(t[..., :3, :3], -1, -2)
    return make_transform(r_t, -np.einsum("...ij,...j->...i", r_t, t[..., :3, 3]))


def apply_transform(transform: npt.ArrayLike, points: npt.ArrayLike) -> FloatArray:
    """Apply transforms (..., 4, 4) to points (..., 3), broadcasting leading axes."""
    t = np.asarray(transform, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return np.asarray(
        np.einsum("...ij,...j->...i", t[..., :3, :3], p) + t[..., :3, 3], dtype=np.float64
    )
