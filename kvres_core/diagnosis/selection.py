"""Forward selection of causes and their time forms, with the tests that guard it.

The linearised problem of :mod:`kvres_core.diagnosis.diagnose` (residuals r = y - f(nominal) of the
training rows, the causes' scaled Jacobians J, the sols) is :class:`Problem`; :func:`select`
adds causes one at a time, :func:`revisit_forms` and :func:`rescan` re-choose each one's form
and onset with the others in the model. The forms are those of
:data:`~kvres_core.diagnosis.findings.FORMS`, their columns
:meth:`~kvres_core.diagnosis.findings.Term.columns`,
and the onset scan is :func:`~kvres_core.diagnosis.changepoint.scan_onsets`.

Forward selection. With the causes found so far in the model, every remaining cause is fitted
in every form; a form's criterion is BIC = n log(RSS/n) + p log n, plus 2 log K for an onset
chosen among K candidates (the price of scanning). The best candidate is accepted only when
(1) its criterion beats the current model's, (2) the F-test of its added columns,
F = ((RSS0 - RSS1)/q) / (RSS1/(n - p)), has p-value below alpha / M, M the number of
(candidate, form, onset) tests of the round (Bonferroni), and (3) it lowers the squared
image-plane (or 3D) residual of the held-out rows with the coefficients of the training fit.
So with no effect nothing is reported, at a false-discovery rate below alpha. A cause's form is
the best by criterion among the admissible ones: a drift is admissible only when it beats the
constant, a step followed by a drift only when it beats the step, by the same F-test at level
alpha (one question about a cause already in hand, not a search among all of them: at
alpha / M a real drift of 1.8 mrad over 900 sols, 200 poses at 0.2 px, was taken for a step).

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from kvres_core._types import BoolArray, FloatArray
from kvres_core.diagnosis.causes import Cause
from kvres_core.diagnosis.changepoint import LinearFit, fit_linear, scan_onsets
from kvres_core.diagnosis.findings import (
    DRIVEN,
    SCANNED_FORMS,
    SLOPED_FORMS,
    Confound,
    Driver,
    Term,
)

__all__ = [
    "Option",
    "Problem",
    "choose_form",
    "f_test_p_value",
    "n_params",
    "options_of",
    "rescan",
    "revisit_forms",
    "select",
]


@dataclass(frozen=True, eq=False)
class Option:
    """One candidate (cause, form, onset) fitted with the current terms."""

    term: Term
    fit: LinearFit
    criterion: float
    extra: int  # added linear parameters
    tests: int  # hypotheses tried to pick it (onsets scanned)
    scan_rss: FloatArray | None = None
    scan: Any = None


@dataclass
class Problem:
    """Residuals, Jacobians and the split, shared by the selection steps.

    ``residual`` (N, D) and ``sol`` (N,) are of every row, ``train`` (N,) marks the fitted
    ones; ``jac`` maps each cause to its Jacobian (N, D, k) in units of the cause's step,
    ``scale`` is the sol unit of the drift columns, ``min_poses`` the least number of training
    poses on each side of an onset, ``forms`` the time forms tried and ``systematic_rss`` the
    systematic allowance n · systematic_px² (module docs; 0 for none).
    """

    residual: FloatArray  # (N, D)
    sol: FloatArray
    train: BoolArray
    jac: dict[Cause, FloatArray]  # scaled: parameter unit = cause step
    scale: float
    min_poses: int
    forms: tuple[str, ...]
    systematic_rss: float = 0.0  # n · systematic_px²: what a systematic error could fake
    drivers: Mapping[str, Driver] = field(default_factory=dict)  # pose factors for driven forms

    def drive(self, term: Term, rows: BoolArray) -> FloatArray | None:
        """The standardised factor (rows,) of a driven term, else None."""
        return None if term.driver is None else self.drivers[term.driver].z(rows)

    def design(self, terms: Sequence[Term], rows: BoolArray) -> FloatArray:
        n_rows = int(np.sum(rows))
        d = self.residual.shape[1]
        cols = [
            t.columns(self.jac[t.cause][rows], self.sol[rows], self.scale, self.drive(t, rows))
            for t in terms
        ]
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


def n_params(terms: Sequence[Term], prob: Problem) -> int:
    """Number of parameters of ``terms``: k per value, k more for a drift or a driver, 1 per
    onset."""
    return sum(
        t.cause.size * (2 if t.form in SLOPED_FORMS else 1) + (1 if t.form in SCANNED_FORMS else 0)
        for t in terms
    )


def options_of(prob: Problem, terms: Sequence[Term], cause: Cause) -> list[Option]:
    """``cause`` fitted in every form of ``prob`` with ``terms`` in the model (scanned forms at
    their best onset; none when too few poses allow an onset)."""
    tr = prob.train
    fixed = prob.design(terms, tr)
    jac = prob.jac[cause][tr]
    r, sol = prob.residual[tr], prob.sol[tr]
    base = n_params(terms, prob)
    out: list[Option] = []
    k = cause.size
    for name in prob.drivers:  # the factor is chosen among K: priced like an onset scan
        term = Term(cause, DRIVEN, driver=name)
        fit = prob.fit([*terms, term])
        crit = prob.criterion(fit.rss, base + 2 * k, len(prob.drivers))
        out.append(Option(term, fit, crit, 2 * k, 1))
    for form in prob.forms:
        extra = k * (2 if form in SLOPED_FORMS else 1)
        if form in SCANNED_FORMS:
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
            out.append(Option(term, fit, crit, extra, tests, scan.rss, scan))
        else:
            term = Term(cause, form)
            fit = prob.fit([*terms, term])
            out.append(Option(term, fit, prob.criterion(fit.rss, base + extra, 1), extra, 1))
    return out


def f_test_p_value(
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
_SIMPLER = {"drift": "constant", "step_drift": "step", DRIVEN: "constant"}


def choose_form(prob: Problem, options: Sequence[Option], level: float) -> Option:
    """The best option by criterion among those whose form adds to its simpler one (drift to
    the constant, step+drift to the step) more than noise and a systematic error could:
    p-value of the added columns (:func:`f_test_p_value`, net of the systematic allowance)
    below ``level`` (alpha in the selection). Each scanned form is at its own best onset, so
    the decrease compared is at most the nested one at the richer form's onset (the test is
    conservative).
    """
    by_form = {o.term.form: o for o in options if o.term.form != DRIVEN}
    n = prob.n_obs()
    n_driven = max(1, sum(o.term.form == DRIVEN for o in options))

    def admissible(o: Option) -> bool:
        simpler = by_form.get(_SIMPLER.get(o.term.form, ""))
        if simpler is None:
            return True
        # one question per time form; the driven forms are as many questions as factors
        at = level / n_driven if o.term.form == DRIVEN else level
        p_value = f_test_p_value(
            simpler.fit.rss,
            o.fit.rss,
            o.extra - simpler.extra,
            n,
            o.fit.rank,
            systematic_rss=prob.systematic_rss,
        )
        return p_value < at

    # the simplest form present has no simpler one, so something is always admissible
    return min((o for o in options if admissible(o)), key=lambda o: o.criterion)


def revisit_forms(prob: Problem, terms: list[Term], *, level: float, passes: int = 2) -> list[Term]:
    """Re-choose each term's form and onset with the others in the model (backfitting).

    A term selected before another cause was in the model may have taken a form (a drift, an
    onset) that only imitated that cause. Forms are chosen as in the selection
    (:func:`choose_form` at ``level``).
    """
    out = list(terms)
    for _ in range(passes):
        changed = False
        for i, term in enumerate(out):
            others = out[:i] + out[i + 1 :]
            options = options_of(prob, others, term.cause)
            if not options:
                continue
            best = choose_form(prob, options, level)
            if best.term != term:
                out[i] = best.term
                changed = True
        if not changed:
            break
    return out


def rescan(prob: Problem, terms: list[Term]) -> tuple[list[Term], dict[int, Any]]:
    """Re-scan each step's onset with the other terms fixed (one backfitting pass)."""
    out = list(terms)
    scans: dict[int, Any] = {}
    tr = prob.train
    for i, term in enumerate(out):
        if term.form not in SCANNED_FORMS:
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


