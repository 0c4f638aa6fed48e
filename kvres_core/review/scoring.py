"""Scoring the automatic detector against reviewers, and the reviewers against each other.

Vocabulary. A reviewer's verdict on a detection is ``"found"`` (found correctly),
``"not_found"`` or ``"unsure"``; the detector's automatic verdict is ``"accepted"``,
``"rejected"`` or None (not detected). One :class:`ScoreRecord` per detection holds
``(data_set, pose_id, auto_verdict, verdicts)`` with ``verdicts`` a ``{reviewer: verdict}`` map.

Consensus rule (:func:`consensus`): the majority of the *decisive* verdicts (found / not_found);
``unsure`` is ignored; a tie, or no decisive verdict, leaves the detection *undecided*; no
verdict at all leaves it *unreviewed*.

>>> records = [("sol100", 1, "accepted", {"ann": "found", "bob": "found"}),
...            ("sol100", 2, "accepted", {"ann": "not_found", "bob": "unsure"}),
...            ("sol100", 3, "rejected", {"ann": "found", "bob": "not_found"})]
>>> row = score_tables(records).total
>>> (row.true_positives, row.false_positives, row.false_negatives, row.undecided)
(1, 1, 0, 1)
>>> round(row.false_positive_rate, 3)
0.5

References
----------
.. [1] Cohen, J. (1960). A coefficient of agreement for nominal scales. Educ. Psychol. Meas. 20.
.. [2] Fleiss, J. L., Cohen, J., Everitt, B. S. (1969). Large sample standard errors of kappa and
   weighted kappa. Psychol. Bull. 72(5); Fleiss, Levin, Paik (2003), Statistical Methods for
   Rates and Proportions, 3rd ed., eq. (18.15).
.. [3] Fleiss, J. L. (1971). Measuring nominal scale agreement among many raters. Psychol. Bull.
   76(5).
.. [4] Gwet, K. L. (2014). Handbook of Inter-Rater Reliability, 4th ed., ch. 2 (Fleiss' kappa
   with a varying number of raters per subject).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import stats

from kvres_core._types import FloatArray

__all__ = [
    "AUTO_VERDICTS",
    "REVIEWER_VERDICTS",
    "AgreementMatrix",
    "Disagreement",
    "KappaResult",
    "ScoreRecord",
    "ScoreRow",
    "ScoreTable",
    "agreement_matrix",
    "cohen_kappa",
    "consensus",
    "disagreements",
    "fleiss_kappa",
    "rating_counts",
    "reviewer_names",
    "score_tables",
]


REVIEWER_VERDICTS = ("found", "not_found", "unsure")
"""A reviewer's verdicts; the first two are *decisive*."""
AUTO_VERDICTS = ("accepted", "rejected")
"""The detector's verdicts (or None when the fiducial was not detected)."""


class ScoreRecord(NamedTuple):
    """One detection: its data set, pose, automatic verdict and reviewers' verdicts."""

    data_set: str
    pose_id: Hashable
    auto_verdict: str | None
    verdicts: Mapping[str, str]


def _as_records(records: Iterable[Sequence[object]]) -> list[ScoreRecord]:
    out: list[ScoreRecord] = []
    seen: set[tuple[str, Hashable]] = set()
    for k, rec in enumerate(records):
        if len(rec) != 4:
            raise ValueError(f"records[{k}] must be (data_set, pose_id, auto_verdict, verdicts)")
        data_set, pose_id, auto, verdicts = rec
        if not isinstance(data_set, str):
            raise ValueError(f"records[{k}].data_set must be a str, got {data_set!r}")
        if auto is not None and auto not in AUTO_VERDICTS:
            raise ValueError(
                f"records[{k}].auto_verdict is {auto!r}, expected 'accepted', 'rejected' or None"
            )
        if not isinstance(verdicts, Mapping):
            raise ValueError(f"records[{k}].verdicts must be a {{reviewer: verdict}} mapping")
        for name, v in verdicts.items():
            if v not in REVIEWER_VERDICTS:
                raise ValueError(
                    f"records[{k}].verdicts[{name!r}] is {v!r}, expected one of {REVIEWER_VERDICTS}"
                )
        key = (data_set, pose_id)
        if key in seen:
            raise ValueError(f"records[{k}] repeats data_set {data_set!r} pose_id {pose_id!r}")
        seen.add(key)
        out.append(ScoreRecord(data_set, pose_id, auto, dict(verdicts)))
    return out


