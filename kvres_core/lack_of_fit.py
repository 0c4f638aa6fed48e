"""What the extended model still leaves: a lack-of-fit test against the detector's own noise.

After the diagnosis, the held-out image-plane residual of the extended model should be the
detector's noise and nothing more. This module measures that noise from the data themselves
and tests the held-out residual against it (the report's ``unexplained``, spec v1.1).

The noise. A stereo detection has four numbers; a 3D point explains three of them. The fourth,
the distance of the pair off its epipolar line, no arm or target error can produce: it is the
detection's noise plus what the cameras' relative calibration gets wrong. Each pair's departure
from the epipolar field of its neighbours in time (:func:`kvres_core.epipolar.field_departures`,
through the cameras of the extended model, so that a camera change the diagnosis found is taken
out) leaves the noise: with independent noise of sigma per image coordinate in both images, a
departure d (pixels of the left image) has variance about 2 sigma². Sigma is estimated per
image resolution, robustly (the median absolute departure).

The test. With z = clip(r / sigma, -c, c) for the held-out residual numbers r and
w = clip(d / (sqrt(2) sigma), -c, c) for the departures (the same clipping, so that a few wrong
detections weigh little and the ratio is unbiased under the null), the statistic is

    F = mean(z²) / (mean(w²) (1 + p / n_fit) + systematic_px² / sigma²)

(p parameters fitted on n_fit numbers inflate the held-out residual; the detector's systematic
error of rms ``systematic_px`` is allowed for, as in the selection), referred to an F
distribution with (held-out numbers, departures) degrees of freedom. ``significant`` is
p < alpha. ``strongest_factor`` is the pose factor, image position or time the residual
follows most closely (largest rank correlation of a residual component over every pose),
named only when that correlation is significant after a Bonferroni factor for the factors and
components tried.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy import stats

from kvres_core.causes import Cause, Measurements, World, apply_causes, predict_changed
from kvres_core.epipolar import field_departures, stereo_gaps
from kvres_core.findings import Unexplained
from kvres_core.structure import rank_correlation, residual_structure

__all__ = ["epipolar_noise", "lack_of_fit", "strongest_factor"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_COMPONENTS = ("left_du_px", "left_dv_px", "right_du_px", "right_dv_px")
_GAUSS_MAD = 0.6744897501960817  # median |N(0, 1)|


def _departures(
    world: World, meas: Measurements, changes: Sequence[tuple[Cause, npt.ArrayLike]]
) -> FloatArray:
    """Each pair's epipolar departure (px) through the cameras of the extended model."""
    values = [
        (c, np.broadcast_to(np.asarray(v, dtype=np.float64), (meas.n, c.size)))
        for c, v in changes
        if c.kind.cameras
    ]
    if meas.uv_left is None or meas.uv_right is None:
        raise ValueError("the epipolar noise needs image measurements")
    gap = np.full(meas.n, np.nan)
    design = np.full((meas.n, 6), np.nan)
    scale = np.full(meas.n, np.nan)
    half = np.asarray(meas.half, dtype=bool)
    stacked = np.concatenate([v for _, v in values], axis=1) if values else np.zeros((meas.n, 0))
    keys, group = np.unique(np.c_[half, stacked], axis=0, return_inverse=True)
    group = group.reshape(-1)
    for g in range(keys.shape[0]):
        rows = np.flatnonzero(group == g)
        changed = apply_causes(world, [(c, v[rows[0]]) for c, v in values])
        left, right = changed.cameras(bool(half[rows[0]]))
        gaps = stereo_gaps(left, right, meas.uv_left[rows], meas.uv_right[rows])
        gap[rows], design[rows], scale[rows] = gaps.signed_gap_m, gaps.design, gaps.px_per_m
    out = np.full(meas.n, np.nan)
    for flag in (False, True):  # one field per resolution: the cameras differ
        rows = np.flatnonzero(half == flag)
        if rows.size >= 8:
            out[rows] = field_departures(
                gap[rows], design=design[rows], px_per_m=scale[rows], order=meas.sol[rows]
            )
    return out


