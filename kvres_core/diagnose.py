"""Diagnose: what the model gets wrong, its cause, the extended model and the gain.

Given measurements of a target (image positions in both cameras, or 3D points) and the
nominal world (arm, cameras, targets), :func:`diagnose` finds which causes of the spec's
vocabulary (:mod:`kvres_core.causes`) explain the residuals, each as a constant change, a
step at an onset sol, a linear drift, or a step followed by a drift:

    value(sol) = theta                                    constant
    value(sol) = 1[sol >= s] theta                        step at onset s
    value(sol) = theta + rho sol                          drift
    value(sol) = 1[sol >= s] (theta + rho (sol - s))      step, then drift

The prediction of a measurement under a cause is linearised about the nominal world,
y ≈ f(nominal) + J value (J from :func:`~kvres_core.causes.cause_jacobian`), so every fit
is linear least squares on the residual r = y - f(nominal) of the training rows, and the
onset is a profile-likelihood scan (:mod:`kvres_core.changepoint`).

Forward selection. With the causes found so far in the model, every remaining cause is fitted
in every form; a form's criterion is BIC = n log(RSS/n) + p log n, plus 2 log K for an onset
chosen among K candidates (the price of scanning). The best candidate is accepted only when
(1) its criterion beats the current model's, (2) the F-test of its added columns,
F = ((RSS0 - RSS1)/q) / (RSS1/(n - p)), has p-value below alpha / M, M the number of
(candidate, form, onset) tests of the round (Bonferroni), and (3) it lowers the squared
image-plane (or 3D) residual of the held-out rows with the coefficients of the training fit.
So with no effect nothing is reported, at a false-discovery rate below alpha. A cause's form is
the best by criterion among the admissible ones: a drift is admissible only when it beats the
constant, a step followed by a drift only when it beats the step, by the same F-test at the
same level alpha / M (a richer form is a hypothesis like a new cause).

Systematic allowance. Both F-tests are made on the decrease net of what a systematic error of
the measurements could fake: an error e of rms ``systematic_px`` per number (n numbers fitted,
||e||² <= n systematic_px²) moves the projection onto the added columns by at most ||e||
(Cauchy-Schwarz), so with noise w the decrease obeys sqrt(RSS0 - RSS1) <= ||P w|| + ||e||.
The statistic is F on (sqrt(RSS0 - RSS1) - sqrt(n) systematic_px)² (zero if negative): with no
effect it passes no more often than alpha / M, whatever a systematic error of that size is.
Without it the rendered detector's centre bias (about 0.01 px rms; sqrt(n) systematic_px is
0.13 px for 170 numbers, about what the F threshold allows noise of 0.03 px) passed for a
camera translation in a mission with no effect; with forms chosen by the criterion alone, it
passed for a drift after a joint's step.

Confounding. Candidates whose best fit is within ``confound_bic`` of the chosen one, or that
remove at least ``confound_fraction`` of the residual it removes, are reported with it in
``confounded_with``: the data cannot tell them apart (a joint-1 offset and a base rotation
about z, a head translation and a base translation). They stay candidates of the later rounds:
with the finding in the model, what is left of one of them may be a second cause (a joint-2
offset and a pan of one camera look alike, and both may have happened).

Measure. The held-out kinematic-vision residual (3D, mm: vision minus kinematic, rover frame)
with the nominal model and with the model extended by the findings, strongest first (each
the one that, added to the stronger ones, gives the best criterion) and cumulatively;
``gain = 1 - after / nominal`` (spec: batch report). The held-out rows are by default spread
evenly over the sols (:func:`~kvres_core.findings.split_train_test`), so that a change late in
the mission is both fitted and checked.

Estimates follow the spec's sign convention: what happened to the world relative to the
nominal model (the true joint angle is the commanded one plus ``offset_rad``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from kvres_core.arm import ArmModel
from kvres_core.camera import CameraModel
from kvres_core.causes import (
    Cause,
    Measurements,
    World,
    candidate_causes,
    cause_jacobians,
    predict,
    predict_changed,
    residual_3d,
    world_from_models,
)
from kvres_core.changepoint import LinearFit, fit_linear, gate, robust_covariance, scan_onsets
from kvres_core.dataset import ModelSet
from kvres_core.fiducials import Fiducial
from kvres_core.findings import (
    _DRIFTING,
    _SCANNED,
    FORMS,
    Diagnosis,
    Finding,
    Term,
    held_out_summary,
    split_train_test,
)

__all__ = [
    "FORMS",
    "Diagnosis",
    "Finding",
    "Term",
    "diagnose",
    "held_out_summary",
    "split_train_test",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


# --- fitting ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Option:
    """One candidate (cause, form, onset) fitted with the current terms."""

    term: Term
    fit: LinearFit
    criterion: float
    extra: int  # added linear parameters
    tests: int  # hypotheses tried to pick it (onsets scanned)
    scan_rss: FloatArray | None = None
    scan: Any = None


@dataclass
class _Problem:
    """Residuals, Jacobians and the split, shared by the selection steps."""

    residual: FloatArray  # (N, D)
    sol: FloatArray
    train: BoolArray
    jac: dict[Cause, FloatArray]  # scaled: parameter unit = cause step
    scale: float
    min_poses: int
    forms: tuple[str, ...]
    systematic_rss: float = 0.0  # n · systematic_px²: what a systematic error could fake

    def design(self, terms: Sequence[Term], rows: BoolArray) -> FloatArray:
        n_rows = int(np.sum(rows))
        d = self.residual.shape[1]
        cols = [t.columns(self.jac[t.cause][rows], self.sol[rows], self.scale) for t in terms]
        return np.concatenate(cols, axis=2) if cols else np.zeros((n_rows, d, 0))

    def n_obs(self) -> int:
        return int(np.sum(np.isfinite(self.residual[self.train])))

    def criterion(self, rss: float, params: int, tests: int) -> float:
        n = self.n_obs()
        penalty = params * math.log(n) + (2.0 * math.log(tests) if tests > 1 else 0.0)
        return n * math.log(max(rss, 1e-300) / n) + penalty

    def fit(self, terms: Sequence[Term]) -> LinearFit:
        return fit_linear(self.design(terms, self.train), self.residual[self.train])

    def test_rss(self, terms: Sequence[Term], fit: LinearFit) -> float:
        test = ~self.train
        pred = self.design(terms, test) @ fit.coef
        r = self.residual[test] - pred
        return float(np.nansum(r**2))


def _params(terms: Sequence[Term], prob: _Problem) -> int:
    return sum(
        t.cause.size * (2 if t.form in _DRIFTING else 1) + (1 if t.form in _SCANNED else 0)
        for t in terms
    )


def _options(prob: _Problem, terms: Sequence[Term], cause: Cause) -> list[_Option]:
    tr = prob.train
    fixed = prob.design(terms, tr)
    jac = prob.jac[cause][tr]
    r, sol = prob.residual[tr], prob.sol[tr]
    base = _params(terms, prob)
    out: list[_Option] = []
    k = cause.size
    for form in prob.forms:
        extra = k * (2 if form in _DRIFTING else 1)
        if form in _SCANNED:
            try:
                scan = scan_onsets(
                    fixed,
                    jac,
                    r,
                    sol,
                    drift=form == "step_drift",
                    scale=prob.scale,
                    min_poses=prob.min_poses,
                )
            except ValueError:
                continue
            term = Term(cause, form, scan.onset)
            fit = prob.fit([*terms, term])
            tests = int(scan.onsets.size)
            crit = prob.criterion(fit.rss, base + extra + 1, tests)
            out.append(_Option(term, fit, crit, extra, tests, scan.rss, scan))
        else:
            term = Term(cause, form)
            fit = prob.fit([*terms, term])
            out.append(_Option(term, fit, prob.criterion(fit.rss, base + extra, 1), extra, 1))
    return out


def _p_value(
    rss0: float, rss1: float, q: int, n: int, p: int, *, systematic_rss: float = 0.0
) -> float:
    """F-test p-value of the decrease rss0 - rss1 by q added columns (p in all, n numbers),
    net of what a systematic error of sum of squares ``systematic_rss`` could make (module docs).
    """
    dof = n - p
    decrease = max(rss0 - rss1, 0.0)
    net = max(math.sqrt(decrease) - math.sqrt(max(systematic_rss, 0.0)), 0.0) ** 2
    if dof <= 0 or rss1 <= 0.0:
        return 0.0 if net > 0.0 else 1.0
    f_stat = net / q / (rss1 / dof)
    return float(stats.f.sf(f_stat, q, dof))


#: the simpler form each richer one must beat significantly (the richer one nests it)
_SIMPLER = {"drift": "constant", "step_drift": "step"}


def _choose_form(prob: _Problem, options: Sequence[_Option], level: float) -> _Option:
    """The best option by criterion among those whose form adds to its simpler one (drift to
    the constant, step+drift to the step) more than noise and a systematic error could:
    p-value of the added columns (:func:`_p_value`, net of the systematic allowance) below
    ``level``. Each scanned form is at its own best onset, so the decrease compared is at most
    the nested one at the richer form's onset (the test is conservative).
    """
    by_form = {o.term.form: o for o in options}
    n = prob.n_obs()

    def admissible(o: _Option) -> bool:
        simpler = by_form.get(_SIMPLER.get(o.term.form, ""))
        if simpler is None:
            return True
        p_value = _p_value(
            simpler.fit.rss,
            o.fit.rss,
            o.extra - simpler.extra,
            n,
            o.fit.rank,
            systematic_rss=prob.systematic_rss,
        )
        return p_value < level

    # the simplest form present has no simpler one, so something is always admissible
    return min((o for o in options if admissible(o)), key=lambda o: o.criterion)


def _revisit_forms(
    prob: _Problem, terms: list[Term], *, level: float, passes: int = 2
) -> list[Term]:
    """Re-choose each term's form and onset with the others in the model (backfitting).

    A term selected before another cause was in the model may have taken a form (a drift, an
    onset) that only imitated that cause. Forms are chosen as in the selection
    (:func:`_choose_form` at ``level``).
    """
    out = list(terms)
    for _ in range(passes):
        changed = False
        for i, term in enumerate(out):
            others = out[:i] + out[i + 1 :]
            options = _options(prob, others, term.cause)
            if not options:
                continue
            best = _choose_form(prob, options, level)
            if best.term != term:
                out[i] = best.term
                changed = True
        if not changed:
            break
    return out


def _rescan(prob: _Problem, terms: list[Term]) -> tuple[list[Term], dict[int, Any]]:
    """Re-scan each step's onset with the other terms fixed (one backfitting pass)."""
    out = list(terms)
    scans: dict[int, Any] = {}
    tr = prob.train
    for i, term in enumerate(out):
        if term.form not in _SCANNED:
            continue
        others = out[:i] + out[i + 1 :]
        scan = scan_onsets(
            prob.design(others, tr),
            prob.jac[term.cause][tr],
            prob.residual[tr],
            prob.sol[tr],
            drift=term.form == "step_drift",
            scale=prob.scale,
            min_poses=prob.min_poses,
        )
        out[i] = Term(term.cause, term.form, scan.onset)
        scans[i] = scan
    return out, scans


