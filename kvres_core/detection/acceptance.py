"""Automatic acceptance of detections: a threshold rule fitted to a target type I rate.

A rule is a set of per-metric thresholds (``view_angle_deg <= a``, ``ring_contrast >= b``, ...,
each metric's side fixed by :data:`METRIC_SENSE`); a detection is accepted when its search
succeeded and it passes every threshold. A NaN metric fails its threshold.

Rates, as in KVRes Tables 1 and 2:

- **type I** (false-positive rate) = accepted detections that are wrong / accepted detections
  (the poses "found automatically"); 0 when nothing is accepted;
- **type II** = correct detections that were rejected / correct detections;
- **detectable acceptance** = accepted correct detections / plates that were truly visible
  and detectable (when that labelling is given), the yield an analyst sees.

:func:`fit_acceptance` picks thresholds on a labelled training set so that type I is at most
the target while as many correct detections as possible are accepted: a greedy tightening over
quantile candidates until type I meets the target, then coordinate-wise loosening of each
threshold as far as the target allows. The rule is stored as a named, versioned JSON
configuration; :func:`evaluate_acceptance` reports the rates on held-out data.

>>> rule = AcceptanceRule("demo", 1, 0.05, {"ring_contrast": Threshold("min", 0.2)})
>>> rule.accept({"ok": [1.0, 1.0, 0.0], "ring_contrast": [0.5, 0.1, 0.9]}).tolist()
[True, False, False]
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy import stats

from kvres_core._types import BoolArray, FloatArray
from kvres_core.errors import ConfigurationError

__all__ = [
    "BATCH_METRICS",
    "DEFAULT_FIT_METRICS",
    "DEFAULT_RULE_NAME",
    "METRIC_SENSE",
    "AcceptanceReport",
    "AcceptanceRule",
    "Threshold",
    "default_rule",
    "evaluate_acceptance",
    "fit_acceptance",
    "read_rule",
    "rule_from_dict",
    "rule_to_dict",
    "write_rule",
]

Sense = Literal["min", "max"]

FORMAT = "kvres-acceptance"

#: The rule shipped as ``kvres_core/data/acceptance/mbcp-v1.json``.
DEFAULT_RULE_NAME = "mbcp-v1"

METRIC_SENSE: dict[str, Sense] = {
    "view_angle_deg": "max",
    "normal_offset_px": "max",
    "ring_contrast": "min",
    "ring_balance": "min",
    "aspect_ratio": "min",
    "ray_gap_mm": "max",
    "epipolar_departure_px": "max",
    "peak_score": "min",
    "peak_sharpness": "min",
    "second_peak_ratio": "max",
    "saturated_fraction": "max",
    "shift_px": "max",
}
"""Which side of its threshold a good detection lies on: ``"max"`` = the metric must not exceed
the threshold, ``"min"`` = it must reach it."""

BATCH_METRICS: tuple[str, ...] = ("epipolar_departure_px",)
"""Metrics known only once a whole dataset is in (:mod:`kvres_core.geometry.epipolar`): a pose
judged
alone is judged by :meth:`AcceptanceRule.per_detection`, and the dataset's pass adds these."""

DEFAULT_FIT_METRICS: tuple[str, ...] = tuple(m for m in METRIC_SENSE if m != "normal_offset_px")
"""The metrics :func:`fit_acceptance` uses by default: all but ``normal_offset_px``, which says
what ``view_angle_deg`` says with a heavy tail (the vanishing point runs off to infinity as the
plate's normal turns parallel to the image plane)."""


@dataclass(frozen=True)
class Threshold:
    """``metric <= value`` (sense ``"max"``) or ``metric >= value`` (sense ``"min"``)."""

    sense: Sense
    value: float

    def passes(self, values: FloatArray) -> BoolArray:
        """Which values pass; NaN never does."""
        with np.errstate(invalid="ignore"):
            out = values <= self.value if self.sense == "max" else values >= self.value
        return np.asarray(out, dtype=bool)