def consensus(verdicts: Iterable[str]) -> str | None:
    """The majority of the decisive verdicts: ``"found"``, ``"not_found"`` or None (undecided).

    ``unsure`` is ignored; a tie or no decisive verdict gives None.

    >>> consensus(["found", "not_found", "found", "unsure"])
    'found'
    >>> consensus(["found", "not_found"]) is None
    True
    """
    counts = Counter(v for v in verdicts if v != "unsure")
    n_found, n_not = counts["found"], counts["not_found"]
    if n_found == n_not:
        return None
    return "found" if n_found > n_not else "not_found"


def reviewer_names(records: Iterable[Sequence[object]]) -> tuple[str, ...]:
    """Every reviewer who gave a verdict in ``records``, sorted."""
    return tuple(sorted({name for r in _as_records(records) for name in r.verdicts}))


# --- Tables 1 and 2 ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ScoreRow:
    """One row of KVRes Tables 1 and 2 (one data set, or the total).

    Attributes
    ----------
    data_set : str
    poses : int
        Detections (records) in the data set.
    found_automatic : int
        Automatic verdict ``accepted``.
    found_manual : int
        Reviewers' verdict (consensus, or the one reviewer's) ``found``.
    true_positives, false_positives : int
        Accepted and found / accepted and not found.
    false_negatives, true_negatives : int
        Rejected or not detected, and found / and not found.
    undecided : int
        Reviewed but with no decisive verdict (a tie or only ``unsure``); not in TP/FP/FN/TN.
    unreviewed : int
        No verdict at all (from anyone, or from the one reviewer); not in TP/FP/FN/TN.
    false_positive_rate : float
        Table 2: FP / found automatic; NaN when nothing was accepted.
    one_minus_false_positive_rate : float
        Table 1: 1 - false_positive_rate.
    """

    data_set: str
    poses: int
    found_automatic: int
    found_manual: int
    true_positives: int
    true_negatives: int
    false_positives: int
    false_negatives: int
    undecided: int
    unreviewed: int
    false_positive_rate: float
    one_minus_false_positive_rate: float


@dataclass(frozen=True)
class ScoreTable:
    """Tables 1 and 2 by data set (sorted by name) and in total, for one way of judging."""

    reviewer: str | None
    rows: tuple[ScoreRow, ...]
    total: ScoreRow


def _row(data_set: str, c: Counter[str]) -> ScoreRow:
    fp_rate = c["fp"] / c["found_automatic"] if c["found_automatic"] else float("nan")
    return ScoreRow(
        data_set=data_set,
        poses=c["poses"],
        found_automatic=c["found_automatic"],
        found_manual=c["found_manual"],
        true_positives=c["tp"],
        true_negatives=c["tn"],
        false_positives=c["fp"],
        false_negatives=c["fn"],
        undecided=c["undecided"],
        unreviewed=c["unreviewed"],
        false_positive_rate=fp_rate,
        one_minus_false_positive_rate=1.0 - fp_rate,
    )