def _coef_value(option: _Option) -> FloatArray:
    """The value (step size) of the option's own columns, in the cause's unit."""
    k = option.term.cause.size
    start = option.fit.coef.size - option.extra
    return np.asarray(option.fit.coef[start : start + k] * option.term.cause.kind.step)


def _select(
    prob: _Problem,
    candidates: Sequence[Cause],
    *,
    alpha: float,
    max_findings: int,
    confound_bic: float,
    confound_fraction: float,
) -> tuple[list[Term], list[list[tuple[Cause, FloatArray]]], list[float], float]:
    """Forward selection (module docs); also returns the strictest test level of its rounds."""
    terms: list[Term] = []
    confounded: list[list[tuple[Cause, FloatArray]]] = []
    p_values: list[float] = []
    n = prob.n_obs()
    strictest = alpha
    while len(terms) < max_findings:
        current = prob.fit(terms)
        p0 = _params(terms, prob)
        crit0 = prob.criterion(current.rss, p0, 1)
        used = {t.cause for t in terms}
        per_cause = [_options(prob, terms, c) for c in candidates if c not in used]
        per_cause = [options for options in per_cause if options]
        if not per_cause:
            break
        n_tests = sum(o.tests for options in per_cause for o in options)
        level = alpha / max(n_tests, 1)
        strictest = min(strictest, level)
        best_per_cause = [_choose_form(prob, options, level) for options in per_cause]
        best = min(best_per_cause, key=lambda o: o.criterion)
        p_value = _p_value(
            current.rss,
            best.fit.rss,
            best.extra,
            n,
            p0 + best.extra,
            systematic_rss=prob.systematic_rss,
        )
        better_test = prob.test_rss([*terms, best.term], best.fit) < prob.test_rss(terms, current)
        if not (best.criterion < crit0 and p_value < level and better_test):
            break
        removed = current.rss - best.fit.rss
        group = [
            (o.term.cause, _coef_value(o))
            for o in best_per_cause
            if o is not best
            and (
                o.criterion - best.criterion < confound_bic
                or current.rss - o.fit.rss >= confound_fraction * removed
            )
        ]
        terms.append(best.term)
        confounded.append(group)
        p_values.append(p_value)
    return terms, confounded, p_values, strictest