def _table(metrics: Mapping[str, npt.ArrayLike], names: Sequence[str]) -> dict[str, FloatArray]:
    columns = {}
    size = None
    for name in names:
        if name not in metrics:
            raise ValueError(f"metrics has no column {name!r}; it has {sorted(metrics)!r}")
        column = np.asarray(metrics[name], dtype=np.float64)
        if column.ndim != 1 or (size is not None and column.shape[0] != size):
            raise ValueError(
                f"metrics[{name!r}] must have shape (N,) like the other columns, got {column.shape}"
            )
        size = column.shape[0]
        columns[name] = column
    return columns


def _ok_column(metrics: Mapping[str, npt.ArrayLike], n: int) -> BoolArray:
    if "ok" not in metrics:
        return np.ones(n, dtype=bool)
    ok = np.asarray(metrics["ok"], dtype=np.float64)
    if ok.shape != (n,):
        raise ValueError(f"metrics['ok'] must have shape ({n},), got {ok.shape}")
    return np.asarray(ok > 0.5)


@dataclass(frozen=True)
class AcceptanceRule:
    """A named, versioned set of thresholds (see the module docstring).

    Attributes
    ----------
    name : str
    version : int
    target_type1 : float
        The type I rate the thresholds were fitted to.
    thresholds : mapping of str to Threshold
        Metrics not listed are not tested.
    fitted_on : mapping
        What the rule was fitted on and its rates there (free-form, JSON-serialisable).
    """

    name: str
    version: int
    target_type1: float
    thresholds: Mapping[str, Threshold]
    fitted_on: Mapping[str, Any] = field(default_factory=dict)

    def accept(self, metrics: Mapping[str, npt.ArrayLike]) -> BoolArray:
        """Verdicts (N,) for a table of metric columns (N,), e.g. from
        :func:`kvres_core.detection.metrics.metrics_table`; rows with ``ok`` false are rejected."""
        names = list(self.thresholds)
        if not names and "ok" not in metrics:
            raise ValueError("metrics must have an 'ok' column when the rule has no thresholds")
        first = names[0] if names else "ok"
        n = np.asarray(metrics[first]).shape[0]
        columns = _table(metrics, names)
        out = _ok_column(metrics, n)
        for name, threshold in self.thresholds.items():
            out = out & threshold.passes(columns[name])
        return out

    def per_detection(self) -> AcceptanceRule:
        """The rule without its thresholds on :data:`BATCH_METRICS`: the verdict that one
        pose's detections can be given before the rest of the dataset is in."""
        kept = {m: t for m, t in self.thresholds.items() if m not in BATCH_METRICS}
        return AcceptanceRule(self.name, self.version, self.target_type1, kept, self.fitted_on)

    def batch_thresholds(self) -> dict[str, Threshold]:
        """The thresholds on :data:`BATCH_METRICS` (empty when the rule has none)."""
        return {m: t for m, t in self.thresholds.items() if m in BATCH_METRICS}


@dataclass(frozen=True)
class AcceptanceReport:
    """Counts and rates of a rule on labelled detections (definitions: module docstring)."""

    n: int
    n_accepted: int
    n_correct: int
    n_false_positive: int
    n_missed: int
    type1: float
    type2: float
    detectable_acceptance: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def _report(
    accepted: BoolArray, correct: BoolArray, detectable: BoolArray | None
) -> AcceptanceReport:
    n_accepted = int(np.sum(accepted))
    n_correct = int(np.sum(correct))
    false_positive = int(np.sum(accepted & ~correct))
    missed = int(np.sum(correct & ~accepted))
    yield_ = math.nan
    if detectable is not None and np.any(detectable):
        yield_ = float(np.sum(accepted & correct & detectable) / np.sum(detectable))
    return AcceptanceReport(
        n=int(accepted.size),
        n_accepted=n_accepted,
        n_correct=n_correct,
        n_false_positive=false_positive,
        n_missed=missed,
        type1=false_positive / n_accepted if n_accepted else 0.0,
        type2=missed / n_correct if n_correct else 0.0,
        detectable_acceptance=yield_,
    )


