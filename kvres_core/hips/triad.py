"""The lab triad's tool frame measured against the arm model's, and the HIPS paper's Table I.

The geometry (rigid fits, azimuth and elevation) is :mod:`kvres_core.geometry.orientation`;
here it is applied to three fiducials triangulated with one model set.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.detection.fiducials import Fiducial
from kvres_core.geometry.orientation import OrientationErrors, fit_rigid, orientation_errors
from kvres_core.hips.compare import Evaluation, evaluate_model_set
from kvres_core.hips.correspondences import Correspondences
from kvres_core.io.dataset import ModelSet

__all__ = ["TriadErrors", "table_one", "triad_errors"]


@dataclass(frozen=True, eq=False)
class TriadErrors:
    """Per-pose triad errors of one model set (see :func:`triad_errors`).

    ``pose_id`` (P,) are the poses whose three fiducials were all triangulated; ``errors``
    has leading shape (P,); ``vision_in_rover`` and ``kinematic_in_rover`` are (P, 3, 3), the
    fiducial centres in the order of ``fiducials``.
    """

    model_set: str
    pose_id: npt.NDArray[np.str_]
    errors: OrientationErrors
    vision_in_rover: FloatArray
    kinematic_in_rover: FloatArray


def triad_errors(
    data: Correspondences,
    model_set: ModelSet,
    fiducials: Sequence[Fiducial],
    *,
    evaluation: Evaluation | None = None,
) -> TriadErrors:
    """Vision-measured against kinematic tool frames of every pose with a complete triad.

    Parameters
    ----------
    data : Correspondences
        Rows of the triad's fiducials (others are ignored).
    model_set : ModelSet
        The camera models that triangulate the fiducials.
    fiducials : three Fiducial
        The triad, in the tool frame; their mean is the tool point compared, their common
        normal the surface normal.
    evaluation : Evaluation, optional
        A ready :func:`~kvres_core.hips.compare.evaluate_model_set` of ``data`` with ``model_set``.

    Notes
    -----
    Poses that lack a fiducial, or whose fiducial was not triangulated, are left out.
    """
    triad = list(fiducials)
    if len(triad) != 3 or len({f.name for f in triad}) != 3:
        raise ValueError(f"fiducials must be three distinct fiducials, got {len(triad)}")
    ev = evaluate_model_set(data, model_set) if evaluation is None else evaluation
    layout = np.stack([f.xyz_m for f in triad])
    poses = data.poses
    index = {p: i for i, p in enumerate(poses.tolist())}
    vision = np.full((poses.size, 3, 3), np.nan)
    kinematic = np.full((poses.size, 3, 3), np.nan)
    for k, fid in enumerate(triad):
        rows = np.flatnonzero(data.fiducial == fid.name)
        at = np.array([index[p] for p in data.pose_id[rows].tolist()], dtype=np.intp)
        vision[at, k] = ev.vision_in_rover[rows]
        kinematic[at, k] = data.points_in_rover[rows]
    complete = np.all(np.isfinite(vision), axis=(1, 2)) & np.all(
        np.isfinite(kinematic), axis=(1, 2)
    )
    vision, kinematic = vision[complete], kinematic[complete]
    layouts = np.broadcast_to(layout, vision.shape)
    r_v, t_v = fit_rigid(layouts, vision)
    r_k, t_k = fit_rigid(layouts, kinematic)
    errors = orientation_errors(
        r_v,
        t_v,
        r_k,
        t_k,
        point_in_tool=layout.mean(axis=0),
        normal_in_tool=triad[0].unit_normal,
    )
    return TriadErrors(model_set.name, poses[complete], errors, vision, kinematic)


def _mean_std(values: FloatArray, scale: float) -> dict[str, float]:
    v = np.abs(values[np.isfinite(values)]) * scale
    if v.size == 0:
        return {"mean": float("nan"), "std": float("nan")}
    return {"mean": float(np.mean(v)), "std": float(np.std(v))}


def table_one(results: Mapping[str, TriadErrors] | Sequence[TriadErrors]) -> dict[str, Any]:
    """The HIPS paper's Table I: mean and standard deviation of each error, per model set.

    Returns ``{set: {"poses": P, "position_mm": {"mean", "std"}, "azimuth_deg": ...,
    "elevation_deg": ..., "orientation_deg": ...}}``, of absolute errors (population std).
    """
    items = list(results.values()) if isinstance(results, Mapping) else list(results)
    degrees = 180.0 / np.pi
    out: dict[str, Any] = {}
    for item in items:
        e = item.errors
        out[item.model_set] = {
            "poses": int(item.pose_id.size),
            "position_mm": _mean_std(e.position_m, 1000.0),
            "azimuth_deg": _mean_std(e.azimuth_rad, degrees),
            "elevation_deg": _mean_std(e.elevation_rad, degrees),
            "orientation_deg": _mean_std(e.orientation_rad, degrees),
        }
    return out
