"""Orientation geometry: rigid fits, azimuth and elevation, and the orientation residual.

Three fiducials at known places on the tool (``kvres_core.detection.fiducials.triad``) fix the
tool's frame: the rigid motion that carries their tool-frame layout onto their triangulated centres
(least squares, :func:`fit_rigid`) is the *vision-measured* tool frame; the same fit onto the
kinematic centres is the arm model's. Their disagreement is reported as in the HIPS paper
(section II-E): the position error of the triad's centre, the azimuth and elevation errors of
the surface normal, and the angle between the two surface normals (the orientation error).

Azimuth and elevation follow the MER flight software's convention for a direction d in the
rover frame (+x forward, +y right, +z down): azimuth = atan2(d_y, d_x), elevation =
atan2(d_z, |(d_x, d_y)|) (``reference/MER_FACTS.md`` section 3).

>>> import numpy as np
>>> az, el = azimuth_elevation(np.array([1.0, 1.0, 0.0]))
>>> round(float(np.degrees(az)), 6), round(float(np.degrees(el)), 6)
(45.0, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray

__all__ = [
    "NormalResidual",
    "OrientationErrors",
    "azimuth_elevation",
    "fit_rigid",
    "normal_residual",
    "orientation_errors",
]


def fit_rigid(source: npt.ArrayLike, target: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The rotation R and translation t minimising sum |R source_k + t - target_k|^2.

    Parameters
    ----------
    source, target : (..., K, 3) array_like
        Corresponding points (K >= 3, not all on a line); NaN in a set gives a NaN result
        for that set.

    Returns
    -------
    rotation : (..., 3, 3) ndarray
        A proper rotation (det +1).
    translation : (..., 3) ndarray

    Notes
    -----
    Kabsch / Umeyama without scale: with centred points and H = sum s_k t_k^T = U S V^T,
    R = V diag(1, 1, sign det(V U^T)) U^T and t = mean(target) - R mean(source).
    """
    src = as_float_array(source, ("*", "N", 3), name="source", finite=False)
    tgt = as_float_array(target, src.shape, name="target", finite=False)
    if src.shape[-2] < 3:
        raise ValueError(f"source must hold at least 3 points per set, got {src.shape[-2]}")
    lead = src.shape[:-2]
    src = src.reshape(-1, *src.shape[-2:])
    tgt = tgt.reshape(-1, *tgt.shape[-2:])
    finite = np.all(np.isfinite(src), axis=(1, 2)) & np.all(np.isfinite(tgt), axis=(1, 2))
    rotation = np.full((src.shape[0], 3, 3), np.nan)
    translation = np.full((src.shape[0], 3), np.nan)
    if np.any(finite):
        s, t = src[finite], tgt[finite]
        cs, ct = s.mean(axis=1), t.mean(axis=1)
        h = np.einsum("nki,nkj->nij", s - cs[:, None], t - ct[:, None])
        u, _, vt = np.linalg.svd(h)
        v = np.swapaxes(vt, -1, -2)
        flip = np.sign(np.linalg.det(v @ np.swapaxes(u, -1, -2)))
        flip = np.where(flip == 0.0, 1.0, flip)
        d = np.ones((s.shape[0], 3))
        d[:, 2] = flip
        r = (v * d[:, None, :]) @ np.swapaxes(u, -1, -2)
        rotation[finite] = r
        translation[finite] = ct - np.einsum("nij,nj->ni", r, cs)
    return rotation.reshape(*lead, 3, 3), translation.reshape(*lead, 3)