def _labels(correct: npt.ArrayLike, n: int, name: str) -> BoolArray:
    labels = np.asarray(correct)
    if labels.shape != (n,):
        raise ValueError(
            f"{name} must have shape ({n},) like the metric columns, got {labels.shape}"
        )
    return labels.astype(bool)


def evaluate_acceptance(
    rule: AcceptanceRule,
    metrics: Mapping[str, npt.ArrayLike],
    correct: npt.ArrayLike,
    *,
    detectable: npt.ArrayLike | None = None,
) -> AcceptanceReport:
    """Type I, type II and the detectable yield of ``rule`` on labelled (held-out) data.

    Parameters
    ----------
    rule : AcceptanceRule
    metrics : mapping of str to (N,) array_like
        Metric columns (and ``ok``).
    correct : (N,) array_like of bool
        Whether each detection is correct (:func:`kvres_core.detection.metrics.is_correct`).
    detectable : (N,) array_like of bool, optional
        Whether the plate was truly visible and detectable in each image.
    """
    accepted = rule.accept(metrics)
    labels = _labels(correct, accepted.size, "correct")
    mask = None if detectable is None else _labels(detectable, accepted.size, "detectable")
    return _report(accepted, labels, mask)


def fit_acceptance(
    metrics: Mapping[str, npt.ArrayLike],
    correct: npt.ArrayLike,
    *,
    target_type1: float = 0.05,
    metric_names: Sequence[str] | None = None,
    fixed: Mapping[str, Threshold] | None = None,
    confidence: float | None = 0.9,
    guard_quantile: float = 0.005,
    n_candidates: int = 41,
    max_rounds: int = 10,
    name: str = "auto",
    version: int = 1,
    fitted_on: Mapping[str, Any] | None = None,
) -> AcceptanceRule:
    """Fit thresholds so that type I <= ``target_type1`` with the most correct detections kept.

    Parameters
    ----------
    metrics : mapping of str to (N,) array_like
        Training metric columns (and ``ok``).
    correct : (N,) array_like of bool
        Training labels.
    target_type1 : float
        In [0, 1).
    fixed : mapping of str to Threshold, optional
        Thresholds set rather than fitted: they apply throughout the fit (a row failing one is
        rejected from the start) and are part of the rule; their metrics are not fitted. For a
        limit that must stay loose whatever the training set says, such as the ray gap, which
        measures the calibration as well as the detection.
    confidence : float or None
        The training type I must meet the target with this confidence: its one-sided
        Clopper-Pearson upper bound at this level is held to ``target_type1``, so that the
        rule keeps to the target on new data rather than only on the training set. None holds
        the plain training rate to the target instead.
    guard_quantile : float
        Every metric's threshold is at least as tight as the one that rejects this fraction
        of the correct training detections (0 for none): a one-class guard against kinds of
        false detection the training set does not hold.
    metric_names : sequence of str, optional
        Metrics the rule may use; default those of :data:`DEFAULT_FIT_METRICS` present in
        ``metrics`` with at least one finite value.
    n_candidates : int
        Thresholds tried per metric: quantiles 0, 1/(n-1), ..., 1 of its finite values.
    max_rounds : int
        Bound on the loosening sweeps.
    name, version : str, int
        The configuration's identity.
    fitted_on : mapping, optional
        Extra provenance to store (data set name, seeds); the training counts and rates are
        added to it.

    Returns
    -------
    AcceptanceRule
        ``fitted_on`` holds ``n``, ``n_correct``, ``type1``, ``type2`` on the training data and
        ``feasible`` (False when no rule other than rejecting everything met the target).
    """
    _check_fit_arguments(target_type1, confidence, guard_quantile, n_candidates)
    fixed = dict(fixed or {})
    metric_names = _fit_metric_names(metrics, metric_names, fixed)
    columns = _table(metrics, [*metric_names, *fixed])
    n = next(iter(columns.values())).shape[0]
    labels = _labels(correct, n, "correct")
    base = _ok_column(metrics, n)
    for m, threshold in fixed.items():
        base &= threshold.passes(columns[m])

    # Guards: each metric starts at the threshold that rejects guard_quantile of the correct
    # training detections, so a detection unlike every correct one in some respect is
    # rejected even when the training set held no false detection of that kind.
    good = base & labels
    grids = {
        m: _Candidates.make(columns[m], METRIC_SENSE[m], base, good, n_candidates, guard_quantile)
        for m in metric_names
    }
    search = _Search(base, labels, confidence, grids, {m: g.floor for m, g in grids.items()})
    accepted = search.tighten(target_type1)
    accepted = search.loosen(accepted, target_type1, max_rounds)

    thresholds = {
        m: Threshold(METRIC_SENSE[m], float(grids[m].values[search.state[m] - 1]))
        for m in metric_names
        if search.state[m] > 0
    }
    thresholds.update(fixed)
    report = _report(accepted, labels, None)
    provenance = _provenance(fitted_on, report, search.type1(accepted), target_type1, confidence)
    provenance.update(
        metrics=list(metric_names), fixed={m: {t.sense: t.value} for m, t in fixed.items()}
    )
    return AcceptanceRule(name, version, float(target_type1), thresholds, provenance)


