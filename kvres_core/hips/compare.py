"""How well a camera model set explains curated data: evaluation, windows, statistics.

:func:`evaluate_model_set` triangulates every row of a
:class:`~kvres_core.hips.correspondences.Correspondences` with a model set (the models of the
row's resolution) and measures the kinematic-vision residual (``kvres_core.geometry.residuals``,
eq. 1); :func:`compare_model_sets` summarises it per model set and window
(:func:`standard_windows`: the early half-resolution data, the training sol, recent data, all
full-resolution data).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from kvres_core._types import BoolArray, FloatArray
from kvres_core.geometry.residuals import DEFAULT_SPEC_MM, kinematic_vision_residual, summarize
from kvres_core.geometry.stereo import triangulate
from kvres_core.hips.correspondences import RESOLUTIONS, Correspondences, pose_sols
from kvres_core.io.dataset import ModelSet

if TYPE_CHECKING:
    pass

__all__ = [
    "Evaluation",
    "calibration_efficiency",
    "compare_model_sets",
    "evaluate_model_set",
    "standard_windows",
    "trend",
    "window_mask",
]

StrArray = npt.NDArray[np.str_]


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The kinematic-vision residual of every row of a :class:`Correspondences`.

    Attributes
    ----------
    model_set : str
    vision_in_rover : (N, 3) ndarray
        Triangulated points, NaN where the row is not measured in both images or the
        triangulation failed.
    residual_m : (N, 3) ndarray
        Vision minus kinematic point, metres (KVRes eq. 1).
    residual_mm : (N,) ndarray
        Its length, millimetres (NaN where there is no vision point).
    ray_gap_m : (N,) ndarray
    image_residual_left_px, image_residual_right_px : (N, 2) ndarray
        Detected minus projected kinematic point, pixels of the row's resolution.
    """

    model_set: str
    vision_in_rover: FloatArray
    residual_m: FloatArray
    residual_mm: FloatArray
    ray_gap_m: FloatArray
    image_residual_left_px: FloatArray
    image_residual_right_px: FloatArray

    def summary(
        self, rows: npt.ArrayLike | None = None, *, spec_mm: float = DEFAULT_SPEC_MM
    ) -> dict[str, Any]:
        """:func:`kvres_core.geometry.residuals.summarize` of the chosen rows, plus image-plane RMS.

        Adds ``rms_left_px`` and ``rms_right_px``: root mean square length of the image
        residuals of the measured rows (NaN when none).
        """
        pick = slice(None) if rows is None else np.asarray(rows)
        out = summarize(self.residual_mm[pick], spec_mm)
        for side, res in (
            ("left", self.image_residual_left_px),
            ("right", self.image_residual_right_px),
        ):
            sq = np.sum(res[pick] ** 2, axis=-1)
            sq = sq[np.isfinite(sq)]
            out[f"rms_{side}_px"] = float(np.sqrt(np.mean(sq))) if sq.size else float("nan")
        return out


def evaluate_model_set(
    data: Correspondences,
    model_set: ModelSet,
    *,
    refine: bool = False,
) -> Evaluation:
    """Triangulate every row with ``model_set`` and measure its kinematic-vision residual.

    Rows are triangulated with the models of their resolution
    (:meth:`~kvres_core.io.dataset.ModelSet.for_resolution`); ``refine`` refines the midpoints by
    reprojection (:func:`kvres_core.geometry.stereo.triangulate`).
    """
    n = len(data)
    vision = np.full((n, 3), np.nan)
    gap = np.full(n, np.nan)
    res_l = np.full((n, 2), np.nan)
    res_r = np.full((n, 2), np.nan)
    for resolution in RESOLUTIONS:
        rows = np.flatnonzero(data.resolution == resolution)
        if rows.size == 0:
            continue
        left, right = model_set.for_resolution(resolution)
        tri = triangulate(left, right, data.uv_left[rows], data.uv_right[rows], refine=refine)
        points = np.where(tri.ok[:, None], tri.points, np.nan)
        kvr = kinematic_vision_residual(
            vision_in_rover=points,
            kinematic_in_rover=data.points_in_rover[rows],
            uv_left=data.uv_left[rows],
            uv_right=data.uv_right[rows],
            left=left,
            right=right,
            ray_gap_m=np.where(tri.ok, tri.ray_gap_m, np.nan),
        )
        vision[rows] = points
        gap[rows] = kvr.ray_gap_m
        res_l[rows] = kvr.image_residual_left_px
        res_r[rows] = kvr.image_residual_right_px
    residual_m = vision - data.points_in_rover
    return Evaluation(
        model_set=model_set.name,
        vision_in_rover=vision,
        residual_m=residual_m,
        residual_mm=1000.0 * np.linalg.norm(residual_m, axis=-1),
        ray_gap_m=gap,
        image_residual_left_px=res_l,
        image_residual_right_px=res_r,
    )