def azimuth_elevation(direction: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Azimuth atan2(d_y, d_x) and elevation atan2(d_z, |(d_x, d_y)|) of directions (..., 3).

    Radians; rover frame (+z down), so a direction pointing down has positive elevation.
    """
    d = as_float_array(direction, ("*", 3), name="direction", finite=False)
    azimuth = np.arctan2(d[..., 1], d[..., 0])
    elevation = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    return np.asarray(azimuth, dtype=np.float64), np.asarray(elevation, dtype=np.float64)


def _wrap(angle: FloatArray) -> FloatArray:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class OrientationErrors:
    """Vision-measured minus kinematic tool pose, leading shape ``...``.

    Attributes
    ----------
    position_m : (...) ndarray
        Distance between the two positions of the tool point.
    azimuth_rad, elevation_rad : (...) ndarray
        Signed azimuth and elevation differences of the surface normal, wrapped to
        [-pi, pi).
    orientation_rad : (...) ndarray
        Angle between the two surface normals.
    """

    position_m: FloatArray
    azimuth_rad: FloatArray
    elevation_rad: FloatArray
    orientation_rad: FloatArray


def orientation_errors(
    rotation_vision: npt.ArrayLike,
    translation_vision: npt.ArrayLike,
    rotation_kinematic: npt.ArrayLike,
    translation_kinematic: npt.ArrayLike,
    *,
    point_in_tool: npt.ArrayLike = (0.0, 0.0, 0.0),
    normal_in_tool: npt.ArrayLike = (0.0, 0.0, 1.0),
) -> OrientationErrors:
    """Position, azimuth, elevation and orientation errors of two tool poses.

    Parameters
    ----------
    rotation_vision, rotation_kinematic : (..., 3, 3) array_like
        Rover-from-tool rotations.
    translation_vision, translation_kinematic : (..., 3) array_like
        Rover-from-tool translations, metres.
    point_in_tool : (3,) array_like
        The tool point whose position is compared (the triad's centre, say).
    normal_in_tool : (3,) array_like
        The surface normal in the tool frame (normalised here).
    """
    r_v = as_float_array(rotation_vision, ("*", 3, 3), name="rotation_vision", finite=False)
    lead = r_v.shape[:-2]
    t_v = as_float_array(translation_vision, (*lead, 3), name="translation_vision", finite=False)
    r_k = as_float_array(rotation_kinematic, (*lead, 3, 3), name="rotation_kinematic", finite=False)
    t_k = as_float_array(
        translation_kinematic, (*lead, 3), name="translation_kinematic", finite=False
    )
    point = as_float_array(point_in_tool, (3,), name="point_in_tool")
    normal = as_float_array(normal_in_tool, (3,), name="normal_in_tool")
    length = float(np.linalg.norm(normal))
    if not length > 0.0:
        raise ValueError("normal_in_tool must be non-zero, got [0, 0, 0]")
    normal = normal / length
    p_v = r_v @ point + t_v
    p_k = r_k @ point + t_k
    n_v = r_v @ normal
    n_k = r_k @ normal
    az_v, el_v = azimuth_elevation(n_v)
    az_k, el_k = azimuth_elevation(n_k)
    # the angle between unit vectors from atan2(|a x b|, a . b): accurate near 0 as well
    cross = np.linalg.norm(np.cross(n_v, n_k), axis=-1)
    dot = np.sum(n_v * n_k, axis=-1)
    return OrientationErrors(
        position_m=np.asarray(np.linalg.norm(p_v - p_k, axis=-1), dtype=np.float64),
        azimuth_rad=_wrap(az_v - az_k),
        elevation_rad=np.asarray(el_v - el_k, dtype=np.float64),
        orientation_rad=np.asarray(np.arctan2(cross, dot), dtype=np.float64),
    )


@dataclass(frozen=True, eq=False)
class NormalResidual:
    """Measured against kinematic facing direction, leading shape ``...``, radians.

    ``angle_rad`` is the angle between the two unit normals (the orientation residual);
    ``azimuth_rad`` and ``elevation_rad`` are the signed differences, measured minus
    kinematic, of their azimuths (wrapped to [-pi, pi)) and elevations.
    """

    angle_rad: FloatArray
    azimuth_rad: FloatArray
    elevation_rad: FloatArray


def normal_residual(measured: npt.ArrayLike, kinematic: npt.ArrayLike) -> NormalResidual:
    """The orientation residual of measured normals (..., 3) against kinematic ones (..., 3).

    >>> r = normal_residual([0.0, 0.0, -1.0], [0.0, np.sin(0.1), -np.cos(0.1)])
    >>> round(float(np.degrees(r.angle_rad)), 4)
    5.7296
    """
    m = as_float_array(measured, ("*", 3), name="measured", finite=False)
    k = as_float_array(kinematic, m.shape, name="kinematic", finite=False)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = m / np.linalg.norm(m, axis=-1, keepdims=True)
        k = k / np.linalg.norm(k, axis=-1, keepdims=True)
    az_m, el_m = azimuth_elevation(m)
    az_k, el_k = azimuth_elevation(k)
    cross = np.linalg.norm(np.cross(m, k), axis=-1)
    dot = np.sum(m * k, axis=-1)
    return NormalResidual(
        angle_rad=np.asarray(np.arctan2(cross, dot), dtype=np.float64),
        azimuth_rad=_wrap(az_m - az_k),
        elevation_rad=np.asarray(el_m - el_k, dtype=np.float64),
    )