def _provenance(
    fitted_on: Mapping[str, Any] | None,
    report: AcceptanceReport,
    type1_bound: float,
    target_type1: float,
    confidence: float | None,
) -> dict[str, Any]:
    """``fitted_on`` with the training counts and rates."""
    provenance = dict(fitted_on or {})
    provenance.update(
        n=report.n,
        n_correct=report.n_correct,
        n_accepted=report.n_accepted,
        type1=report.type1,
        type1_bound=type1_bound,
        confidence=confidence,
        type2=report.type2,
        feasible=bool(report.n_accepted > 0 and type1_bound <= target_type1),
    )
    return provenance


def _check_fit_arguments(
    target_type1: float, confidence: float | None, guard_quantile: float, n_candidates: int
) -> None:
    if not 0.0 <= target_type1 < 1.0:
        raise ValueError(f"target_type1 must be in [0, 1), got {target_type1!r}")
    if confidence is not None and not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1) or None, got {confidence!r}")
    if not 0.0 <= guard_quantile < 0.5:
        raise ValueError(f"guard_quantile must be in [0, 0.5), got {guard_quantile!r}")
    if n_candidates < 2:
        raise ValueError(f"n_candidates must be at least 2, got {n_candidates!r}")


def _fit_metric_names(
    metrics: Mapping[str, npt.ArrayLike],
    metric_names: Sequence[str] | None,
    fixed: Mapping[str, Threshold],
) -> list[str]:
    """The metrics to fit: the given or default ones, less the fixed; checked against
    :data:`METRIC_SENSE`."""
    if metric_names is None:
        metric_names = [
            m
            for m in DEFAULT_FIT_METRICS
            if m in metrics and np.any(np.isfinite(np.asarray(metrics[m], dtype=np.float64)))
        ]
    unknown_fixed = [m for m in fixed if m not in METRIC_SENSE]
    if unknown_fixed:
        raise ValueError(
            f"fixed has unknown metrics {unknown_fixed!r}; known: {list(METRIC_SENSE)!r}"
        )
    wrong_sense = [m for m, t in fixed.items() if t.sense != METRIC_SENSE[m]]
    if wrong_sense:
        raise ValueError(
            f"fixed thresholds {wrong_sense!r} have the wrong sense; "
            f"expected {[METRIC_SENSE[m] for m in wrong_sense]!r}"
        )
    names = [m for m in metric_names if m not in fixed]
    unknown = [m for m in names if m not in METRIC_SENSE]
    if unknown:
        raise ValueError(
            f"metric_names has unknown metrics {unknown!r}; known: {list(METRIC_SENSE)!r}"
        )
    if not names:
        raise ValueError("metrics has no usable metric column")
    return names