def _confound(prob: Problem, option: Option) -> Confound:
    """The option as a confounded alternative: its value (and per-unit rate when driven)."""
    term = option.term
    k, step = term.cause.size, term.cause.kind.step
    start = option.fit.coef.size - option.extra
    value = np.asarray(option.fit.coef[start : start + k] * step)
    if term.driver is None:
        return Confound(term.cause, value)
    driver = prob.drivers[term.driver]
    rate = np.asarray(option.fit.coef[start + k : start + 2 * k] * step / driver.scale)
    return Confound(term.cause, value, term.driver, driver.reference, rate)


@dataclass(frozen=True, eq=False)
class _Round:
    """The best next term given some terms: its option, p-value, whether it passes the tests,
    and its confounded group."""

    best: Option
    p_value: float
    passes: bool
    group: list[Confound]


def _best_next(
    prob: Problem,
    terms: Sequence[Term],
    candidates: Sequence[Cause],
    *,
    alpha: float,
    confound_bic: float,
    confound_fraction: float,
) -> _Round | None:
    """Every candidate not in ``terms`` fitted in every form; the best by criterion, judged
    by the three tests of the module docs, with its confounded group."""
    current = prob.fit(terms)
    p0 = n_params(terms, prob)
    crit0 = prob.criterion(current.rss, p0, 1)
    used = {t.cause for t in terms}
    per_cause = [options_of(prob, terms, c) for c in candidates if c not in used]
    per_cause = [options for options in per_cause if options]
    if not per_cause:
        return None
    n_tests = sum(o.tests for options in per_cause for o in options)
    level = alpha / max(n_tests, 1)
    best_per_cause = [choose_form(prob, options, alpha) for options in per_cause]
    at = int(np.argmin([o.criterion for o in best_per_cause]))
    best = best_per_cause[at]
    p_value = f_test_p_value(
        current.rss,
        best.fit.rss,
        best.extra,
        prob.n_obs(),
        p0 + best.extra,
        systematic_rss=prob.systematic_rss,
    )
    better_test = prob.test_rss([*terms, best.term], best.fit) < prob.test_rss(terms, current)
    passes = best.criterion < crit0 and p_value < level and better_test
    rss0, removed = current.rss, current.rss - best.fit.rss

    def alike(o: Option) -> bool:
        # a richer alternative removes more by its freedom alone: only its criterion counts
        near = o.criterion - best.criterion < confound_bic
        return near or (o.extra <= best.extra and rss0 - o.fit.rss >= confound_fraction * removed)

    # the same cause following another factor (temperature and local time, say)
    same = [
        o
        for o in per_cause[at]
        if best.term.driver is not None
        and o.term.driver not in (None, best.term.driver)
        and alike(o)
    ]
    others = [o for o in best_per_cause if o is not best and alike(o)]
    group = [_confound(prob, o) for o in sorted(same, key=lambda o: o.criterion) + others]
    return _Round(best, p_value, passes, group)


