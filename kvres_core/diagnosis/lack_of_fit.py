"""What the extended model still leaves: a lack-of-fit test against the detector's own noise.

After the diagnosis, the held-out image-plane residual of the extended model should be the
detector's noise and nothing more. This module measures that noise from the data themselves
and tests the held-out residual against it (the report's ``unexplained``, spec v1.1).

The noise. A stereo detection has four numbers; a 3D point explains three of them. The fourth,
the distance of the pair off its epipolar line, no arm or target error can produce: it is the
detection's noise plus what the cameras' relative calibration gets wrong. The departures from
one epipolar field per image resolution (the six-parameter relative motion of the cameras of
:mod:`kvres_core.geometry.epipolar`, fitted robustly, through the cameras of the extended model, so
that a camera change the diagnosis found is taken out) are put in time order; with independent
noise of sigma per image coordinate in both images, the difference of two successive
departures (pixels of the left image) has variance about 4 sigma², and sigma is taken from
their mean square, clipped at ``clip`` robust sigmas (a camera that moves now and then spoils
few differences).

What the departures cannot see. An error shared by the two images of a pair (the same shift
of the detected centre in both: the views differ by a few degrees, so foreshortening, blur,
a shadow on the plate or low contrast bias both alike) cancels in the departure, yet it is
in every held-out residual. With a share rho of the error variance common to the two images,
the departures measure (1 - rho) of it; ``noise_ratio`` = 1 / (1 - rho) scales their
variance back. Which part of the error is shared cannot be told from one pair (a shared
shift is what a moved 3D point makes), so the ratio is a property of the detector, measured
where the truth is known: the rendered missions' held-out residual of the true model against
the departures (README, :data:`NOISE_RATIO`), as ``systematic_px`` is.

The test. With z = clip(r / sigma, -c, c) for the held-out residual numbers r of the extended
model, the statistic is

    F = mean(z²) / (E[clip(Z, -c, c)²] (1 + p / n_fit) + systematic_px² / sigma²)

(Z a unit normal; p parameters fitted on n_fit numbers inflate the held-out residual; the
detector's systematic error of rms ``systematic_px`` is allowed for, as in the selection),
referred to an F distribution with (the held-out mean square's degrees of freedom, the
noise's effective ones). The first are Satterthwaite's from the poses' sums of clipped squares
(k = 2 mean² / variance per pose): a pose's four numbers share errors and the detector's
errors have heavy tails (a shadowed plate), so they count for fewer than four. Beside it, a
runs test of the departures in time order asks whether the cameras' relative calibration
moves in a way the model does not say (a camera that jumps back and forth); ``p_value`` is
twice the smaller of the two (Bonferroni) and ``significant`` is p < alpha.
``strongest_factor`` is the pose factor, image position or time the residual follows most
closely (largest rank correlation of a residual component over every pose), named only when
that correlation is significant after a Bonferroni factor for the factors and
components tried.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import stats
from scipy.optimize import least_squares

from kvres_core._types import FloatArray
from kvres_core.diagnosis.causes import Cause, Measurements, World, apply_causes, predict_changed
from kvres_core.diagnosis.findings import Unexplained
from kvres_core.diagnosis.structure import rank_correlation, residual_structure
from kvres_core.geometry.epipolar import DEFAULT_NOISE_PX, stereo_gaps

__all__ = [
    "NOISE_RATIO",
    "EpipolarNoise",
    "epipolar_noise",
    "lack_of_fit",
    "runs_test",
    "strongest_factor",
]


_COMPONENTS = ("left_du_px", "left_dv_px", "right_du_px", "right_dv_px")
_GAUSS_MAD = 0.6744897501960817  # median |N(0, 1)|
_DIFFERENCE_EFFICIENCY = 2.0 / 3.0  # successive differences share their terms
#: The rendered detector's error variance per image coordinate over what the epipolar
#: departures see (module docs), measured on rendered null missions (README).
NOISE_RATIO = 1.6


def _clipped_mean_square(clip: float) -> float:
    """E[clip(Z, -c, c)²] for a unit normal Z."""
    return float(stats.chi2.cdf(clip**2, 3) + clip**2 * 2.0 * stats.norm.sf(clip))


def _difference_sigma(diff: FloatArray, clip: float) -> float:
    """Noise per image coordinate from successive departure differences (each of variance
    4 sigma²): their mean square, clipped at ``clip`` robust sigmas (a jump spoils one)."""
    robust = float(np.median(np.abs(diff))) / _GAUSS_MAD
    if robust <= 0.0:
        return 0.0
    z = np.clip(diff / robust, -clip, clip)
    return robust * math.sqrt(float(np.mean(z**2)) / _clipped_mean_square(clip)) / 2.0


def _departures(
    world: World, meas: Measurements, changes: Sequence[tuple[Cause, npt.ArrayLike]]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each pair's signed gap, field design and image scale (:class:`~kvres_core.geometry.epipolar.
    StereoGaps`) through the cameras of the extended model."""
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
    return gap, design, scale


