"""Diagnose: what the model gets wrong, its cause, the extended model and the gain.

Given measurements of a target (image positions in both cameras, or 3D points) and the
nominal world (arm, cameras, targets), :func:`diagnose` finds which causes of the spec's
vocabulary (:mod:`kvres_core.diagnosis.causes`) explain the residuals, each as a constant change, a
step at an onset sol, a linear drift, a step followed by a drift, or following a numeric
factor f of the pose (temperature, local time, attitude, a joint's own angle):

    value(sol) = theta                                    constant
    value(sol) = 1[sol >= s] theta                        step at onset s
    value(sol) = theta + rho sol                          drift
    value(sol) = 1[sol >= s] (theta + rho (sol - s))      step, then drift
    value(f)   = theta + beta (f - f0)                    driven by f (f0: training mean)

A joint offset driven by its own joint's angle is an encoder scale error (the true angle is
the commanded one times 1 + beta).

The prediction of a measurement under a cause is linearised about the nominal world,
y ≈ f(nominal) + J value (J from :func:`~kvres_core.diagnosis.causes.cause_jacobian`), so every fit
is linear least squares on the residual r = y - f(nominal) of the training rows, and the
onset is a profile-likelihood scan (:mod:`kvres_core.diagnosis.changepoint`).

Forward selection (:mod:`kvres_core.diagnosis.selection`). With the causes found so far in the
model, every remaining cause is fitted in every form and scored by BIC; the best is accepted only
when it beats the current model's criterion, passes an F-test at the Bonferroni level (net of
what the detector's systematic error of rms ``systematic_px`` could fake) and lowers the
held-out residual, so with no effect nothing is reported. A drift, or a drift after a step, is
kept only when it beats the constant or the step by the same test (at level alpha; a driven
form at alpha over the number of factors). Causes, or factors, the data cannot tell apart are
reported together in ``confounded_with``.

Measure. The held-out kinematic-vision residual (3D, mm: vision minus kinematic, rover frame)
with the nominal model and with the model extended by the findings, strongest first (each
the one that, added to the stronger ones, gives the best criterion) and cumulatively;
``gain = 1 - after / nominal`` (spec: batch report). A finding that does not lower the held-out
residual is not confirmed: it is dropped from the findings (kept in ``not_confirmed``) and the
others are refitted without it. The held-out rows are by default spread evenly over the sols
(:func:`~kvres_core.diagnosis.findings.split_train_test`), so that a change late in the mission is
both fitted and checked. What the extended model still leaves is judged against the detector's own
noise (:mod:`kvres_core.diagnosis.lack_of_fit`): the report's ``unexplained``.

Estimates follow the spec's sign convention: what happened to the world relative to the
nominal model (the true joint angle is the commanded one plus ``offset_rad``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.cluster.vq import kmeans2

from kvres_core._types import BoolArray, FloatArray, IntArray
from kvres_core.arm.kinematics import ArmModel
from kvres_core.camera import CameraModel
from kvres_core.detection.fiducials import Fiducial
from kvres_core.diagnosis.causes import (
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
from kvres_core.diagnosis.changepoint import LinearFit, fit_linear, gate, robust_covariance
from kvres_core.diagnosis.findings import (
    DRIFTING_FORMS,
    DRIVEN,
    FORMS,
    SCANNED_FORMS,
    Confound,
    Diagnosis,
    Driver,
    Finding,
    Term,
    held_out_summary,
    split_train_test,
)
from kvres_core.diagnosis.lack_of_fit import NOISE_RATIO, epipolar_noise, lack_of_fit
from kvres_core.diagnosis.orientation_evidence import orientation_observations
from kvres_core.diagnosis.selection import Problem, n_params, rescan, revisit_forms, select
from kvres_core.io.dataset import ModelSet

__all__ = [
    "DRIVEN",
    "FORMS",
    "Diagnosis",
    "Finding",
    "Term",
    "confirm_findings",
    "diagnose",
    "held_out_summary",
    "split_train_test",
]


# --- the final fit ------------------------------------------------------------------------------


def _changes(
    prob: Problem, terms: Sequence[Term], coef: FloatArray
) -> list[tuple[Cause, FloatArray]]:
    """Per-row values (N, k) of each term's cause for the coefficients ``coef`` (every row)."""
    out = []
    at = 0
    for term in terms:
        k, h = term.cause.size, term.cause.kind.step
        step, ramp = gate(
            prob.sol, term.onset if term.form in SCANNED_FORMS else None, scale=prob.scale
        )
        value = step[:, None] * (coef[at : at + k] * h)
        at += k
        if term.form in DRIFTING_FORMS:
            value = value + ramp[:, None] * (coef[at : at + k] * h)
            at += k
        elif term.form == DRIVEN and term.driver is not None:
            value = value + prob.drivers[term.driver].z()[:, None] * (coef[at : at + k] * h)
            at += k
        out.append((term.cause, value))
    return out