def score_tables(
    records: Iterable[Sequence[object]],
    *,
    reviewer: str | None = None,
    truth: Mapping[Hashable, str] | None = None,
    unreviewed: Mapping[str, tuple[int, int]] | None = None,
) -> ScoreTable:
    """KVRes Tables 1 and 2 per data set, by consensus or by one reviewer.

    Parameters
    ----------
    records : iterable of (data_set, pose_id, auto_verdict, {reviewer: verdict})
        One per detection; ``(data_set, pose_id)`` must be unique.
    reviewer : str, optional
        Judge by this reviewer's verdict only; by default by :func:`consensus`.
    truth : mapping of pose_id to ``"found"`` or ``"not_found"``, optional
        A settled manual verdict (a lead's adjudication) that replaces the consensus of those
        detections; not used with ``reviewer``.
    unreviewed : mapping of data set to ``(detections, accepted)``, optional
        Detections nobody reviewed nor adjudicated, counted per data set instead of listed in
        ``records`` (they only add to poses, found automatic and unreviewed): the same tables as
        with one record each, for a fraction of the work on a large mission.

    Returns
    -------
    ScoreTable

    Notes
    -----
    With ``manual`` the judgement (consensus or the reviewer's verdict):

    - found automatic = #{auto = accepted}; found manual = #{manual = found};
    - TP = #{accepted, found}, FP = #{accepted, not_found},
      FN = #{rejected or None, found}, TN = #{rejected or None, not_found};
    - undecided = #{reviewed, manual undecided}, unreviewed = #{no verdict}; both are left out
      of TP/FP/FN/TN, so TP + FP + FN + TN + undecided + unreviewed = poses;
    - false-positive rate = FP / found automatic (Table 2), and Table 1 shows 1 - that rate.
      Accepted detections that are undecided or unreviewed count in the denominator.
    """
    counts: dict[str, Counter[str]] = {}
    for data_set, (n, n_accepted) in (unreviewed or {}).items():
        if not 0 <= n_accepted <= n:
            raise ValueError(
                f"unreviewed[{data_set!r}] must be (detections, accepted) with 0 <= accepted <= "
                f"detections, got {(n, n_accepted)!r}"
            )
        counts[data_set] = Counter(poses=n, found_automatic=n_accepted, unreviewed=n)
    for r in _as_records(records):
        c = counts.setdefault(r.data_set, Counter())
        given = list(r.verdicts.values()) if reviewer is None else []
        if reviewer is not None and reviewer in r.verdicts:
            given = [r.verdicts[reviewer]]
        manual = consensus(given)
        if reviewer is None and truth is not None and r.pose_id in truth:
            manual = truth[r.pose_id]
            given = given or [manual]
        accepted = r.auto_verdict == "accepted"
        c["poses"] += 1
        c["found_automatic"] += accepted
        c["found_manual"] += manual == "found"
        if not given:
            c["unreviewed"] += 1
        elif manual is None:
            c["undecided"] += 1
        else:
            c[("t" if accepted == (manual == "found") else "f") + ("p" if accepted else "n")] += 1
    total: Counter[str] = Counter()
    for c in counts.values():
        total.update(c)
    rows = tuple(_row(name, counts[name]) for name in sorted(counts))
    return ScoreTable(reviewer, rows, _row("total", total))


# --- Agreement ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class KappaResult:
    """A kappa with its confidence interval.

    Attributes
    ----------
    kappa, low, high : float
        The estimate and its ``confidence`` interval, clipped to [-1, 1]; NaN when undefined.
    n_items : int
        Items the estimate is computed on.
    observed_agreement, expected_agreement : float
        P_o and P_e of kappa = (P_o - P_e) / (1 - P_e).
    se : float
        Standard error (analytic, or the standard deviation of the bootstrap estimates).
    method : str
        ``"analytic"`` or ``"bootstrap"``.
    confidence : float
    reason : str or None
        Why kappa is NaN (None when it is defined).
    """

    kappa: float
    low: float
    high: float
    n_items: int
    observed_agreement: float
    expected_agreement: float
    se: float
    method: str
    confidence: float
    reason: str | None = None

    @property
    def ok(self) -> bool:
        """True when kappa is defined."""
        return self.reason is None


def _undefined(n: int, p_o: float, p_e: float, method: str, conf: float, why: str) -> KappaResult:
    nan = float("nan")
    return KappaResult(nan, nan, nan, n, p_o, p_e, nan, method, conf, why)


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")


def _pairs(
    ratings_a: Mapping[Hashable, Hashable | None] | Sequence[Hashable | None],
    ratings_b: Mapping[Hashable, Hashable | None] | Sequence[Hashable | None],
) -> list[tuple[Hashable, Hashable]]:
    if isinstance(ratings_a, Mapping) and isinstance(ratings_b, Mapping):
        keys = [k for k in ratings_a if k in ratings_b]
        pairs = [(ratings_a[k], ratings_b[k]) for k in keys]
    elif isinstance(ratings_a, Mapping | str) or isinstance(ratings_b, Mapping | str):
        raise ValueError("ratings_a and ratings_b must both be mappings or both be sequences")
    elif len(ratings_a) != len(ratings_b):
        raise ValueError(
            f"ratings_a and ratings_b must have the same length, got {len(ratings_a)} "
            f"and {len(ratings_b)}"
        )
    else:
        pairs = list(zip(ratings_a, ratings_b, strict=True))
    return [(a, b) for a, b in pairs if a is not None and b is not None]