@dataclass(frozen=True, eq=False)
class EpipolarNoise:
    """The detector's noise measured by the epipolar departures (module docs).

    Attributes
    ----------
    departure_px : (N,) ndarray
        Signed departure of each pair from the robust field of its resolution (NaN where not
        measured).
    sigma_px : (N,) ndarray
        Noise per image coordinate of each row's resolution (NaN where not measured).
    dof : int
        Effective degrees of freedom of the noise estimate.
    p_value : float
        Runs test of the departures in time order: too few runs above and below their median
        say the cameras' relative calibration moves in a way the model does not say (NaN with
        too few pairs).
    """

    departure_px: FloatArray
    sigma_px: FloatArray
    dof: int
    p_value: float


def runs_test(values: npt.ArrayLike) -> float:
    """One-sided Wald-Wolfowitz runs test: p-value of so few runs above and below the median
    (values in time order; serial structure gives long runs). Normal approximation."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    above = v > np.median(v) if v.size else np.zeros(0, dtype=bool)
    n1, n2 = int(np.sum(above)), int(np.sum(~above))
    n = n1 + n2
    if n1 < 2 or n2 < 2:
        return math.nan
    runs = 1 + int(np.sum(above[1:] != above[:-1]))
    mean = 2.0 * n1 * n2 / n + 1.0
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n * n * (n - 1.0))
    return float(stats.norm.cdf((runs - mean) / math.sqrt(var)))


def _robust_field(a: FloatArray, b: FloatArray) -> FloatArray:
    """Field parameters minimising the soft-L1 loss of a @ p - b (px)."""
    start, *_ = np.linalg.lstsq(a, b, rcond=None)

    def residuals(p: FloatArray) -> FloatArray:
        return np.asarray(a @ p - b, dtype=np.float64)

    def jacobian(p: FloatArray) -> FloatArray:
        return a

    fit = least_squares(residuals, start, jac=jacobian, loss="soft_l1", f_scale=DEFAULT_NOISE_PX)
    return np.asarray(fit.x, dtype=np.float64)


def epipolar_noise(
    world: World,
    meas: Measurements,
    changes: Sequence[tuple[Cause, npt.ArrayLike]] = (),
    *,
    clip: float = 4.0,
) -> EpipolarNoise:
    """The detector's noise per image coordinate (px), from the epipolar departures.

    Per image resolution: the departures from one robust field (scipy ``least_squares``,
    ``soft_l1``) in time order; sigma from the clipped mean square of successive differences
    (a camera that moves now and then spoils few of them), over 4 (the difference of two
    departures, each of two images' noise).
    """
    gap, design, scale = _departures(world, meas, changes)
    half = np.asarray(meas.half, dtype=bool)
    dep = np.full(meas.n, np.nan)
    sigma = np.full(meas.n, np.nan)
    ok = np.isfinite(gap) & np.all(np.isfinite(design), axis=1) & np.isfinite(scale)
    dof = 0
    p_values = []
    for flag in (False, True):  # one field per resolution: the cameras differ
        rows = np.flatnonzero((half == flag) & ok)
        if rows.size < 12:
            continue
        rows = rows[np.argsort(meas.sol[rows], kind="stable")]
        a, b = design[rows] * scale[rows, None], gap[rows] * scale[rows]
        resid = (b - a @ _robust_field(a, b)) * math.sqrt(rows.size / (rows.size - 6))
        dep[rows] = resid
        sigma[rows] = _difference_sigma(np.diff(resid), clip)
        dof += int(_DIFFERENCE_EFFICIENCY * (rows.size - 7))
        p_values.append(runs_test(resid))
    finite = [p for p in p_values if math.isfinite(p)]
    p_value = min(1.0, len(finite) * min(finite)) if finite else math.nan
    return EpipolarNoise(dep, sigma, dof, p_value)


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


def _numerator_dof(r: FloatArray, clip: float) -> float:
    """Degrees of freedom of the held-out mean square: Satterthwaite's, from the spread of the
    poses' sums of clipped squares (a pose's four numbers share errors, and heavy tails widen
    the spread), at most the count of numbers.

    A sum distributed as a chi² with k degrees of freedom times a has mean a k and variance
    2 a² k, so k = 2 mean² / variance; n poses give n k.
    """
    z2 = np.where(np.isfinite(r), np.clip(r, -clip, clip) ** 2, np.nan)
    counted = np.sum(np.isfinite(z2), axis=1) > 0
    per_pose = np.nansum(z2[counted], axis=1)
    numbers = int(np.sum(np.isfinite(z2)))
    if per_pose.size < 2 or float(np.var(per_pose, ddof=1)) <= 0.0:
        return float(numbers)
    k = 2.0 * float(np.mean(per_pose)) ** 2 / float(np.var(per_pose, ddof=1))
    return float(min(numbers, per_pose.size * k))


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
    noise_ratio: float = NOISE_RATIO,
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
    noise_ratio : float
        The detector's error variance per image coordinate over the part of it the epipolar
        departures see (module docs): 1 for errors independent between the two images;
        :data:`NOISE_RATIO` for the rendered detector.
    """
    if not noise_ratio >= 1.0:
        raise ValueError(f"noise_ratio must be >= 1, got {noise_ratio!r}")
    mask = np.asarray(train, dtype=bool)
    residual = meas.observed() - predict_changed(world, meas, changes)
    noise = epipolar_noise(world, meas, changes, clip=clip)
    sigma = noise.sigma_px * math.sqrt(noise_ratio)
    test = ~mask & np.isfinite(sigma) & (sigma > 0)
    r = residual[test] / sigma[test][:, None]
    z = np.clip(r[np.isfinite(r)], -clip, clip)
    test_rms = _rms_length(residual[~mask])
    measured = np.isfinite(sigma)
    noise_rms = math.sqrt(2.0) * float(np.median(sigma[measured])) if np.any(measured) else math.nan
    factor, rho = strongest_factor(world, meas, changes, alpha=alpha)
    how = (
        "epipolar departures (one robust field per resolution, extended cameras): clipped "
        "mean square of successive differences in time, variance times the detector's noise "
        f"ratio {noise_ratio:g} (errors shared by the two images); runs test for cameras moving"
    )
    if z.size < 4 or noise.dof < 8:
        return Unexplained(False, math.nan, test_rms, noise_rms, factor, rho, how)
    n_fit = max(int(np.sum(np.isfinite(residual[mask]))), 1)
    sys2 = float(np.mean((systematic_px / sigma[test]) ** 2))
    # E[clip(Z)²] for a unit normal Z: the clipped numbers' mean square under the null
    expected = _clipped_mean_square(clip) * (1.0 + n_params / n_fit) + sys2
    f_stat = float(np.mean(z**2)) / expected
    p_fit = float(stats.f.sf(f_stat, _numerator_dof(r, clip), noise.dof))
    # the residual beyond the noise, or the cameras' relative calibration moving in time
    p_cameras = noise.p_value if math.isfinite(noise.p_value) else 1.0
    p_value = min(1.0, 2.0 * min(p_fit, p_cameras))
    return Unexplained(bool(p_value < alpha), p_value, test_rms, noise_rms, factor, rho, how)
