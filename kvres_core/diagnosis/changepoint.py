"""Linear least squares with a time-gated block, and the profile scan over its onset.

The residual r of N poses, D numbers each, is modelled as

    r_n = X_n b + 1[sol_n >= s] (G_n c + t_n(s) G_n d) + noise,   t_n(s) = (sol_n - s) / scale

with X (N, D, p) columns that are always present (causes already in the model), G (N, D, k)
the columns of a cause that starts at the onset sol s (a step; with ``drift`` also growing
linearly after it). For every candidate onset the residual sum of squares RSS(s) is the
profile of the Gaussian likelihood, -2 log L(s) = RSS(s) / sigma² + const; the best onset is
its minimum and the onsets whose RSS lies within ``chi2 * sigma²`` of it form the likelihood-
ratio interval (Hinkley 1970; chi2 = 3.84 for 95 %).

The scan costs one small solve per candidate onset: the Gram matrix of the augmented design
[X, G, t G, r] is the sum of per-pose Gram matrices, and every entry involving a gated column
is a suffix sum over the poses sorted by sol; the drift columns' dependence on s is a linear
change of columns (t G = (sol / scale) G - (s / scale) G).

>>> import numpy as np
>>> sol = np.arange(100.0)
>>> g = np.ones((100, 1, 1))
>>> r = np.where(sol >= 40, 1.0, 0.0)[:, None] + 0.01 * np.sin(sol)[:, None]
>>> scan = scan_onsets(np.zeros((100, 1, 0)), g, r, sol)
>>> float(scan.onset)
40.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray

__all__ = ["LinearFit", "OnsetScan", "fit_linear", "gate", "robust_covariance", "scan_onsets"]


@dataclass(frozen=True, eq=False)
class LinearFit:
    """Least-squares fit of ``residual ≈ design · coef`` over the valid rows.

    Attributes
    ----------
    coef : (p,) ndarray
    rss : float
        Residual sum of squares.
    n : int
        Number of valid rows (observations).
    rank : int
        Rank of the design.
    xtx_inv : (p, p) ndarray
        Pseudo-inverse of XᵀX: the coefficients' covariance is sigma² · xtx_inv.
    """

    coef: FloatArray
    rss: float
    n: int
    rank: int
    xtx_inv: FloatArray

    @property
    def sigma2(self) -> float:
        """Unbiased noise variance RSS / (n - rank) (NaN without degrees of freedom)."""
        dof = self.n - self.rank
        return self.rss / dof if dof > 0 else float("nan")

    @property
    def stderr(self) -> FloatArray:
        return np.asarray(np.sqrt(np.maximum(np.diag(self.xtx_inv), 0.0) * self.sigma2))


def _flat(design: FloatArray, residual: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rows (N*D, p) and (N*D,) with the invalid (NaN) rows dropped."""
    p = design.shape[-1]
    x = design.reshape(design.shape[0] * design.shape[1], p)
    r = residual.reshape(-1)
    ok = np.isfinite(r) & np.all(np.isfinite(x), axis=1)
    return x[ok], r[ok]


def fit_linear(
    design: npt.ArrayLike, residual: npt.ArrayLike, *, rcond: float = 1e-10
) -> LinearFit:
    """Least squares ``residual ≈ design · coef`` with NaN rows ignored.

    Parameters
    ----------
    design : (N, D, p) array_like
    residual : (N, D) array_like
        NaN marks a missing number (that row of every column is ignored).
    rcond : float
        Relative cut-off of small singular values (rank-deficient designs get the minimum-norm
        solution; their ``rank`` says so).
    """
    x_all = as_float_array(design, ("N", "N", "N"), name="design", finite=False)
    r_all = as_float_array(residual, x_all.shape[:2], name="residual", finite=False)
    x, r = _flat(x_all, r_all)
    p = x.shape[1]
    if p == 0:
        return LinearFit(np.zeros(0), float(r @ r), int(r.size), 0, np.zeros((0, 0)))
    scale = np.sqrt(np.sum(x * x, axis=0))
    scale[scale == 0.0] = 1.0
    u, s, vt = np.linalg.svd(x / scale, full_matrices=False)
    keep = s > rcond * (s[0] if s.size else 0.0)
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    coef_scaled = vt.T @ (s_inv * (u.T @ r))
    coef = coef_scaled / scale
    fitted = x @ coef
    rss = float(np.sum((r - fitted) ** 2))
    cov_scaled = (vt.T * s_inv**2) @ vt
    xtx_inv = cov_scaled / np.outer(scale, scale)
    return LinearFit(coef, rss, int(r.size), int(np.sum(keep)), xtx_inv)