def calibration_efficiency(
    oracle: Evaluation, fitted: Evaluation, rows: npt.ArrayLike | None = None
) -> float:
    """Mean residual with the oracle (true) models over that with the fitted ones.

    1 means the fitted models are as good as the truth: what is left is detection noise.
    Only rows with a residual under both count. NaN when there are none.
    """
    pick = np.ones(oracle.residual_mm.shape, dtype=bool) if rows is None else np.asarray(rows)
    if pick.dtype != np.bool_:
        mask = np.zeros(oracle.residual_mm.shape, dtype=bool)
        mask[pick] = True
        pick = mask
    both = pick & np.isfinite(oracle.residual_mm) & np.isfinite(fitted.residual_mm)
    if not np.any(both):
        return float("nan")
    return float(np.mean(oracle.residual_mm[both]) / np.mean(fitted.residual_mm[both]))


# --- windows and splits ---------------------------------------------------------------------


def window_mask(
    data: Correspondences,
    *,
    sol_min: int | None = None,
    sol_max: int | None = None,
    data_sets: Sequence[str] | None = None,
    resolution: str | None = None,
    pose_ids: Iterable[str] | None = None,
) -> BoolArray:
    """Rows inside a data window: sols ``sol_min..sol_max`` (inclusive), tags, resolution."""
    if resolution is not None and resolution not in RESOLUTIONS:
        raise ValueError(f"resolution must be 'full', 'half' or None, got {resolution!r}")
    mask = np.ones(len(data), dtype=bool)
    if sol_min is not None:
        mask &= data.sol >= sol_min
    if sol_max is not None:
        mask &= data.sol <= sol_max
    if data_sets is not None:
        mask &= np.isin(data.data_set, list(data_sets))
    if resolution is not None:
        mask &= data.resolution == resolution
    if pose_ids is not None:
        mask &= np.isin(data.pose_id, list(pose_ids))
    return mask


def standard_windows(
    data: Correspondences,
    *,
    training_data_set: str = "training",
    recent_fraction: float = 0.25,
) -> dict[str, BoolArray]:
    """The windows of KVRes section 4, by name, as row masks.

    ``early_half``: half-resolution rows; ``training``: rows tagged ``training_data_set``;
    ``recent``: rows of the latest ``recent_fraction`` of the poses (by sol);
    ``all_full``: full-resolution rows; ``all``: every row. Windows without rows are left out.
    """
    if not 0.0 < recent_fraction <= 1.0:
        raise ValueError(f"recent_fraction must be in (0, 1], got {recent_fraction!r}")
    windows = {
        "early_half": data.resolution == "half",
        "training": data.data_set == training_data_set,
    }
    if len(data):
        sols = pose_sols(data)
        cut = np.quantile(sols, 1.0 - recent_fraction, method="higher")
        windows["recent"] = data.sol >= cut
    windows["all_full"] = data.resolution == "full"
    windows["all"] = np.ones(len(data), dtype=bool)
    return {name: mask for name, mask in windows.items() if np.any(mask)}


def compare_model_sets(
    data: Correspondences,
    model_sets: Mapping[str, ModelSet] | Iterable[ModelSet],
    windows: Mapping[str, npt.ArrayLike] | None = None,
    *,
    spec_mm: float = DEFAULT_SPEC_MM,
    refine: bool = False,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Residual statistics of each model set in each window: ``out[set][window]``.

    Each entry is :meth:`Evaluation.summary` (count, mean, median, std, p95, share over the
    spec, image RMS). ``windows`` defaults to :func:`standard_windows`.
    """
    sets = list(model_sets.values()) if isinstance(model_sets, Mapping) else list(model_sets)
    chosen = standard_windows(data) if windows is None else dict(windows)
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for model_set in sets:
        evaluation = evaluate_model_set(data, model_set, refine=refine)
        out[model_set.name] = {
            name: evaluation.summary(mask, spec_mm=spec_mm) for name, mask in chosen.items()
        }
    return out


def trend(
    data: Correspondences,
    evaluation: Evaluation,
    *,
    sols_per_bin: int = 1,
    spec_mm: float = DEFAULT_SPEC_MM,
) -> list[dict[str, Any]]:
    """The residual against time, for the trend panels: one summary per bin of sols.

    Returns a list, by increasing sol, of ``{"sol_min", "sol_max", **summary}`` for each bin
    of ``sols_per_bin`` sols that holds rows (``summary`` as :meth:`Evaluation.summary`).
    Panels of several model sets evaluated on the same ``data`` line up bin for bin.
    """
    if isinstance(sols_per_bin, bool) or not (isinstance(sols_per_bin, int) and sols_per_bin > 0):
        raise ValueError(f"sols_per_bin must be a positive integer, got {sols_per_bin!r}")
    if evaluation.residual_mm.shape != (len(data),):
        raise ValueError(
            f"evaluation must be of data ({len(data)} rows), got {evaluation.residual_mm.shape}"
        )
    bins = data.sol // sols_per_bin
    out = []
    for b in np.unique(bins).tolist():
        rows = bins == b
        out.append(
            {
                "sol_min": int(b * sols_per_bin),
                "sol_max": int(b * sols_per_bin + sols_per_bin - 1),
                **evaluation.summary(rows, spec_mm=spec_mm),
            }
        )
    return out