def cohen_kappa(
    ratings_a: Mapping[Hashable, Hashable | None] | Sequence[Hashable | None],
    ratings_b: Mapping[Hashable, Hashable | None] | Sequence[Hashable | None],
    *,
    categories: Sequence[Hashable] | None = None,
    confidence: float = 0.95,
) -> KappaResult:
    """Cohen's kappa of two raters on the items both rated, with an analytic interval.

    Parameters
    ----------
    ratings_a, ratings_b : mapping {item: category} or equal-length sequences of categories
        None means "not rated"; with mappings the items are the common keys.
    categories : sequence, optional
        The category labels (default: those seen, sorted by their text).
    confidence : float

    Notes
    -----
    With p_ij the share of items rated i by A and j by B, p_i. and p_.j its margins,
    P_o = Σ p_ii, P_e = Σ p_i. p_.i, kappa = (P_o - P_e) / (1 - P_e) [1]_. The interval is
    kappa ± z se with the large-sample (non-null) variance of [2]_::

        var = ( Σ_i p_ii [1 - (p_i. + p_.i)(1 - kappa)]²
              + (1 - kappa)² Σ_{i≠j} p_ij (p_.i + p_j.)²
              - [kappa - P_e (1 - kappa)]² ) / (n (1 - P_e)²)

    Kappa is NaN (with a ``reason``) without items or when every rating is one category.
    """
    _check_confidence(confidence)
    pairs = _pairs(ratings_a, ratings_b)
    labels = _categories([v for p in pairs for v in p], categories)
    n = len(pairs)
    if n == 0:
        return _undefined(0, np.nan, np.nan, "analytic", confidence, "no item rated by both")
    index = {c: i for i, c in enumerate(labels)}
    table = np.zeros((len(labels), len(labels)))
    np.add.at(table, ([index[a] for a, _ in pairs], [index[b] for _, b in pairs]), 1.0)
    p = table / n
    row, col = p.sum(axis=1), p.sum(axis=0)
    p_o, p_e = float(np.trace(p)), float(row @ col)
    if p_e >= 1.0 - 1e-12:
        why = f"all ratings are {pairs[0][0]!r}; kappa is undefined for one category"
        return _undefined(n, p_o, p_e, "analytic", confidence, why)
    kappa = (p_o - p_e) / (1.0 - p_e)
    # Fleiss, Cohen & Everitt (1969); Fleiss, Levin & Paik (2003) eq. (18.15)
    diag = np.diag(p) * (1.0 - (row + col) * (1.0 - kappa)) ** 2
    off = p * (col[:, None] + row[None, :]) ** 2
    np.fill_diagonal(off, 0.0)
    var = (diag.sum() + (1 - kappa) ** 2 * off.sum() - (kappa - p_e * (1 - kappa)) ** 2) / (
        n * (1.0 - p_e) ** 2
    )
    se = float(np.sqrt(max(var, 0.0)))
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    low, high = (float(np.clip(kappa + s * z * se, -1.0, 1.0)) for s in (-1, 1))
    return KappaResult(kappa, low, high, n, p_o, p_e, se, "analytic", confidence)


def _categories(seen: Sequence[Hashable], categories: Sequence[Hashable] | None) -> list[Hashable]:
    if categories is None:
        return sorted(set(seen), key=str)
    labels = list(categories)
    unknown = set(seen) - set(labels)
    if unknown:
        raise ValueError(f"ratings hold {sorted(unknown, key=str)!r}, not in categories {labels!r}")
    return labels


def _fleiss_parts(counts: FloatArray) -> tuple[FloatArray, FloatArray]:
    """P̄_o and P̄_e over the last-but-one axis of counts (..., M, K), every r_i >= 2."""
    r = counts.sum(axis=-1)
    p_i = (counts * (counts - 1)).sum(axis=-1) / (r * (r - 1))  # Fleiss (1971) eq. (2)
    p_j = (counts / r[..., None]).mean(axis=-2)  # Gwet (2014): mean of per-item shares
    return p_i.mean(axis=-1), (p_j**2).sum(axis=-1)


