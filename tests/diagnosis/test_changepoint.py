"""Linear fits and the onset profile scan, against direct least squares."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.diagnosis.changepoint import fit_linear, gate, robust_covariance, scan_onsets


def _data(seed: int, *, onset: float, drift: float) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    n = 240
    sol = np.sort(rng.integers(0, 900, n)).astype(float)
    fixed = rng.normal(size=(n, 4, 2))
    gated = rng.normal(size=(n, 4, 1))
    step, ramp = gate(sol, onset, scale=900.0)
    signal = fixed @ [0.3, -0.2] + gated[..., 0] * (0.4 * step + drift * ramp)[:, None]
    r = signal + rng.normal(0.0, 0.1, (n, 4))
    r[5, 1] = np.nan  # a missing number
    return fixed, gated, r, sol


def test_fit_linear_is_least_squares_with_standard_errors() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 3, 2))
    r = x @ [1.0, -2.0] + rng.normal(0.0, 0.5, (50, 3))
    fit = fit_linear(x, r)
    flat_x, flat_r = x.reshape(150, 2), r.reshape(150)
    coef, rss, *_ = np.linalg.lstsq(flat_x, flat_r, rcond=None)
    np.testing.assert_allclose(fit.coef, coef, rtol=1e-10)
    assert fit.rss == pytest.approx(float(rss[0]))
    cov = fit.rss / 148 * np.linalg.inv(flat_x.T @ flat_x)
    np.testing.assert_allclose(fit.stderr, np.sqrt(np.diag(cov)), rtol=1e-10)
    assert fit.n == 150 and fit.rank == 2


@pytest.mark.parametrize(("drift", "onset"), [(False, 300.0), (True, 620.0)])
def test_scan_finds_the_onset_and_agrees_with_direct_fits(drift: bool, onset: float) -> None:
    fixed, gated, r, sol = _data(2, onset=onset, drift=0.9 if drift else 0.0)
    scan = scan_onsets(fixed, gated, r, sol, drift=drift, scale=900.0)
    assert abs(scan.estimate() - onset) <= 10
    lo, hi = scan.interval(0.01)
    assert lo <= onset <= hi + 1
    for k in (0, scan.best, scan.onsets.size - 1):
        step, ramp = gate(sol, float(scan.onsets[k]), scale=900.0)
        cols = [fixed, gated * step[:, None, None]]
        if drift:
            cols.append(gated * ramp[:, None, None])
        direct = fit_linear(np.concatenate(cols, axis=2), r)
        assert scan.rss[k] == pytest.approx(direct.rss, rel=1e-8)


def test_scan_needs_enough_poses_on_each_side() -> None:
    fixed, gated, r, sol = _data(3, onset=300.0, drift=0.0)
    with pytest.raises(ValueError, match="poses on each side"):
        scan_onsets(fixed[:6], gated[:6], r[:6], sol[:6], min_poses=5)


def _spread_of_slopes(scale_of_noise: np.ndarray, seed: int) -> tuple[float, float, float]:
    """Empirical, Gaussian and sandwich standard errors of a slope over 400 noise draws."""
    rng = np.random.default_rng(seed)
    t = np.linspace(-1.0, 1.0, 60)
    x = np.stack([np.ones_like(t), t], axis=-1)[:, None, :].repeat(2, axis=1)  # (60, 2, 2)
    slopes, gaussian, sandwich = [], [], []
    for _ in range(400):
        r = rng.normal(size=(60, 2)) * scale_of_noise[:, None]
        fit = fit_linear(x, r)
        slopes.append(fit.coef[1])
        gaussian.append(fit.stderr[1])
        e = r - x @ fit.coef
        sandwich.append(np.sqrt(robust_covariance(x, e, fit.xtx_inv)[1, 1]))
    return float(np.std(slopes)), float(np.mean(gaussian)), float(np.mean(sandwich))


def test_robust_covariance_follows_noise_that_grows_with_the_leverage() -> None:
    t = np.linspace(-1.0, 1.0, 60)
    spread, gaussian, sandwich = _spread_of_slopes(0.2 + 2.0 * t**2, 5)
    assert gaussian < 0.8 * spread  # the Gaussian formula is too optimistic here
    assert sandwich == pytest.approx(spread, rel=0.15)
    spread, gaussian, sandwich = _spread_of_slopes(np.ones(60), 6)
    assert sandwich == pytest.approx(gaussian, rel=0.1)  # equal noise: both agree
    assert gaussian == pytest.approx(spread, rel=0.15)


def test_robust_covariance_is_nan_without_enough_poses() -> None:
    x = np.ones((1, 2, 1))
    assert np.isnan(robust_covariance(x, np.ones((1, 2)), np.ones((1, 1)))).all()
    with pytest.raises(ValueError, match="xtx_inv"):
        robust_covariance(np.ones((3, 2, 1)), np.ones((3, 2)), np.ones((2, 2)))