def robust_covariance(
    design: npt.ArrayLike, residual: npt.ArrayLike, xtx_inv: npt.ArrayLike
) -> FloatArray:
    """Covariance of least-squares coefficients robust to unequal, within-pose correlated noise.

    The cluster sandwich (Liang & Zeger 1986) with each pose's D numbers as one cluster:

        cov = A (sum_n X_nᵀ e_n e_nᵀ X_n) A · G / (G - 1) · (n - 1) / (n - p)

    with A = (XᵀX)⁻¹ (``xtx_inv``), e_n the residual of pose n at the fitted coefficients,
    G the number of poses, n the number of valid numbers and p the number of columns. NaN
    entries count as zero (missing numbers).

    Parameters
    ----------
    design : (N, D, p) array_like
    residual : (N, D) array_like
        Residual after the fit.
    xtx_inv : (p, p) array_like
    """
    x = as_float_array(design, ("N", "N", "N"), name="design", finite=False)
    r = as_float_array(residual, x.shape[:2], name="residual", finite=False)
    a = as_float_array(xtx_inv, (x.shape[2], x.shape[2]), name="xtx_inv")
    valid = np.isfinite(r) & np.all(np.isfinite(x), axis=2)
    xv = np.where(valid[..., None], x, 0.0)
    g = np.einsum("ndp,nd->np", xv, np.where(valid, r, 0.0))
    poses = int(np.sum(np.any(valid, axis=1)))
    n, p = int(np.sum(valid)), x.shape[2]
    if poses < 2 or n <= p:
        return np.full((p, p), np.nan)
    factor = poses / (poses - 1) * (n - 1) / (n - p)
    return np.asarray(a @ (g.T @ g) @ a * factor)