def _changes(
    terms: Sequence[Term], coef: FloatArray, sol: FloatArray, scale: float
) -> list[tuple[Cause, FloatArray]]:
    """Per-row values (N, k) of each term's cause for the coefficients ``coef``."""
    out = []
    at = 0
    for term in terms:
        k, h = term.cause.size, term.cause.kind.step
        step, ramp = gate(sol, term.onset if term.form in _SCANNED else None, scale=scale)
        value = step[:, None] * (coef[at : at + k] * h)
        at += k
        if term.form in _DRIFTING:
            value = value + ramp[:, None] * (coef[at : at + k] * h)
            at += k
        out.append((term.cause, value))
    return out


def _refine(
    prob: _Problem,
    terms: Sequence[Term],
    fit: LinearFit,
    world: World,
    meas: Measurements,
    *,
    iterations: int,
    max_groups: int = 24,
) -> tuple[FloatArray, float, FloatArray]:
    """Gauss-Newton steps (with the nominal Jacobian) on the non-linearised prediction.

    The prediction is the linear one plus its non-linear remainder
    delta(v) = f(world changed by v) - f(nominal) - J v, which is second order in the values v;
    when drifts give more than ``max_groups`` distinct values, delta is evaluated at the mean
    values of ``max_groups`` sol bins (an error of order v · dv). Returns the coefficients and
    the noise variance and the residual (N_train, D) of the training rows at them.
    """
    coef = fit.coef.copy()
    if not terms or iterations <= 0:
        train = prob.train
        return coef, fit.sigma2, prob.residual[train] - prob.design(terms, train) @ coef
    x_all = prob.design(terms, np.ones(meas.n, dtype=bool))
    pred0 = meas.observed() - prob.residual
    order = np.argsort(meas.sol, kind="stable")
    bins = np.empty(meas.n, dtype=np.int64)
    bins[order] = np.arange(meas.n) * max_groups // max(meas.n, 1)
    dof = prob.n_obs() - fit.rank
    sigma2 = fit.sigma2
    for iteration in range(iterations + 1):
        changes = _changes(terms, coef, meas.sol, prob.scale)
        stacked = np.concatenate([v for _, v in changes], axis=1)
        if np.unique(stacked, axis=0).shape[0] > max_groups:
            means = np.stack([stacked[bins == b].mean(axis=0) for b in range(max_groups)])
            stacked = means[bins]
        quantised, at = [], 0
        linear_q = np.zeros_like(pred0)
        for cause, _ in changes:
            v = stacked[:, at : at + cause.size]
            at += cause.size
            quantised.append((cause, v))
            linear_q += np.einsum("ndk,nk->nd", prob.jac[cause], v / cause.kind.step)
        delta = predict_changed(world, meas, quantised) - pred0 - linear_q
        r = prob.residual - x_all @ coef - delta
        rss = float(np.nansum(r[prob.train] ** 2))
        sigma2 = rss / dof if dof > 0 else math.nan
        if iteration == iterations:
            break
        coef = coef + fit_linear(x_all[prob.train], r[prob.train]).coef
    return coef, sigma2, r[prob.train]