@dataclass(frozen=True)
class _Candidates:
    """One metric's candidate thresholds, loose to tight, and which rows pass each.

    ``passes[c]`` are the rows passing candidate c, candidate 0 being no threshold (so
    ``passes[c]`` goes with ``values[c - 1]``); ``floor`` is the first candidate allowed, the
    guard's (0 without one).
    """

    values: FloatArray
    passes: BoolArray
    floor: int

    @staticmethod
    def make(
        values: FloatArray,
        sense: Sense,
        base: BoolArray,
        good: BoolArray,
        n_candidates: int,
        guard_quantile: float,
    ) -> _Candidates:
        finite = values[np.isfinite(values) & base]
        grid = (
            np.quantile(finite, np.linspace(0.0, 1.0, n_candidates)) if finite.size else np.zeros(0)
        )
        guard = None
        good_values = values[np.isfinite(values) & good]
        if guard_quantile > 0.0 and good_values.size:
            q = guard_quantile if sense == "min" else 1.0 - guard_quantile
            guard = float(np.quantile(good_values, q))
            grid = np.append(grid, guard)
        grid = np.unique(grid)
        # Candidates run from loose to tight: a minimum rises, a maximum falls.
        if sense == "max":
            grid = grid[::-1]
        floor = 0 if guard is None else int(np.flatnonzero(grid == guard)[0]) + 1
        rows = [np.ones(values.shape[0], dtype=bool)]
        rows += [Threshold(sense, float(v)).passes(values) for v in grid]
        return _Candidates(grid, np.array(rows), floor)


@dataclass
class _Search:
    """The threshold search: ``state[m]`` is the candidate chosen for metric m."""

    base: BoolArray
    labels: BoolArray
    confidence: float | None
    grids: Mapping[str, _Candidates]
    state: dict[str, int]

    def accepted_with(self, overrides: Mapping[str, int]) -> BoolArray:
        out = self.base.copy()
        for m, grid in self.grids.items():
            out &= grid.passes[overrides.get(m, self.state[m])]
        return out

    def type1(self, accepted: BoolArray) -> float:
        count = int(np.sum(accepted))
        if not count:
            return 0.0
        false = int(np.sum(accepted & ~self.labels))
        if self.confidence is None:
            return false / count
        # One-sided Clopper-Pearson upper bound of the false-positive rate.
        return (
            1.0
            if false == count
            else float(stats.beta.ppf(self.confidence, false + 1, count - false))
        )

    def tighten(self, target_type1: float) -> BoolArray:
        """Phase 1: tighten, each time the move removing the most false positives per true
        one lost, until type I meets the target or no move removes a false positive."""
        labels = self.labels
        accepted = self.accepted_with({})
        while self.type1(accepted) > target_type1:
            best: tuple[float, int, str, int] | None = None
            fp_now = int(np.sum(accepted & ~labels))
            tp_now = int(np.sum(accepted & labels))
            for m, grid in self.grids.items():
                for c in range(self.state[m] + 1, grid.passes.shape[0]):
                    trial = accepted & grid.passes[c]
                    fp_removed = fp_now - int(np.sum(trial & ~labels))
                    if fp_removed <= 0:
                        continue
                    tp_removed = tp_now - int(np.sum(trial & labels))
                    key = (fp_removed / (tp_removed + 1.0), fp_removed, m, c)
                    if best is None or key[:2] > best[:2]:
                        best = key
            if best is None:
                break
            self.state[best[2]] = best[3]
            accepted = self.accepted_with({})
        return accepted

    def loosen(self, accepted: BoolArray, target_type1: float, max_rounds: int) -> BoolArray:
        """Phase 2: loosen each threshold as far as the target allows, keeping the most true
        ones, for at most ``max_rounds`` sweeps."""
        for _ in range(max_rounds):
            changed = False
            for m, grid in self.grids.items():
                current_tp = int(np.sum(accepted & self.labels))
                for c in range(grid.floor, grid.passes.shape[0]):  # loosest first
                    if c >= self.state[m]:
                        break
                    trial = self.accepted_with({m: c})
                    if (
                        self.type1(trial) <= target_type1
                        and int(np.sum(trial & self.labels)) >= current_tp
                    ):
                        self.state[m] = c
                        accepted = trial
                        changed = True
                        break
            if not changed:
                break
        return accepted


