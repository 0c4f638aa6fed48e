"""The HIPS paper's Table I with the plate alone: orientation from the rings against the triad's.

HIPS measured the end-effector's orientation with three fiducials (the lab triad,
:func:`kvres_core.geometry.orientation.triad_errors`) and wished for natural features of the
end-effector instead. The rings of a single plate give its facing direction
(:mod:`kvres_core.detection.plate_normal`); :func:`plate_table_one` sets the two side by side from
the same pipeline results: per model set, the triad's azimuth, elevation and orientation errors
(the rigid fit of its three triangulated centres against the kinematic ones) and the same of
each plate's measured normal against its kinematic one, mean and standard deviation of the
absolute errors, as :func:`kvres_core.geometry.orientation.table_one` reports them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from kvres_core.detection.fiducials import Fiducial
from kvres_core.geometry.orientation import fit_rigid, orientation_errors
from kvres_core.pipeline import PoseResult

__all__ = ["plate_table_one"]

_DEG = 180.0 / np.pi


def _stats(values: Sequence[float], scale: float) -> dict[str, float]:
    v = np.abs(np.asarray(values, dtype=np.float64)) * scale
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": float("nan"), "std": float("nan")}
    return {"mean": float(np.mean(v)), "std": float(np.std(v))}


def _triad_rows(results: Sequence[PoseResult], triad: Sequence[Fiducial]) -> dict[str, Any]:
    layout = np.stack([f.xyz_m for f in triad])
    vision, kinematic = [], []
    for result in results:
        found = {f.fiducial: f for f in result.fiducials if f.accepted}
        if all(t.name in found for t in triad):
            vision.append([found[t.name].vision_in_rover for t in triad])
            kinematic.append([found[t.name].kinematic_in_rover for t in triad])
    if not vision:
        return {"poses": 0}
    v, k = np.array(vision), np.array(kinematic)
    layouts = np.broadcast_to(layout, v.shape)
    r_v, t_v = fit_rigid(layouts, v)
    r_k, t_k = fit_rigid(layouts, k)
    e = orientation_errors(
        r_v, t_v, r_k, t_k, point_in_tool=layout.mean(axis=0), normal_in_tool=triad[0].unit_normal
    )
    return {
        "poses": int(v.shape[0]),
        "azimuth_deg": _stats(e.azimuth_rad.tolist(), _DEG),
        "elevation_deg": _stats(e.elevation_rad.tolist(), _DEG),
        "orientation_deg": _stats(e.orientation_rad.tolist(), _DEG),
    }


def _plate_rows(results: Sequence[PoseResult], names: set[str]) -> dict[str, Any]:
    rows = [
        f
        for r in results
        for f in r.fiducials
        if f.fiducial in names
        and f.accepted
        and f.plate_normal is not None
        and f.plate_normal.observable
        and np.isfinite(f.orientation_rad)
    ]
    if not rows:
        return {"plates": 0}
    return {
        "plates": len(rows),
        "azimuth_deg": _stats([f.orientation_azimuth_rad for f in rows], _DEG),
        "elevation_deg": _stats([f.orientation_elevation_rad for f in rows], _DEG),
        "orientation_deg": _stats([f.orientation_rad for f in rows], _DEG),
    }


def plate_table_one(
    results_by_set: Mapping[str, Sequence[PoseResult]], triad: Sequence[Fiducial]
) -> dict[str, dict[str, Any]]:
    """Per model set: ``{"triad": {...}, "plate": {...}}`` of azimuth, elevation and
    orientation errors (degrees, ``{"mean", "std"}`` of absolute values), with the number of
    poses (triad) or plates (rings) they are over.

    Parameters
    ----------
    results_by_set : mapping of str to sequence of PoseResult
        The pipeline's results with each model set (accepted detections are used).
    triad : three Fiducial
        The triad; its plates are also measured one by one.
    """
    fiducials = list(triad)
    if len(fiducials) != 3 or len({f.name for f in fiducials}) != 3:
        raise ValueError(f"triad must be three distinct fiducials, got {len(fiducials)}")
    names = {f.name for f in fiducials}
    return {
        name: {"triad": _triad_rows(results, fiducials), "plate": _plate_rows(results, names)}
        for name, results in sorted(results_by_set.items())
    }