def select(
    prob: Problem,
    candidates: Sequence[Cause],
    *,
    alpha: float,
    max_findings: int,
    confound_bic: float,
    confound_fraction: float,
    swap_passes: int = 2,
) -> tuple[list[Term], list[list[Confound]], list[float]]:
    """Forward selection (module docs) among ``candidates``, at most ``max_findings`` of them,
    then up to ``swap_passes`` passes that re-choose each term with the others in the model.

    A cause chosen early may have stood in for two that came later (a rotation of the base
    following joint 1's angle for a joint offset and a camera turn): with the others in the
    model, each term is replaced by the best candidate when that one's criterion is lower
    and it fits the training data more closely (not a simpler stand-in for the term).

    Returns the terms chosen in order, each one's confounded group and the p-value of each
    (before the Bonferroni factor).
    """
    terms: list[Term] = []
    confounded: list[list[Confound]] = []
    p_values: list[float] = []
    options = {"alpha": alpha, "confound_bic": confound_bic, "confound_fraction": confound_fraction}
    while len(terms) < max_findings:
        step = _best_next(prob, terms, candidates, **options)
        if step is None or not step.passes:
            break
        terms.append(step.best.term)
        confounded.append(step.group)
        p_values.append(step.p_value)
    for _ in range(swap_passes if len(terms) > 1 else 0):
        changed = False
        for i, term in enumerate(terms):
            others = terms[:i] + terms[i + 1 :]
            step = _best_next(prob, others, candidates, **options)
            if step is None or step.best.term == term:
                continue
            fit = prob.fit(terms)
            kept = prob.criterion(fit.rss, n_params(terms, prob), 1)
            # a better criterion and a closer fit: not a simpler stand-in for the term
            better = step.best.criterion < kept - 1e-9 and step.best.fit.rss < fit.rss
            if step.passes and better:
                terms[i], confounded[i], p_values[i] = step.best.term, step.group, step.p_value
                changed = True
        if not changed:
            break
    return terms, confounded, p_values