def epipolar_noise(
    world: World,
    meas: Measurements,
    changes: Sequence[tuple[Cause, npt.ArrayLike]] = (),
) -> tuple[FloatArray, FloatArray]:
    """The detector's noise per image coordinate (px) of each row, from epipolar departures.

    Returns the departures (N,) and each row's noise sigma (N,): the robust estimate of its
    resolution's rows (NaN where a resolution has fewer than 8 usable pairs).
    """
    dep = _departures(world, meas, changes)
    sigma = np.full(meas.n, np.nan)
    half = np.asarray(meas.half, dtype=bool)
    for flag in (False, True):
        rows = (half == flag) & np.isfinite(dep)
        if np.sum(rows) >= 8:
            sigma[half == flag] = float(np.median(dep[rows])) / _GAUSS_MAD / math.sqrt(2.0)
    return dep, sigma


def strongest_factor(
    world: World,
    meas: Measurements,
    changes: Sequence[tuple[Cause, npt.ArrayLike]] = (),
    *,
    alpha: float = 0.05,
) -> tuple[str | None, float]:
    """The factor the residual of the extended model follows most, and its rank correlation.

    The name is None when no correlation is significant at ``alpha`` after a Bonferroni
    factor for the factors and components tried (the correlation is still returned).
    """
    structure = residual_structure(world, meas, changes=changes)
    best, rho_best, tried = None, 0.0, 0
    for name, values in structure.factors.items():
        if not np.any(np.isfinite(values)) or np.nanstd(values) == 0.0:
            continue
        for comp in _COMPONENTS:
            rho = rank_correlation(values, structure.residuals[comp])
            tried += 1
            if math.isfinite(rho) and abs(rho) > abs(rho_best):
                best, rho_best = name, rho
    n = int(np.sum(np.all(np.isfinite(meas.observed()), axis=1)))
    if best is None or n < 4:
        return None, math.nan
    t = abs(rho_best) * math.sqrt((n - 2) / max(1.0 - rho_best**2, 1e-12))
    p = 2.0 * float(stats.t.sf(t, n - 2)) * tried
    return (best if p < alpha else None), float(rho_best)


def _rms_length(r: FloatArray) -> float:
    sq = np.sum(r.reshape(r.shape[0], -1, 2) ** 2, axis=-1)
    return float(np.sqrt(np.nanmean(sq))) if np.any(np.isfinite(sq)) else math.nan


def lack_of_fit(
    world: World,
    meas: Measurements,
    train: npt.ArrayLike,
    *,
    changes: Sequence[tuple[Cause, npt.ArrayLike]] = (),
    n_params: int = 0,
    systematic_px: float = 0.01,
    alpha: float = 0.05,
    clip: float = 4.0,
) -> Unexplained:
    """The ``unexplained`` verdict on the extended model (module docs).

    Parameters
    ----------
    world : World
        The nominal world.
    meas : Measurements
        Image measurements.
    train : (N,) array_like of bool
        The rows the model was fitted on; the others are judged.
    changes : sequence of (Cause, (N, k) array_like)
        The extended model: each finding's value at every row.
    n_params : int
        Parameters the extended model fitted.
    systematic_px : float
        Allowed systematic error of the detector, rms per image coordinate.
    alpha : float
        Level of the test.
    clip : float
        Where the standardised numbers are clipped (in noise sigmas).
    """
    mask = np.asarray(train, dtype=bool)
    residual = meas.observed() - predict_changed(world, meas, changes)
    dep, sigma = epipolar_noise(world, meas, changes)
    test = ~mask & np.isfinite(sigma) & (sigma > 0)
    r = residual[test] / sigma[test][:, None]
    z = np.clip(r[np.isfinite(r)], -clip, clip)
    ok_dep = np.isfinite(dep) & np.isfinite(sigma) & (sigma > 0)
    w = np.clip(dep[ok_dep] / (math.sqrt(2.0) * sigma[ok_dep]), -clip, clip)
    test_rms = _rms_length(residual[~mask])
    noise_rms = math.sqrt(2.0) * float(np.nanmedian(sigma)) if np.any(ok_dep) else math.nan
    factor, rho = strongest_factor(world, meas, changes, alpha=alpha)
    how = "epipolar departures from the field of neighbouring poses, per resolution"
    if z.size < 4 or w.size < 8:
        return Unexplained(False, math.nan, test_rms, noise_rms, factor, rho, how)
    n_fit = max(int(np.sum(np.isfinite(residual[mask]))), 1)
    sys2 = float(np.mean((systematic_px / sigma[ok_dep]) ** 2))
    expected = float(np.mean(w**2)) * (1.0 + n_params / n_fit) + sys2
    f_stat = float(np.mean(z**2)) / expected
    p_value = float(stats.f.sf(f_stat, z.size, w.size))
    return Unexplained(bool(p_value < alpha), p_value, test_rms, noise_rms, factor, rho, how)