def _strength_order(prob: _Problem, terms: Sequence[Term]) -> list[int]:
    """Indices of ``terms``, strongest first: each the one that, added to the ones before it,
    gives the best criterion (BIC, as in the selection).

    Unlike the RSS each removes with all the others kept, this order is not upset by findings
    that are partly collinear (two of them may each look weak while the other stays), and it
    is the order in which the cumulative held-out gains are reported.
    """
    left = list(range(len(terms)))
    chosen: list[int] = []
    while left:
        crit = []
        for i in left:
            subset = [terms[j] for j in [*chosen, i]]
            crit.append(prob.criterion(prob.fit(subset).rss, _params(subset, prob), 1))
        chosen.append(left.pop(int(np.argmin(crit))))
    return chosen


def _unscale(
    term: Term, coef: FloatArray, se: FloatArray, scale: float
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    k, step = term.cause.size, term.cause.kind.step
    value, value_se = coef[:k] * step, se[:k] * step
    if term.form not in _DRIFTING:
        return value, value_se, None, None
    return value, value_se, coef[k : 2 * k] * step / scale, se[k : 2 * k] * step / scale


def _rms_length(r: FloatArray, d: int) -> float:
    """RMS length of the residual per image point (pairs of numbers) or per 3D point."""
    per_point = r.reshape(r.shape[0], -1, 2 if d == 4 else 3)
    sq = np.sum(per_point**2, axis=-1)
    return float(np.sqrt(np.nanmean(sq))) if np.any(np.isfinite(sq)) else float("nan")


def diagnose(
    measurements: Measurements,
    *,
    arm: ArmModel,
    fiducials: Sequence[Fiducial] | Mapping[str, npt.ArrayLike],
    model_set: ModelSet | None = None,
    train: npt.ArrayLike | None = None,
    test_fraction: float = 0.3,
    seed: int | np.random.Generator = 0,
    causes: Sequence[Cause] | None = None,
    forms: Sequence[str] = FORMS,
    alpha: float = 0.05,
    max_findings: int = 4,
    confound_bic: float = 10.0,
    confound_fraction: float = 0.98,
    min_poses: int | None = None,
    min_train_poses: int = 8,
    spec_mm: float = 10.0,
    refine_iterations: int = 3,
    systematic_px: float = 0.01,
) -> Diagnosis:
    """Find what the nominal model gets wrong, name the causes, extend it, measure the gain.

    Parameters
    ----------
    measurements : Measurements
        Accepted detections (image positions in both cameras) or measured 3D points.
    arm : ArmModel
        The nominal arm model.
    fiducials : sequence of Fiducial, or {name: (3,) xyz_in_tool}
        The targets the measurements name.
    model_set : ModelSet, optional
        The nominal camera models (required for image measurements).
    train : (N,) array_like of bool, optional
        Training rows; the rest are held out. By default ``test_fraction`` of the poses,
        spread evenly over the sols (:func:`split_train_test` with ``seed``).
    test_fraction : float
    seed : int or numpy.random.Generator
        Seed of the default split.
    causes : sequence of Cause, optional
        Candidates; by default every cause of the vocabulary that applies
        (:func:`~kvres_core.causes.candidate_causes`).
    forms : sequence of str
        Time forms tried for each cause (:data:`FORMS`).
    alpha : float
        Family-wise false-discovery level of each selection step.
    max_findings : int
    confound_bic, confound_fraction : float
        When another cause counts as confounded with a finding (module docs).
    min_poses : int, optional
        Least number of training poses on each side of an onset; by default
        max(3, round(0.08 · training poses)), so that an onset late in a small mission (a
        dozen poses after it, 8 of them training ones) can still be placed.
    min_train_poses : int
        Fewer training poses (or fewer than 2 held out) give ``ok=False``.
    spec_mm : float
        Positioning specification for the held-out share over spec.
    refine_iterations : int
        Gauss-Newton steps of the final joint fit on the full (non-linearised) prediction.
    systematic_px : float
        Root-mean-square size of the detector's systematic error (pixels, per image
        coordinate) that the selection tests (module docs: systematic allowance) and the
        standard errors (Notes) allow for, image measurements only.

    Notes
    -----
    Standard errors. The statistical one is the larger of the Gaussian one and the pose-cluster
    sandwich (:func:`~kvres_core.changepoint.robust_covariance`): detector noise grows with
    range and foreshortening. Neither sees an error that depends on the view geometry the same
    way at every pose (a bias of the detected centre at foreshortened views): the fit absorbs
    the part of it that looks like a cause, and the estimate is off by that much whatever the
    number of poses. The standard error adds in quadrature the largest such shift an error of
    rms ``systematic_px`` per number can make, sigma_sys,j = systematic_px · sqrt(n · [(XᵀX)⁻¹]_jj)
    (n numbers fitted; the worst alignment of the error with the cause's columns, by
    Cauchy-Schwarz). The rendered detector's systematic error is about 0.01 px (a mean error
    of 0.005-0.02 px by view angle, against 0.04 px rms of noise).

    Returns
    -------
    Diagnosis
    """
    meas = measurements
    unknown_forms = sorted(set(forms) - set(FORMS))
    if unknown_forms or not forms:
        raise ValueError(f"forms must be a non-empty subset of {FORMS}, got {tuple(forms)!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha!r}")
    if meas.kind == "image" and model_set is None:
        raise ValueError("model_set is required for image measurements")
    cams: dict[str, CameraModel | None] = {}
    if model_set is not None and meas.kind == "image":
        cams = {
            "left": model_set.left,
            "right": model_set.right,
            "half_left": model_set.half_left,
            "half_right": model_set.half_right,
        }
    world0 = world_from_models(arm, fiducials, **cams)
    name = model_set.name if model_set is not None else ""
    if train is None:
        train_mask = split_train_test(meas.n, test_fraction=test_fraction, seed=seed, sol=meas.sol)
    else:
        train_mask = np.asarray(train, dtype=bool)
        if train_mask.shape != (meas.n,):
            raise ValueError(f"train must have shape ({meas.n},), got {train_mask.shape}")
    residual = meas.observed() - predict(world0, meas)
    d = meas.dims
    unit = "px" if d == 4 else "mm"
    factor = 1.0 if d == 4 else 1000.0
    nominal_3d = residual_3d(world0, meas.subset(~train_mask))
    held_nominal = held_out_summary(nominal_3d, spec_mm=spec_mm)
    baseline: dict[str, float | None] = {
        f"train_rms_{unit}": factor * _rms_length(residual[train_mask], d),
        f"test_rms_{unit}": factor * _rms_length(residual[~train_mask], d),
        "test_mean_mm": held_nominal["mean_mm"],
    }
    if d != 4:
        baseline = {"train_rms_px": None, "test_rms_px": None, **baseline}
    empty = {"nominal": held_nominal, "extended": held_nominal}
    n_train, n_test = int(np.sum(train_mask)), int(np.sum(~train_mask))
    if n_train < min_train_poses or n_test < 2:
        reason = (
            f"too few poses to diagnose: {n_train} training and {n_test} held out, "
            f"need {min_train_poses} and 2"
        )
        return Diagnosis(
            False, reason, name, meas.kind, baseline, (), empty, world0, math.nan, train_mask
        )

    if not systematic_px >= 0.0:
        raise ValueError(f"systematic_px must be >= 0, got {systematic_px!r}")
    if min_poses is None:
        min_poses = max(3, round(0.08 * n_train))
    elif min_poses < 1:
        raise ValueError(f"min_poses must be >= 1, got {min_poses!r}")
    candidates = tuple(causes) if causes is not None else candidate_causes(world0, kind=meas.kind)
    jac = {c: j * c.kind.step for c, j in cause_jacobians(world0, meas, candidates).items()}
    sizes = {c: float(np.sqrt(np.nanmean(j**2))) for c, j in jac.items()}
    largest = max(sizes.values(), default=0.0)
    usable = [c for c in candidates if sizes[c] > 1e-6 * largest]
    span = float(np.ptp(meas.sol)) if meas.n else 0.0
    prob = _Problem(
        residual,
        meas.sol,
        train_mask,
        jac,
        max(span, 1.0),
        min_poses,
        tuple(forms) if span > 0 else ("constant",),
        float(np.sum(np.isfinite(residual[train_mask]))) * systematic_px**2 if d == 4 else 0.0,
    )
    terms, confounded, p_values, level = _select(
        prob,
        usable,
        alpha=alpha,
        max_findings=max_findings,
        confound_bic=confound_bic,
        confound_fraction=confound_fraction,
    )
    terms = _revisit_forms(prob, terms, level=level)
    terms, scans = _rescan(prob, terms)
    final = prob.fit(terms)
    coef, sigma2, r_train = _refine(prob, terms, final, world0, meas, iterations=refine_iterations)
    # strength: the training RSS each term removes with the others kept
    strength = [prob.fit(terms[:i] + terms[i + 1 :]).rss - final.rss for i in range(len(terms))]
    offsets = np.cumsum(
        [0] + [t.columns(jac[t.cause][:1], meas.sol[:1], 1.0).shape[2] for t in terms]
    )
    # the larger of the Gaussian and the pose-cluster sandwich standard errors: detector
    # noise grows with range and foreshortening, correlated with some causes' leverage
    robust = robust_covariance(prob.design(terms, prob.train), r_train, final.xtx_inv)
    diag_inv = np.maximum(np.diag(final.xtx_inv), 0.0)
    se = np.fmax(np.sqrt(diag_inv * sigma2), np.sqrt(np.maximum(np.diag(robust), 0.0)))
    if d == 4:  # the detector's systematic error (Notes)
        se = np.hypot(se, systematic_px * np.sqrt(prob.n_obs() * diag_inv))
    drafts: list[Finding] = []
    for i, term in enumerate(terms):
        sl = slice(offsets[i], offsets[i + 1])
        value, value_se, rate, rate_se = _unscale(term, coef[sl], se[sl], prob.scale)
        onset_sol = onset_range = None
        if i in scans:
            scan = scans[i]
            onset_sol = scan.estimate()
            onset_range = scan.interval(sigma2)
            if rate is not None and term.onset is not None:
                value = value - rate * (term.onset - onset_sol)
        drafts.append(
            Finding(
                term.cause,
                term.form,
                value,
                value_se,
                onset_sol,
                onset_range,
                rate,
                rate_se,
                confounded_with=tuple(confounded[i]),
                delta_rss=float(strength[i]),
                p_value=p_values[i],
            )
        )
    drafts = [drafts[i] for i in _strength_order(prob, terms)]
    test = meas.subset(~train_mask)
    findings: list[Finding] = []
    held_after = held_nominal
    for i in range(len(drafts)):
        changes = [(f.cause, f.value_at(test.sol)) for f in drafts[: i + 1]]
        held_after = held_out_summary(residual_3d(world0, test, changes), spec_mm=spec_mm)
        after = held_after["mean_mm"]
        gain = 1.0 - after / held_nominal["mean_mm"] if held_nominal["mean_mm"] > 0 else math.nan
        findings.append(dataclasses.replace(drafts[i], test_mean_mm_after=after, gain=gain))
    return Diagnosis(
        True,
        "",
        name,
        meas.kind,
        baseline,
        tuple(findings),
        {"nominal": held_nominal, "extended": held_after},
        world0,
        math.sqrt(sigma2) if sigma2 >= 0 else math.nan,
        train_mask,
    )