def gate(
    sol: npt.ArrayLike, onset: float | None, *, scale: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """Step 1[sol >= onset] and ramp (sol - onset)/scale · step, each (N,).

    With ``onset`` None the step is 1 everywhere and the ramp is sol / scale.
    """
    s = as_float_array(sol, ("N",), name="sol")
    if onset is None:
        return np.ones_like(s), s / scale
    step = (s >= onset).astype(np.float64)
    return step, step * (s - onset) / scale


@dataclass(frozen=True, eq=False)
class OnsetScan:
    """The profile of the residual sum of squares over candidate onsets.

    Attributes
    ----------
    onsets : (K,) ndarray
        Candidate onset sols: the first sol with data at which the gated effect is present.
    previous : (K,) ndarray
        For each, the last sol with data before it (the onset lies in (previous, onset]).
    rss : (K,) ndarray
    best : int
        Index of the minimum.
    """

    onsets: FloatArray
    previous: FloatArray
    rss: FloatArray
    best: int

    @property
    def onset(self) -> float:
        """The first sol with data at which the best-fitting effect is present."""
        return float(self.onsets[self.best])

    @property
    def rss_min(self) -> float:
        return float(self.rss[self.best])

    def estimate(self) -> int:
        """Whole-sol onset estimate: the middle of (previous, onset]."""
        lo = self.previous[self.best] + 1.0
        return int(np.ceil(0.5 * (lo + self.onsets[self.best]) - 1e-9))

    def interval(self, sigma2: float, *, chi2: float = 3.84) -> tuple[int, int]:
        """The onsets whose RSS is within ``chi2 · sigma2`` of the minimum, as (first, last).

        ``first`` is one sol after the data sol preceding the earliest such onset.
        """
        within = self.rss <= self.rss_min + chi2 * max(sigma2, 0.0)
        idx = np.flatnonzero(within)
        return int(self.previous[idx[0]] + 1.0), int(self.onsets[idx[-1]])


def scan_onsets(
    fixed: npt.ArrayLike,
    gated: npt.ArrayLike,
    residual: npt.ArrayLike,
    sol: npt.ArrayLike,
    *,
    drift: bool = False,
    scale: float = 1.0,
    min_poses: int = 5,
    rcond: float = 1e-10,
) -> OnsetScan:
    """RSS of the model (module docs) at every candidate onset sol.

    Parameters
    ----------
    fixed : (N, D, p) array_like
        Always-present columns.
    gated : (N, D, k) array_like
        Columns of the effect that starts at the onset.
    residual : (N, D) array_like
        NaN where missing.
    sol : (N,) array_like
    drift : bool
        Also fit a linear growth after the onset (k more columns).
    scale : float
        Sol unit of the ramp (keeps the columns of like size).
    min_poses : int
        Onsets leave at least this many poses on each side.

    Returns
    -------
    OnsetScan

    Raises
    ------
    ValueError
        When the poses span too few sols for any onset with ``min_poses`` on each side.
    """
    x = as_float_array(fixed, ("N", "N", "N"), name="fixed", finite=False)
    n, d, p = x.shape
    g = as_float_array(gated, (n, d, "N"), name="gated", finite=False)
    r = as_float_array(residual, (n, d), name="residual", finite=False)
    s = as_float_array(sol, (n,), name="sol")
    k = g.shape[2]
    bad = ~np.isfinite(r) | np.any(~np.isfinite(x), axis=2) | np.any(~np.isfinite(g), axis=2)
    blocks = [x, g] + ([g * (s / scale)[:, None, None]] if drift else []) + [r[:, :, None]]
    aug = np.concatenate(blocks, axis=2)
    aug[bad] = 0.0
    order = np.argsort(s, kind="stable")
    s_sorted = s[order]
    # column scaling for conditioning; undone implicitly (RSS is invariant to it)
    col = np.sqrt(np.sum(aug**2, axis=(0, 1)))
    col[col == 0.0] = 1.0
    aug = aug[order] / col
    gram = np.einsum("ndi,ndj->nij", aug, aug)
    prefix = np.concatenate([np.zeros((1, *gram.shape[1:])), np.cumsum(gram, axis=0)])
    total = prefix[-1]
    unique = np.unique(s_sorted)
    starts = np.searchsorted(s_sorted, unique, side="left")
    ok = (starts >= min_poses) & (n - starts >= min_poses)
    if not np.any(ok):
        raise ValueError(
            f"sol must span enough sols for an onset with {min_poses} poses on each side, "
            f"got {unique.size} distinct sols over {n} poses"
        )
    idx = np.flatnonzero(ok)
    onsets, previous, b = unique[idx], unique[idx - 1], starts[idx]
    m = aug.shape[2]
    gated_cols = np.zeros(m, dtype=bool)
    gated_cols[p : m - 1] = True
    involves = gated_cols[:, None] | gated_cols[None, :]
    grams = np.where(involves, total - prefix[b], total)  # (K, m, m)
    if drift:
        # t G = (sol/scale) G - (onset/scale) G, in the scaled columns
        lin = np.broadcast_to(np.eye(m), (idx.size, m, m)).copy()
        for j in range(k):
            gi, di = p + j, p + k + j
            lin[:, gi, di] = -(onsets / scale) * col[gi] / col[di]
        grams = np.einsum("kai,kab,kbj->kij", lin, grams, lin)
    h, v = grams[:, :-1, :-1], grams[:, :-1, -1]
    coef = np.einsum("kij,kj->ki", np.linalg.pinv(h, rcond=rcond, hermitian=True), v)
    rss = grams[:, -1, -1] - np.einsum("ki,ki->k", coef, v)
    rss = np.maximum(rss, 0.0) * col[-1] ** 2
    return OnsetScan(onsets, previous, rss, int(np.argmin(rss)))