def _fleiss_bootstrap(table: FloatArray, n_boot: int, rng: np.random.Generator) -> FloatArray:
    """Kappa of ``n_boot`` resamples of the items of ``table`` (M, K), undefined ones dropped.

    Kappa depends on an item only through its row of counts, and reviews give few distinct rows
    (a few dozen among 10^5 items), so a resample of M items with replacement is drawn as how
    many times each distinct row comes: a multinomial of M draws over the rows' shares, the same
    distribution as resampling the items themselves, at a cost that does not grow with M.
    """
    if n_boot == 0:
        return np.empty(0)
    rows, times = np.unique(table, axis=0, return_counts=True)
    m = int(times.sum())
    r = rows.sum(axis=1)
    p_row = (rows * (rows - 1)).sum(axis=1) / (r * (r - 1))  # Fleiss (1971) eq. (2)
    share = rows / r[:, None]
    weights = rng.multinomial(m, times / m, size=n_boot).astype(np.float64)  # (B, U)
    b_o = weights @ p_row / m
    b_e = ((weights @ share / m) ** 2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappas = np.where(b_e < 1.0 - 1e-12, (b_o - b_e) / (1.0 - b_e), np.nan)
    return kappas[np.isfinite(kappas)]


def fleiss_kappa(
    counts: npt.ArrayLike, *, confidence: float = 0.95, n_boot: int = 2000, seed: int = 0
) -> KappaResult:
    """Fleiss' kappa of many raters, with a seeded bootstrap interval over items.

    Parameters
    ----------
    counts : (N, K) array of non-negative integers
        counts[i, j] raters put item i in category j (see :func:`rating_counts`). Items rated
        by fewer than two raters are left out.
    confidence : float
    n_boot : int
        Bootstrap resamples of the items (percentile interval; 0 for none).
    seed : int
        Seed of the resampling.

    Notes
    -----
    With r_i the raters of item i (M items with r_i >= 2) [3]_, [4]_::

        P_i = Σ_j n_ij (n_ij - 1) / (r_i (r_i - 1)),   P̄_o = mean_i P_i
        p_j = mean_i n_ij / r_i,                         P̄_e = Σ_j p_j²
        kappa = (P̄_o - P̄_e) / (1 - P̄_e)

    When every r_i is the same this is Fleiss (1971) exactly (p_j = Σ_i n_ij / (N r)); with
    varying r_i it is Gwet's (2014) generalisation. Fleiss' (1971) variance holds only under
    kappa = 0, so the interval is the percentile bootstrap over items, and ``se`` the standard
    deviation of the bootstrap estimates (resamples where kappa is undefined are dropped).
    Kappa is NaN (with a ``reason``) without items or when every rating is one category.
    """
    _check_confidence(confidence)
    if n_boot < 0:
        raise ValueError(f"n_boot must be >= 0, got {n_boot!r}")
    table = np.asarray(counts, dtype=np.float64)
    if table.ndim != 2 or not np.all(np.isfinite(table)) or np.any(table < 0):
        raise ValueError(f"counts must be an (N, K) array of non-negative counts, got {table!r}")
    if np.any(table != np.round(table)):
        raise ValueError("counts must hold whole numbers of raters")
    table = table[table.sum(axis=1) >= 2]
    m = table.shape[0]
    method = "bootstrap"
    if m == 0:
        return _undefined(0, np.nan, np.nan, method, confidence, "no item rated by two raters")
    p_o, p_e = (float(x) for x in _fleiss_parts(table))
    if p_e >= 1.0 - 1e-12:
        why = "all ratings are in one category; kappa is undefined"
        return _undefined(m, p_o, p_e, method, confidence, why)
    kappa = (p_o - p_e) / (1.0 - p_e)
    kappas = _fleiss_bootstrap(table, n_boot, np.random.default_rng(seed))
    if kappas.size < 2:
        nan = float("nan")
        return KappaResult(kappa, nan, nan, m, p_o, p_e, nan, method, confidence)
    low, high = np.quantile(kappas, [0.5 - confidence / 2, 0.5 + confidence / 2])
    se = float(np.std(kappas, ddof=1))
    return KappaResult(kappa, float(low), float(high), m, p_o, p_e, se, method, confidence)


def rating_counts(
    records: Iterable[Sequence[object]], *, categories: Sequence[str] = REVIEWER_VERDICTS
) -> npt.NDArray[np.int64]:
    """The (N, K) table of :func:`fleiss_kappa`: per record, the reviewers per verdict."""
    recs = _as_records(records)
    index = {c: i for i, c in enumerate(categories)}
    table = np.zeros((len(recs), len(index)), dtype=np.int64)
    for i, r in enumerate(recs):
        for v in r.verdicts.values():
            if v in index:
                table[i, index[v]] += 1
    return table


@dataclass(frozen=True)
class AgreementMatrix:
    """Cohen's kappa for each pair of reviewers and Fleiss' kappa for all of them.

    ``kappa[a, b]`` is ``pairs[(reviewers[a], reviewers[b])].kappa`` for a < b, the same for
    b > a, and NaN on the diagonal.
    """

    reviewers: tuple[str, ...]
    kappa: FloatArray
    pairs: dict[tuple[str, str], KappaResult]
    overall: KappaResult


def agreement_matrix(
    records: Iterable[Sequence[object]],
    *,
    categories: Sequence[str] = REVIEWER_VERDICTS,
    confidence: float = 0.95,
    n_boot: int = 2000,
    seed: int = 0,
) -> AgreementMatrix:
    """Inter-reviewer agreement over ``records`` (``unsure`` is a category by default).

    Each pair is scored by :func:`cohen_kappa` on the detections both reviewed, the whole panel
    by :func:`fleiss_kappa` on those reviewed by at least two; verdicts outside ``categories``
    are left out (pass ``categories=("found", "not_found")`` to score decisive verdicts only).
    """
    recs = _as_records(records)
    names = tuple(sorted({n for r in recs for n in r.verdicts}))
    keep = set(categories)
    by_reviewer: dict[str, dict[Hashable, Hashable | None]] = {
        n: {(r.data_set, r.pose_id): r.verdicts[n] for r in recs if r.verdicts.get(n) in keep}
        for n in names
    }
    kappa = np.full((len(names), len(names)), np.nan)
    pairs: dict[tuple[str, str], KappaResult] = {}
    for a, name_a in enumerate(names):
        for b in range(a + 1, len(names)):
            res = cohen_kappa(
                by_reviewer[name_a],
                by_reviewer[names[b]],
                categories=list(categories),
                confidence=confidence,
            )
            pairs[(name_a, names[b])] = res
            kappa[a, b] = kappa[b, a] = res.kappa
    overall = fleiss_kappa(
        rating_counts(recs, categories=categories),
        confidence=confidence,
        n_boot=n_boot,
        seed=seed,
    )
    return AgreementMatrix(names, kappa, pairs, overall)


# --- Adjudication ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Disagreement:
    """A detection whose decisive verdicts differ.

    ``contest`` is the minority's share of the decisive verdicts, 0.5 for an even split.
    """

    data_set: str
    pose_id: Hashable
    auto_verdict: str | None
    verdicts: dict[str, str]
    n_found: int
    n_not_found: int
    n_unsure: int
    consensus: str | None
    contest: float


def disagreements(records: Iterable[Sequence[object]]) -> list[Disagreement]:
    """The detections with both ``found`` and ``not_found`` verdicts, most contested first.

    Ordered by ``contest`` (even splits first), then by more decisive verdicts, then by data set
    and pose.
    """
    out = []
    for r in _as_records(records):
        c = Counter(r.verdicts.values())
        n_f, n_n = c["found"], c["not_found"]
        if n_f and n_n:
            contest = min(n_f, n_n) / (n_f + n_n)
            cons = consensus(r.verdicts.values())
            out.append(
                Disagreement(
                    r.data_set, r.pose_id, r.auto_verdict, dict(r.verdicts), n_f, n_n,
                    c["unsure"], cons, contest,
                )
            )  # fmt: skip
    out.sort(key=lambda d: (-d.contest, -(d.n_found + d.n_not_found), d.data_set, str(d.pose_id)))
    return out