def _refine(
    prob: Problem,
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
    values of ``max_groups`` sol bins, or with driven terms of 2 ``max_groups`` groups of alike
    values (an error of order v · dv). Returns the coefficients and
    the noise variance and the residual (N_train, D) of the training rows at them.
    """
    coef = fit.coef.copy()
    if not terms or iterations <= 0:
        train = prob.train
        return coef, fit.sigma2, prob.residual[train] - prob.design(terms, train) @ coef
    x_all = prob.design(terms, np.ones(meas.n, dtype=bool))
    d = meas.dims  # further columns (orientation rows) are linear in the values
    pred0 = meas.observed() - prob.residual[:, :d]
    order = np.argsort(meas.sol, kind="stable")
    by_sol = np.empty(meas.n, dtype=np.int64)
    by_sol[order] = np.arange(meas.n) * max_groups // max(meas.n, 1)
    driven = any(t.form == DRIVEN for t in terms)
    dof = prob.n_obs() - fit.rank
    sigma2 = fit.sigma2
    for iteration in range(iterations + 1):
        changes = _changes(prob, terms, coef)
        stacked = np.concatenate([v for _, v in changes], axis=1)
        if np.unique(stacked, axis=0).shape[0] > max_groups:
            bins = _value_groups(changes, 2 * max_groups) if driven else by_sol
            groups = np.unique(bins)
            means = np.stack([stacked[bins == b].mean(axis=0) for b in groups])
            stacked = means[np.searchsorted(groups, bins)]
        quantised, at = [], 0
        linear_q = np.zeros_like(pred0)
        for cause, _ in changes:
            v = stacked[:, at : at + cause.size]
            at += cause.size
            quantised.append((cause, v))
            linear_q += np.einsum("ndk,nk->nd", prob.jac[cause][:, :d], v / cause.kind.step)
        delta = np.zeros_like(prob.residual)
        delta[:, :d] = predict_changed(world, meas, quantised) - pred0 - linear_q
        r = prob.residual - x_all @ coef - delta
        rss = float(np.nansum(r[prob.train] ** 2))
        sigma2 = rss / dof if dof > 0 else math.nan
        if iteration == iterations:
            break
        coef = coef + fit_linear(x_all[prob.train], r[prob.train]).coef
    return coef, sigma2, r[prob.train]


def _value_groups(changes: Sequence[tuple[Cause, FloatArray]], groups: int) -> IntArray:
    """Rows grouped by alike values of the changes (k-means in units of each cause's step):
    the values of driven causes follow a factor, not the sol."""
    scaled = np.concatenate([v / c.kind.step for c, v in changes], axis=1)
    with warnings.catch_warnings():  # an empty cluster is harmless: groups are the labels used
        warnings.simplefilter("ignore", UserWarning)
        _, labels = kmeans2(scaled, min(groups, scaled.shape[0]), seed=0, minit="++")
    return np.asarray(labels, dtype=np.int64)


def _strength_order(prob: Problem, terms: Sequence[Term]) -> list[int]:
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
            crit.append(prob.criterion(prob.fit(subset).rss, n_params(subset, prob), 1))
        chosen.append(left.pop(int(np.argmin(crit))))
    return chosen


def _unscale(
    prob: Problem, term: Term, coef: FloatArray, se: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    """Value and its error, and the rate (per sol, or per unit of the driver) and its error."""
    k, step = term.cause.size, term.cause.kind.step
    value, value_se = coef[:k] * step, se[:k] * step
    if term.form in DRIFTING_FORMS:
        unit = prob.scale
    elif term.form == DRIVEN and term.driver is not None:
        unit = prob.drivers[term.driver].scale
    else:
        return value, value_se, None, None
    return value, value_se, coef[k : 2 * k] * step / unit, se[k : 2 * k] * step / unit


def _rms_length(r: FloatArray, d: int) -> float:
    """RMS length of the residual per image point (pairs of numbers) or per 3D point."""
    per_point = r.reshape(r.shape[0], -1, 2 if d == 4 else 3)
    sq = np.sum(per_point**2, axis=-1)
    return float(np.sqrt(np.nanmean(sq))) if np.any(np.isfinite(sq)) else float("nan")


def _drivers(
    meas: Measurements, train: BoolArray, names: Sequence[str] | None
) -> dict[str, Driver]:
    """The pose factors a cause may follow: each known at every row and varying in training.

    The reference is the training mean (the estimate is the effect at a typical pose), the
    scale the training standard deviation.
    """
    available = meas.factor_names()
    wanted = available if names is None else tuple(names)
    unknown = sorted(set(wanted) - set(available))
    if unknown:
        raise ValueError(f"drivers must be among {list(available)}, got {unknown[0]!r}")
    out: dict[str, Driver] = {}
    for name in wanted:
        values = np.asarray(meas.factor(name), dtype=np.float64)
        if not np.all(np.isfinite(values)):
            continue
        spread = float(np.std(values[train]))
        if spread > 1e-9 * max(1.0, float(np.max(np.abs(values)))):
            out[name] = Driver(name, values, float(np.mean(values[train])), spread)
    return out


def _drafts(
    prob: Problem,
    terms: list[Term],
    confounded: Sequence[Sequence[Confound]],
    p_values: Sequence[float],
    world: World,
    meas: Measurements,
    *,
    refine_iterations: int,
    systematic_px: float,
) -> tuple[list[Finding], float]:
    """The joint fit of ``terms`` (onsets re-scanned, refined): findings, strongest first,
    and the training noise variance."""
    terms, scans = rescan(prob, terms)
    final = prob.fit(terms)
    coef, sigma2, r_train = _refine(prob, terms, final, world, meas, iterations=refine_iterations)
    strength = [prob.fit(terms[:i] + terms[i + 1 :]).rss - final.rss for i in range(len(terms))]
    widths = [n_params([t], prob) - (1 if t.form in SCANNED_FORMS else 0) for t in terms]
    offsets = np.cumsum([0, *widths])
    # the larger of the Gaussian and the pose-cluster sandwich standard errors: detector
    # noise grows with range and foreshortening, correlated with some causes' leverage
    robust = robust_covariance(prob.design(terms, prob.train), r_train, final.xtx_inv)
    diag_inv = np.maximum(np.diag(final.xtx_inv), 0.0)
    se = np.fmax(np.sqrt(diag_inv * sigma2), np.sqrt(np.maximum(np.diag(robust), 0.0)))
    if meas.dims == 4:  # the detector's systematic error (Notes), of the image positions
        se = np.hypot(se, np.sqrt(prob.systematic_rss * diag_inv))
    drafts: list[Finding] = []
    for i, term in enumerate(terms):
        sl = slice(offsets[i], offsets[i + 1])
        value, value_se, rate, rate_se = _unscale(prob, term, coef[sl], se[sl])
        onset_sol = onset_range = None
        if i in scans:
            onset_sol = scans[i].estimate()
            onset_range = scans[i].interval(sigma2)
            if rate is not None and term.onset is not None:
                value = value - rate * (term.onset - onset_sol)
        driven = term.form == DRIVEN and term.driver is not None
        drafts.append(
            Finding(
                term.cause,
                term.form,
                value,
                value_se,
                onset_sol,
                onset_range,
                None if driven else rate,
                None if driven else rate_se,
                confounded_with=tuple(confounded[i]),
                delta_rss=float(strength[i]),
                p_value=p_values[i],
                driver=term.driver if driven else None,
                reference=prob.drivers[term.driver].reference if driven and term.driver else 0.0,
                per_unit=rate if driven else None,
                per_unit_stderr=rate_se if driven else None,
            )
        )
    return [drafts[i] for i in _strength_order(prob, terms)], sigma2


@dataclass(frozen=True, eq=False)
class _Judged:
    findings: tuple[Finding, ...]
    not_confirmed: tuple[Finding, ...]
    held_after: Mapping[str, float]
    sigma2: float
    terms: tuple[Term, ...]
    changes_all: list[tuple[Cause, FloatArray]]


def confirm_findings(
    drafts: Sequence[Finding],
    world: World,
    test: Measurements,
    held_nominal: Mapping[str, float],
    spec_mm: float,
) -> tuple[list[Finding], list[Finding], Mapping[str, float]]:
    """Judge findings (strongest first) on held-out measurements ``test``: the confirmed ones
    and the others, each with its cumulative held-out mean residual and gain, and the held-out
    summary of the confirmed model.

    A finding that does not lower the held-out mean residual below that of the ones confirmed
    before it, or leaves the gain at or below zero, is not confirmed.
    """
    factors = test.factors()
    nominal = held_nominal["mean_mm"]
    kept: list[Finding] = []
    dropped: list[Finding] = []
    held_after, previous = held_nominal, nominal
    for draft in drafts:
        changes = [(f.cause, f.value_at(test.sol, factors)) for f in [*kept, draft]]
        summary = held_out_summary(residual_3d(world, test, changes), spec_mm=spec_mm)
        after = summary["mean_mm"]
        gain = 1.0 - after / nominal if nominal > 0 else math.nan
        judged = dataclasses.replace(draft, test_mean_mm_after=after, gain=gain)
        if math.isfinite(gain) and gain > 0.0 and after < previous:
            kept.append(judged)
            held_after, previous = summary, after
        else:
            dropped.append(judged)
    return kept, dropped, held_after


def _fit_and_judge(
    prob: Problem,
    terms: list[Term],
    confounded: Sequence[Sequence[Confound]],
    p_values: Sequence[float],
    world: World,
    meas: Measurements,
    held_nominal: Mapping[str, float],
    *,
    refine_iterations: int,
    systematic_px: float,
    spec_mm: float,
) -> _Judged:
    """Fit the selected terms jointly, judge each on the held-out rows, refit without the
    ones that make held-out data worse until every one left lowers it.

    A finding must also beat the others refitted without it: with two or more, each (weakest
    first) is dropped when the joint fit of the others alone gives a held-out mean residual
    at or below that of the model with it. Judged in the order of strength only, a finding
    can confirm itself by distorting a stronger one: a right-camera translation with a step
    and a drift in sol took over the seasonal part of a rotation following temperature
    (rendered, 150 poses), so the rotation came out 10 % short and the pair gained 0.915 on
    held-out data where the rotation alone gained 0.921.
    """
    test = meas.subset(~prob.train)
    index = list(range(len(terms)))
    not_confirmed: list[Finding] = []

    def key(i: int) -> tuple[Cause, str, str | None]:
        return terms[i].cause, terms[i].form, terms[i].driver

    def judged(index: list[int]) -> tuple[list[Finding], list[Finding], Mapping[str, float], float]:
        drafts, sigma2 = _drafts(
            prob,
            [terms[i] for i in index],
            [confounded[i] for i in index],
            [p_values[i] for i in index],
            world,
            meas,
            refine_iterations=refine_iterations,
            systematic_px=systematic_px,
        )
        return (*confirm_findings(drafts, world, test, held_nominal, spec_mm), sigma2)

    while True:
        kept, dropped, held_after, sigma2 = judged(index)
        if not dropped:
            for f in reversed(kept[1:]):  # the weakest first
                others = [i for i in index if key(i) != (f.cause, f.form, f.driver)]
                if judged(others)[2]["mean_mm"] <= held_after["mean_mm"]:
                    dropped = [f]
                    break
            if not dropped:
                break
        not_confirmed += dropped
        gone = {(f.cause, f.form, f.driver) for f in dropped}
        index = [i for i in index if key(i) not in gone]
    by_cause = {terms[i].cause: terms[i] for i in index}
    factors = meas.factors()
    return _Judged(
        tuple(kept),
        tuple(not_confirmed),
        held_after,
        sigma2,
        tuple(by_cause[f.cause] for f in kept),
        [(f.cause, f.value_at(meas.sol, factors)) for f in kept],
    )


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
    drivers: Sequence[str] | None = None,
    alpha: float = 0.05,
    max_findings: int = 4,
    confound_bic: float = 10.0,
    confound_fraction: float = 0.98,
    min_poses: int | None = None,
    min_train_poses: int = 8,
    min_driven_poses: int = 30,
    spec_mm: float = 10.0,
    refine_iterations: int = 3,
    systematic_px: float = 0.01,
    orientation: bool = True,
    noise_ratio: float = NOISE_RATIO,
    unexplained_alpha: float = 0.01,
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
        (:func:`~kvres_core.diagnosis.causes.candidate_causes`).
    forms : sequence of str
        Time forms tried for each cause (:data:`FORMS`).
    drivers : sequence of str, optional
        Pose factors each cause may follow (the driven form, :data:`DRIVEN`): by default
        every factor the measurements carry (:meth:`~kvres_core.diagnosis.measurements.Measurements.
        factor_names`) that is known at every pose and varies; ``()`` for none.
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
    min_driven_poses : int
        With fewer training poses, no driven form is tried unless ``drivers`` names factors
        (a rate per factor overfits a handful of poses).
    spec_mm : float
        Positioning specification for the held-out share over spec.
    refine_iterations : int
        Gauss-Newton steps of the final joint fit on the full (non-linearised) prediction.
    systematic_px : float
        Root-mean-square size of the detector's systematic error (pixels, per image
        coordinate) that the selection tests (:mod:`kvres_core.diagnosis.selection`) and the
        standard errors (Notes) allow for, image measurements only.
    orientation : bool
        Use the measured normals the measurements carry (``normal_in_rover``) as observations
        beside the image positions (:func:`~kvres_core.diagnosis.orientation_evidence.
        orientation_observations`): image measurements of targets given as
        :class:`~kvres_core.detection.fiducials.Fiducial` (their face normal is needed).
    noise_ratio : float
        The detector's error variance per image coordinate over the part the epipolar
        departures see (:func:`~kvres_core.diagnosis.lack_of_fit.lack_of_fit`): 1 for errors
        independent between the two images of a pair.
    unexplained_alpha : float
        Level of the ``unexplained`` verdict. A null mission is clean only when neither the
        selection (family-wise ``alpha``) nor the verdict speaks, so the verdict gets a fifth
        of that budget; the effects outside every form measured so far gave p-values either
        far below it or above 0.02 (README).

    Notes
    -----
    Standard errors. The statistical one is the larger of the Gaussian one and the pose-cluster
    sandwich (:func:`~kvres_core.diagnosis.changepoint.robust_covariance`): detector noise grows
    with range and foreshortening. Neither sees an error that depends on the view geometry the same
    way at every pose (a bias of the detected centre at foreshortened views): the fit absorbs
    the part of it that looks like a cause, and the estimate is off by that much whatever the
    number of poses. The standard error adds in quadrature the largest such shift an error of
    rms ``systematic_px`` per number can make, sigma_sys,j = systematic_px · sqrt(n · [(XᵀX)⁻¹]_jj)
    (n image numbers fitted, orientation rows not counted: their own edge-model error is in
    their standard error; the worst alignment of the error with the cause's columns, by
    Cauchy-Schwarz). The default ``systematic_px`` is the rendered detector's systematic
    error as measured (README).

    Returns
    -------
    Diagnosis
    """
    meas = measurements
    _check_arguments(meas, model_set, forms, alpha)
    world0 = world_from_models(arm, fiducials, **_cameras(meas, model_set))
    name = model_set.name if model_set is not None else ""
    train_mask = _train_mask(meas, train, test_fraction, seed)
    residual = meas.observed() - predict(world0, meas)
    held_nominal = held_out_summary(residual_3d(world0, meas.subset(~train_mask)), spec_mm=spec_mm)
    baseline = _baseline(residual, train_mask, meas.dims, held_nominal)
    n_train, n_test = int(np.sum(train_mask)), int(np.sum(~train_mask))
    if n_train < min_train_poses or n_test < 2:
        reason = (
            f"too few poses to diagnose: {n_train} training and {n_test} held out, "
            f"need {min_train_poses} and 2"
        )
        empty = {"nominal": held_nominal, "extended": held_nominal}
        return Diagnosis(
            False, reason, name, meas.kind, baseline, (), empty, world0, math.nan, train_mask
        )

    if not 0.0 < unexplained_alpha < 1.0:
        raise ValueError(f"unexplained_alpha must lie in (0, 1), got {unexplained_alpha!r}")
    if not systematic_px >= 0.0:
        raise ValueError(f"systematic_px must be >= 0, got {systematic_px!r}")
    if min_poses is None:
        min_poses = max(3, round(0.08 * n_train))
    elif min_poses < 1:
        raise ValueError(f"min_poses must be >= 1, got {min_poses!r}")
    candidates = tuple(causes) if causes is not None else candidate_causes(world0, kind=meas.kind)
    use_drivers = bool(drivers) or n_train >= min_driven_poses
    prob, usable = _problem(
        world0,
        meas,
        residual,
        train_mask,
        candidates,
        forms,
        min_poses,
        systematic_px,
        drivers,
        use_drivers,
    )
    if orientation:
        prob = _with_orientation(prob, world0, meas, fiducials, noise_ratio)
    judged = _select_and_judge(
        prob,
        usable,
        world0,
        meas,
        held_nominal,
        alpha=alpha,
        max_findings=max_findings,
        confound=(confound_bic, confound_fraction),
        refine_iterations=refine_iterations,
        systematic_px=systematic_px,
        spec_mm=spec_mm,
    )
    unexplained = None
    if meas.dims == 4:
        unexplained = lack_of_fit(
            world0,
            meas,
            train_mask,
            changes=judged.changes_all,
            n_params=n_params(judged.terms, prob),
            systematic_px=systematic_px,
            alpha=unexplained_alpha,
            noise_ratio=noise_ratio,
        )
    return Diagnosis(
        True,
        "",
        name,
        meas.kind,
        baseline,
        judged.findings,
        {"nominal": held_nominal, "extended": judged.held_after},
        world0,
        math.sqrt(judged.sigma2) if judged.sigma2 >= 0 else math.nan,
        train_mask,
        unexplained,
        judged.not_confirmed,
    )


def _select_and_judge(
    prob: Problem,
    usable: Sequence[Cause],
    world0: World,
    meas: Measurements,
    held_nominal: Mapping[str, float],
    *,
    alpha: float,
    max_findings: int,
    confound: tuple[float, float],
    refine_iterations: int,
    systematic_px: float,
    spec_mm: float,
) -> _Judged:
    """Select the causes (forms revisited), fit them jointly and judge them on held-out poses."""
    terms, confounded, p_values = select(
        prob,
        usable,
        alpha=alpha,
        max_findings=max_findings,
        confound_bic=confound[0],
        confound_fraction=confound[1],
    )
    terms = revisit_forms(prob, terms, level=alpha)
    return _fit_and_judge(
        prob,
        terms,
        confounded,
        p_values,
        world0,
        meas,
        held_nominal,
        refine_iterations=refine_iterations,
        systematic_px=systematic_px,
        spec_mm=spec_mm,
    )


def _check_arguments(
    meas: Measurements, model_set: ModelSet | None, forms: Sequence[str], alpha: float
) -> None:
    unknown_forms = sorted(set(forms) - set(FORMS))
    if unknown_forms or not forms:
        raise ValueError(f"forms must be a non-empty subset of {FORMS}, got {tuple(forms)!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha!r}")
    if meas.kind == "image" and model_set is None:
        raise ValueError("model_set is required for image measurements")


def _cameras(meas: Measurements, model_set: ModelSet | None) -> dict[str, CameraModel | None]:
    """The camera models the world needs: none for 3D measurements."""
    if model_set is None or meas.kind != "image":
        return {}
    return {
        "left": model_set.left,
        "right": model_set.right,
        "half_left": model_set.half_left,
        "half_right": model_set.half_right,
    }


def _train_mask(
    meas: Measurements,
    train: npt.ArrayLike | None,
    test_fraction: float,
    seed: int | np.random.Generator,
) -> BoolArray:
    if train is None:
        return split_train_test(meas.n, test_fraction=test_fraction, seed=seed, sol=meas.sol)
    train_mask = np.asarray(train, dtype=bool)
    if train_mask.shape != (meas.n,):
        raise ValueError(f"train must have shape ({meas.n},), got {train_mask.shape}")
    return train_mask


def _baseline(
    residual: FloatArray, train_mask: BoolArray, d: int, held_nominal: Mapping[str, float]
) -> dict[str, float | None]:
    """The nominal model's training and held-out rms (px for images, mm for 3D points)."""
    unit = "px" if d == 4 else "mm"
    factor = 1.0 if d == 4 else 1000.0
    baseline: dict[str, float | None] = {
        f"train_rms_{unit}": factor * _rms_length(residual[train_mask], d),
        f"test_rms_{unit}": factor * _rms_length(residual[~train_mask], d),
        "test_mean_mm": held_nominal["mean_mm"],
    }
    if d != 4:
        baseline = {"train_rms_px": None, "test_rms_px": None, **baseline}
    return baseline


def _problem(
    world0: World,
    meas: Measurements,
    residual: FloatArray,
    train_mask: BoolArray,
    candidates: Sequence[Cause],
    forms: Sequence[str],
    min_poses: int,
    systematic_px: float,
    drivers: Sequence[str] | None,
    use_drivers: bool,
) -> tuple[Problem, list[Cause]]:
    """The selection problem, and the candidates whose effect on the measurements is not
    negligible (scaled Jacobian rms above 1e-6 of the largest)."""
    jac = {c: j * c.kind.step for c, j in cause_jacobians(world0, meas, candidates).items()}
    sizes = {c: float(np.sqrt(np.nanmean(j**2))) for c, j in jac.items()}
    largest = max(sizes.values(), default=0.0)
    usable = [c for c in candidates if sizes[c] > 1e-6 * largest]
    span = float(np.ptp(meas.sol)) if meas.n else 0.0
    prob = Problem(
        residual,
        meas.sol,
        train_mask,
        jac,
        max(span, 1.0),
        min_poses,
        tuple(forms) if span > 0 else ("constant",),
        float(np.sum(np.isfinite(residual[train_mask]))) * systematic_px**2
        if meas.dims == 4
        else 0.0,
        _drivers(meas, train_mask, drivers) if use_drivers else {},
    )
    return prob, usable


def _with_orientation(
    prob: Problem,
    world0: World,
    meas: Measurements,
    fiducials: Sequence[Fiducial] | Mapping[str, npt.ArrayLike],
    noise_ratio: float,
) -> Problem:
    """The problem with two orientation rows per pose beside the image positions, when the
    measurements carry measured normals of targets whose face normal is known (else as is).

    Each row, whitened by its own standard error, is put on the image positions' noise scale:
    the epipolar departures' sigma times the square root of ``noise_ratio`` (what they miss of
    the detector's error, :func:`~kvres_core.diagnosis.lack_of_fit.lack_of_fit`)."""
    if meas.kind != "image" or not meas.has_normals or isinstance(fiducials, Mapping):
        return prob
    normals = {f.name: f.unit_normal for f in fiducials}
    noise = epipolar_noise(world0, meas).sigma_px
    finite = noise[np.isfinite(noise) & (noise > 0.0)]
    if finite.size == 0:
        return prob
    # rows of a resolution with too few pairs for its own noise take the others' median
    scale = np.where(np.isfinite(noise) & (noise > 0.0), noise, float(np.median(finite)))
    scale = scale * math.sqrt(noise_ratio)
    rows = orientation_observations(world0, meas, normals, list(prob.jac), scale=scale)
    if rows.n_used == 0:
        return prob
    residual = np.concatenate([prob.residual, rows.residual], axis=1)
    jac = {
        c: np.concatenate([j, rows.jacobian[c] * c.kind.step], axis=1) for c, j in prob.jac.items()
    }
    # the systematic allowance stays that of the image positions: an orientation row's own
    # edge-model error is in its standard error
    return dataclasses.replace(prob, residual=residual, jac=jac)
