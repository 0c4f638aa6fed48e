"""Residual structure: the residuals of a model against every factor an analyst looks at.

For a batch of measurements and a world (nominal, or extended by a diagnosis),
:func:`residual_structure` returns plain arrays: the factors of each pose (sol, local time,
temperature, rover attitude, each joint angle, the gravity torque at each joint, the image
position in each camera, the range and the viewing angle), the image-plane residual in each
camera (measured minus predicted, pixels: the quiver fields), the 3D kinematic-vision
residual in the rover frame (vision minus kinematic, KVRes eq. 1) and its length.
:func:`factor_trends` bins the residual against each factor and ranks the factors by the
strongest rank correlation of a residual component with them: the structure an analyst should
look at first. Plots are drawn elsewhere (the app); these are their data.

>>> from kvres_core.diagnosis.structure import FACTOR_UNITS
>>> FACTOR_UNITS["torque"]
'N·m'
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.stats import rankdata

from kvres_core._checks import finite_or_none
from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import forward_kinematics, gravity_torques
from kvres_core.diagnosis.causes import Cause, Measurements, World, predict_changed, residual_3d

__all__ = [
    "FACTOR_UNITS",
    "ResidualStructure",
    "factor_trends",
    "rank_correlation",
    "residual_structure",
]


#: Units of the factors, by name prefix (``joint3`` -> ``joint``).
FACTOR_UNITS: Mapping[str, str] = {
    "sol": "sol",
    "lmst_h": "h",
    "temperature_c": "°C",
    "roll_rad": "rad",
    "pitch_rad": "rad",
    "joint": "rad",
    "torque": "N·m",
    "left_sample": "px",
    "left_line": "px",
    "right_sample": "px",
    "right_line": "px",
    "range_m": "m",
    "view_angle_deg": "deg",
}


@dataclass(frozen=True, eq=False)
class ResidualStructure:
    """Per-pose factors and residuals, N rows.

    Attributes
    ----------
    factors : dict of str to (N,) ndarray
        ``sol``, ``lmst_h``, ``temperature_c``, ``roll_rad``, ``pitch_rad``, ``joint1..J``,
        ``torque1..J`` (N·m), ``left_sample``, ``left_line``, ``right_sample``,
        ``right_line`` (predicted image position, px; image measurements only), ``range_m``
        (target to the cameras' midpoint) and ``view_angle_deg`` (target normal to that
        direction). NaN where unknown.
    residuals : dict of str to (N,) ndarray
        ``left_du_px``, ``left_dv_px``, ``right_du_px``, ``right_dv_px`` (measured minus
        predicted), ``x_mm``, ``y_mm``, ``z_mm`` (3D residual, rover frame) and
        ``residual_mm`` (its length).
    pose_id : tuple of str or None
    """

    factors: Mapping[str, FloatArray]
    residuals: Mapping[str, FloatArray]
    pose_id: tuple[str, ...] | None

    def quiver(self, camera: str) -> dict[str, FloatArray]:
        """The image-plane residual field of ``camera``: sample, line, du, dv (px)."""
        if camera not in ("left", "right"):
            raise ValueError(f"camera must be 'left' or 'right', got {camera!r}")
        return {
            "sample": self.factors[f"{camera}_sample"],
            "line": self.factors[f"{camera}_line"],
            "du": self.residuals[f"{camera}_du_px"],
            "dv": self.residuals[f"{camera}_dv_px"],
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready lists (NaN as None)."""

        def clean(a: FloatArray) -> list[float | None]:
            return [finite_or_none(x) for x in a]

        return {
            "pose_id": list(self.pose_id) if self.pose_id is not None else None,
            "factors": {k: clean(v) for k, v in self.factors.items()},
            "residuals": {k: clean(v) for k, v in self.residuals.items()},
        }


def _or_nan(value: FloatArray | None, n: int) -> FloatArray:
    return np.full(n, np.nan) if value is None else np.asarray(value, dtype=np.float64)