# --- JSON configuration ---------------------------------------------------------------------


def rule_to_dict(rule: AcceptanceRule) -> dict[str, Any]:
    """The JSON form: ``{"format", "name", "version", "target_type1", "thresholds":
    {metric: {"max" | "min": value}}, "fitted_on": {...}}``."""
    return {
        "format": FORMAT,
        "name": rule.name,
        "version": rule.version,
        "target_type1": rule.target_type1,
        "thresholds": {m: {t.sense: t.value} for m, t in rule.thresholds.items()},
        "fitted_on": dict(rule.fitted_on),
    }


def rule_from_dict(data: object, *, source: str = "acceptance rule") -> AcceptanceRule:
    """Parse :func:`rule_to_dict`'s form; :class:`ConfigurationError` naming the field."""
    if not isinstance(data, Mapping):
        raise ConfigurationError(f"{source}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise ConfigurationError(f"{source}: format is {data.get('format')!r}, expected {FORMAT!r}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigurationError(f"{source}: name is {name!r}, expected a non-empty string")
    version = data.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ConfigurationError(f"{source}: version is {version!r}, expected a positive integer")
    target = data.get("target_type1")
    if isinstance(target, bool) or not isinstance(target, int | float) or not 0 <= target < 1:
        raise ConfigurationError(
            f"{source}: target_type1 is {target!r}, expected a number in [0, 1)"
        )
    raw = data.get("thresholds")
    if not isinstance(raw, Mapping):
        raise ConfigurationError(f"{source}: thresholds is {raw!r}, expected an object")
    thresholds: dict[str, Threshold] = {}
    for metric, entry in raw.items():
        if metric not in METRIC_SENSE:
            raise ConfigurationError(
                f"{source}: thresholds.{metric} is not a known metric; "
                f"known: {list(METRIC_SENSE)!r}"
            )
        expected = METRIC_SENSE[metric]
        value = entry.get(expected) if isinstance(entry, Mapping) and len(entry) == 1 else None
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ConfigurationError(
                f"{source}: thresholds.{metric} is {entry!r}, expected {{{expected!r}: a number}}"
            )
        thresholds[metric] = Threshold(expected, float(value))
    fitted_on = data.get("fitted_on", {})
    if not isinstance(fitted_on, Mapping):
        raise ConfigurationError(f"{source}: fitted_on is {fitted_on!r}, expected an object")
    return AcceptanceRule(name, version, float(target), thresholds, dict(fitted_on))


def write_rule(rule: AcceptanceRule, path: str | Path) -> None:
    """Write the rule as indented JSON."""
    Path(path).write_text(json.dumps(rule_to_dict(rule), indent=2) + "\n", encoding="utf-8")


def read_rule(path: str | Path) -> AcceptanceRule:
    """Read a rule written by :func:`write_rule`."""
    p = Path(path)
    return _parse_rule(p.read_text(encoding="utf-8"), source=p.name)


@functools.cache
def default_rule(name: str = DEFAULT_RULE_NAME) -> AcceptanceRule:
    """The acceptance rule shipped as ``kvres_core/data/acceptance/NAME.json``.

    Raises :class:`ConfigurationError` when it is not shipped or does not parse.
    """
    files = resources.files("kvres_core") / "data" / "acceptance" / f"{name}.json"
    try:
        text = files.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigurationError(
            f"acceptance rule {name!r} is not shipped (no data/acceptance/{name}.json)"
        ) from None
    return _parse_rule(text, source=f"{name}.json")


def _parse_rule(text: str, *, source: str) -> AcceptanceRule:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigurationError(f"{source} line {exc.lineno}: not valid JSON ({exc.msg})") from exc
    return rule_from_dict(data, source=source)