def residual_structure(
    world: World,
    meas: Measurements,
    *,
    changes: Sequence[tuple[Cause, npt.ArrayLike]] = (),
    normals: Mapping[str, npt.ArrayLike] | None = None,
) -> ResidualStructure:
    """Factors and residuals of ``meas`` under ``world`` (module docs).

    Parameters
    ----------
    world : World
    meas : Measurements
    changes : sequence of (Cause, (N, k) array_like)
        Per-pose cause values applied first (a model extended by a diagnosis, see
        :func:`kvres_core.diagnosis.causes.predict_changed`).
    normals : {target name: (3,) array_like}, optional
        Target face normals in the tool frame; +z of the tool frame when absent.
    """
    n, arm = meas.n, world.arm
    att = meas.attitude_rad
    factors: dict[str, FloatArray] = {
        "sol": meas.sol,
        "lmst_h": _or_nan(meas.lmst_h, n),
        "temperature_c": _or_nan(meas.temperature_c, n),
        "roll_rad": _or_nan(None if att is None else att[:, 0], n),
        "pitch_rad": _or_nan(None if att is None else att[:, 1], n),
    }
    for j in range(arm.n_joints):
        factors[f"joint{j + 1}"] = meas.joint_angles[:, j]
    torque = gravity_torques(arm, meas.joint_angles, attitude_rad=att)
    for j in range(arm.n_joints):
        factors[f"torque{j + 1}"] = torque[:, j]
    predicted = predict_changed(world, meas, changes)
    residual = meas.observed() - predicted
    r3 = residual_3d(world, meas, changes)
    tool = forward_kinematics(arm, meas.joint_angles, attitude_rad=att).T_rover_from_tool
    names = np.asarray(meas.fiducial, dtype=object)
    point = np.empty((n, 3))
    normal = np.empty((n, 3))
    for name in sorted(set(meas.fiducial)):
        rows = names == name
        nrm = np.asarray((normals or {}).get(name, (0.0, 0.0, 1.0)), dtype=np.float64)
        nrm = nrm / np.linalg.norm(nrm)
        point[rows] = tool[rows, :3, :3] @ world.target(name) + tool[rows, :3, 3]
        normal[rows] = tool[rows, :3, :3] @ nrm
    out: dict[str, FloatArray] = {}
    if meas.kind == "image" and world.left is not None and world.right is not None:
        factors["left_sample"], factors["left_line"] = predicted[:, 0], predicted[:, 1]
        factors["right_sample"], factors["right_line"] = predicted[:, 2], predicted[:, 3]
        eye = 0.5 * (world.left.c + world.right.c)
        to_eye = eye - point
        factors["range_m"] = np.linalg.norm(to_eye, axis=1)
        cos_view = np.einsum("ij,ij->i", to_eye, normal) / factors["range_m"]
        factors["view_angle_deg"] = np.degrees(np.arccos(np.clip(cos_view, -1.0, 1.0)))
        for i, key in enumerate(("left_du_px", "left_dv_px", "right_du_px", "right_dv_px")):
            out[key] = residual[:, i]
    for i, axis in enumerate("xyz"):
        out[f"{axis}_mm"] = 1000.0 * r3[:, i]
    out["residual_mm"] = 1000.0 * np.linalg.norm(r3, axis=1)
    return ResidualStructure(factors, out, meas.pose_id)


def rank_correlation(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Spearman's rank correlation over the pairs where both are finite (NaN if undefined)."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    if np.sum(ok) < 3:
        return float("nan")
    ra, rb = rankdata(a[ok]), rankdata(b[ok])
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denom = float(np.sqrt(np.sum(ra**2) * np.sum(rb**2)))
    return float(np.sum(ra * rb) / denom) if denom > 0.0 else float("nan")


def factor_trends(structure: ResidualStructure, *, bins: int = 8) -> dict[str, dict[str, Any]]:
    """The residual binned against each factor, factors ordered by strength of structure.

    For each factor with data: ``edges`` (bins+1 quantile edges), ``count``, the per-bin
    median of every residual component (``median``: {component: (bins,)}), and
    ``strongest`` = (component, rank correlation) with the largest absolute correlation.
    The returned dict is ordered by that absolute correlation, largest first.
    """
    if bins < 1:
        raise ValueError(f"bins must be a positive number of bins, got {bins!r}")
    out: dict[str, dict[str, Any]] = {}
    for name, values in structure.factors.items():
        ok = np.isfinite(values)
        if np.sum(ok) < 3 or np.ptp(values[ok]) == 0.0:
            continue
        edges = np.unique(np.quantile(values[ok], np.linspace(0.0, 1.0, bins + 1)))
        which = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, edges.size - 2)
        medians: dict[str, list[float | None]] = {}
        best = ("", 0.0)
        for comp, res in structure.residuals.items():
            col: list[float | None] = []
            for b in range(edges.size - 1):
                sel = ok & (which == b) & np.isfinite(res)
                col.append(float(np.median(res[sel])) if np.any(sel) else None)
            medians[comp] = col
            rho = rank_correlation(values, res)
            if np.isfinite(rho) and abs(rho) > abs(best[1]):
                best = (comp, rho)
        counts = [int(np.sum(ok & (which == b))) for b in range(edges.size - 1)]
        out[name] = {"edges": edges.tolist(), "count": counts, "median": medians, "strongest": best}
    return dict(sorted(out.items(), key=lambda kv: -abs(kv[1]["strongest"][1])))
