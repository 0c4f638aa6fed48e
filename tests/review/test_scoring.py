"""Tests of kvres_core.review.scoring: Tables 1 and 2, consensus, Cohen's and Fleiss' kappa."""

from __future__ import annotations

import math
from collections.abc import Hashable

import numpy as np
import pytest

from kvres_core.review import scoring
from kvres_core.review.scoring import (
    agreement_matrix,
    cohen_kappa,
    consensus,
    disagreements,
    fleiss_kappa,
    rating_counts,
    reviewer_names,
    score_tables,
)


def expand(table: list[list[int]]) -> tuple[list[int], list[int]]:
    """Two raters' label lists from their (K, K) agreement table."""
    a: list[int] = []
    b: list[int] = []
    for i, row in enumerate(table):
        for j, n in enumerate(row):
            a += [i] * n
            b += [j] * n
    return a, b


# Fleiss (1971), Table 1: 30 patients, 6 psychiatrists, 5 diagnoses (depression, personality
# disorder, schizophrenia, neurosis, other); published P̄ = 0.556, P̄e = 0.220, kappa = 0.430.
FLEISS_1971 = [
    [0, 0, 0, 6, 0], [0, 3, 0, 0, 3], [0, 1, 4, 0, 1], [0, 0, 0, 0, 6], [0, 3, 0, 3, 0],
    [2, 0, 4, 0, 0], [0, 0, 4, 0, 2], [2, 0, 3, 1, 0], [2, 0, 0, 4, 0], [0, 0, 0, 0, 6],
    [1, 0, 0, 5, 0], [1, 1, 0, 4, 0], [0, 3, 3, 0, 0], [1, 0, 0, 5, 0], [0, 2, 0, 3, 1],
    [0, 0, 5, 0, 1], [3, 0, 0, 1, 2], [5, 1, 0, 0, 0], [0, 2, 0, 4, 0], [1, 0, 2, 0, 3],
    [0, 0, 0, 0, 6], [0, 1, 0, 5, 0], [0, 2, 0, 1, 3], [2, 0, 0, 4, 0], [1, 0, 0, 4, 1],
    [0, 5, 0, 1, 0], [4, 0, 0, 0, 2], [0, 2, 0, 4, 0], [1, 0, 5, 0, 0], [0, 0, 0, 0, 6],
]  # fmt: skip

# The worked example of Wikipedia's "Fleiss' kappa": 10 items, 14 raters, 5 categories;
# published P̄ = 0.378, P̄e = 0.213, kappa = 0.210.
WIKIPEDIA_FLEISS = [
    [0, 0, 0, 0, 14], [0, 2, 6, 4, 2], [0, 0, 3, 5, 6], [0, 3, 9, 2, 0], [2, 2, 8, 1, 1],
    [7, 7, 0, 0, 0], [3, 2, 6, 3, 0], [2, 5, 3, 2, 2], [6, 5, 2, 1, 0], [0, 2, 2, 3, 7],
]  # fmt: skip


def test_exported_members_exist() -> None:
    assert sorted(scoring.__all__) == sorted(set(scoring.__all__))
    for name in scoring.__all__:
        assert hasattr(scoring, name), name


# --- consensus and tables ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("verdicts", "expected"),
    [
        (["found"], "found"),
        (["found", "found", "not_found"], "found"),
        (["not_found", "unsure", "unsure"], "not_found"),
        (["found", "not_found"], None),
        (["found", "not_found", "unsure"], None),
        (["unsure", "unsure"], None),
        ([], None),
    ],
)
def test_consensus_is_majority_of_decisive_verdicts(
    verdicts: list[str], expected: str | None
) -> None:
    assert consensus(verdicts) == expected


RECORDS = [
    # data set A: 6 detections
    ("A", 1, "accepted", {"ann": "found", "bob": "found", "cy": "found"}),  # TP
    ("A", 2, "accepted", {"ann": "not_found", "bob": "not_found", "cy": "found"}),  # FP
    ("A", 3, "rejected", {"ann": "found", "bob": "found"}),  # FN
    ("A", 4, None, {"ann": "not_found"}),  # TN (not detected)
    ("A", 5, "accepted", {"ann": "found", "bob": "not_found"}),  # undecided: tie
    ("A", 6, "accepted", {}),  # unreviewed
    # data set B: 3 detections
    ("B", "p1", "accepted", {"ann": "unsure", "bob": "unsure"}),  # undecided: all unsure
    ("B", "p2", "rejected", {"bob": "not_found", "cy": "unsure"}),  # TN
    ("B", "p3", "accepted", {"ann": "found", "cy": "found"}),  # TP
]


def test_score_tables_by_consensus_counts_each_cell() -> None:
    table = score_tables(RECORDS)
    assert table.reviewer is None
    a, b = table.rows
    assert (a.data_set, a.poses, a.found_automatic, a.found_manual) == ("A", 6, 4, 2)
    assert (a.true_positives, a.false_positives, a.false_negatives, a.true_negatives) == (
        1,
        1,
        1,
        1,
    )
    assert (a.undecided, a.unreviewed) == (1, 1)
    assert a.false_positive_rate == pytest.approx(1 / 4)
    assert a.one_minus_false_positive_rate == pytest.approx(3 / 4)
    assert (b.poses, b.found_automatic, b.found_manual) == (3, 2, 1)
    assert (b.true_positives, b.false_positives, b.false_negatives, b.true_negatives) == (
        1,
        0,
        0,
        1,
    )
    assert (b.undecided, b.unreviewed) == (1, 0)
    assert b.false_positive_rate == 0.0
    total = table.total
    assert (total.data_set, total.poses, total.found_automatic, total.found_manual) == (
        "total", 9, 6, 3
    )  # fmt: skip
    assert (total.true_positives, total.false_positives) == (2, 1)
    assert (total.false_negatives, total.true_negatives) == (1, 2)
    assert total.false_positive_rate == pytest.approx(1 / 6)
    for row in (a, b, total):
        parts = (row.true_positives, row.false_positives, row.false_negatives, row.true_negatives)
        assert sum(parts) + row.undecided + row.unreviewed == row.poses


def test_score_tables_per_reviewer_uses_only_their_verdicts() -> None:
    cy = score_tables(RECORDS, reviewer="cy")
    assert cy.reviewer == "cy"
    a, b = cy.rows
    # cy: A1 found (TP), A2 found (TP); nothing else in A
    assert (a.true_positives, a.false_positives, a.unreviewed, a.found_manual) == (2, 0, 4, 2)
    # cy in B: p2 unsure (undecided), p3 found (TP), p1 not rated
    assert (b.true_positives, b.undecided, b.unreviewed) == (1, 1, 1)
    bob = score_tables(RECORDS, reviewer="bob").total
    assert (bob.true_positives, bob.false_positives, bob.false_negatives) == (1, 2, 1)
    assert (bob.true_negatives, bob.undecided, bob.unreviewed) == (1, 1, 3)
    nobody = score_tables(RECORDS, reviewer="zed").total
    assert nobody.unreviewed == 9 and nobody.found_manual == 0


def test_score_tables_of_nothing_has_a_nan_rate() -> None:
    table = score_tables([])
    assert table.rows == ()
    assert table.total.poses == 0
    assert math.isnan(table.total.false_positive_rate)


@pytest.mark.parametrize(
    ("record", "message"),
    [
        (("A", 1, "yes", {}), r"records\[0\].auto_verdict is 'yes'"),
        (("A", 1, None, {"ann": "maybe"}), r"records\[0\].verdicts\['ann'\] is 'maybe'"),
        ((3, 1, None, {}), r"records\[0\].data_set must be a str"),
        (("A", 1, None), r"records\[0\] must be \(data_set"),
    ],
)
def test_bad_records_raise_naming_the_field(record: tuple[object, ...], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        score_tables([record])


def test_repeated_detection_raises() -> None:
    with pytest.raises(ValueError, match=r"records\[1\] repeats data_set 'A' pose_id 1"):
        score_tables([("A", 1, None, {}), ("A", 1, "accepted", {})])


def test_reviewer_names_sorted() -> None:
    assert reviewer_names(RECORDS) == ("ann", "bob", "cy")


def test_disagreements_most_contested_first() -> None:
    found = disagreements(RECORDS)
    assert [(d.data_set, d.pose_id) for d in found] == [("A", 5), ("A", 2)]
    tie, two_to_one = found
    assert (tie.n_found, tie.n_not_found, tie.consensus, tie.contest) == (1, 1, None, 0.5)
    assert (two_to_one.consensus, two_to_one.contest) == ("not_found", pytest.approx(1 / 3))
    even_four = ("C", 9, None, {"a": "found", "b": "found", "c": "not_found", "d": "not_found"})
    assert disagreements([*RECORDS, even_four])[0].pose_id == 9  # 2:2 before 1:1


# --- Cohen's kappa -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("table", "published"),
    [
        # SAS PROC FREQ, simple kappa: kappa, ASE, 95 % limits
        ([[0, 4, 1], [0, 8, 0], [0, 1, 5]], (0.4842, 0.1380, 0.2137, 0.7547)),
        # J. Uebersax's SAS kappa example
        ([[0, 0, 0], [5, 16, 3], [8, 12, 28]], (0.3333, 0.0814, 0.1738, 0.4929)),
    ],
)
def test_cohen_kappa_matches_published_sas_output(
    table: list[list[int]], published: tuple[float, float, float, float]
) -> None:
    a, b = expand(table)
    res = cohen_kappa(a, b)
    assert (res.kappa, res.se, res.low, res.high) == pytest.approx(published, abs=5e-5)
    assert res.ok and res.method == "analytic" and res.n_items == sum(map(sum, table))


def test_cohen_kappa_by_hand_two_by_two() -> None:
    # 20 yes/yes, 5 yes/no, 10 no/yes, 15 no/no: P_o = 0.7, P_e = 0.5 * 0.6 + 0.5 * 0.4 = 0.5
    a, b = expand([[20, 5], [10, 15]])
    res = cohen_kappa(a, b)
    assert res.observed_agreement == pytest.approx(0.7)
    assert res.expected_agreement == pytest.approx(0.5)
    assert res.kappa == pytest.approx(0.4)


def test_cohen_kappa_mappings_use_common_items_and_skip_none() -> None:
    a: dict[Hashable, Hashable | None] = {1: "found", 2: "not_found", 3: "found", 4: None, 5: "x"}
    b: dict[Hashable, Hashable | None] = {1: "found", 2: "not_found", 3: "not_found", 4: "found"}
    res = cohen_kappa(a, b)
    assert res.n_items == 3
    assert res.kappa == pytest.approx(cohen_kappa(["f", "n", "f"], ["f", "n", "n"]).kappa)


def test_cohen_kappa_perfect_agreement_is_one() -> None:
    labels = ["found", "not_found", "unsure"] * 10
    res = cohen_kappa(labels, labels)
    assert (res.kappa, res.low, res.high) == (1.0, 1.0, 1.0)


def test_cohen_kappa_degenerate_and_empty_are_nan_with_reason() -> None:
    one = cohen_kappa(["found"] * 5, ["found"] * 5)
    assert math.isnan(one.kappa) and not one.ok
    assert "one category" in (one.reason or "")
    assert one.observed_agreement == 1.0
    empty = cohen_kappa({1: "found"}, {2: "found"})
    assert math.isnan(empty.kappa) and empty.n_items == 0
    assert empty.reason == "no item rated by both"


def test_cohen_kappa_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="same length"):
        cohen_kappa(["a", "b"], ["a"])
    with pytest.raises(ValueError, match="both be mappings"):
        cohen_kappa({1: "a"}, ["a"])
    with pytest.raises(ValueError, match="not in categories"):
        cohen_kappa(["a", "c"], ["a", "b"], categories=["a", "b"])
    with pytest.raises(ValueError, match="confidence"):
        cohen_kappa(["a"], ["a"], confidence=1.5)


def test_cohen_kappa_near_zero_for_independent_raters() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.integers(0, 3, size=(2, 20_000))
    res = cohen_kappa(a.tolist(), b.tolist())
    assert abs(res.kappa) < 0.02
    assert res.low < 0.0 < res.high


def informed_ratings(
    rng: np.random.Generator, n_items: int, n_raters: int, q: float, p: np.ndarray
) -> np.ndarray:
    """Each rater gives the item's class with probability q, else a draw from p: kappa = q²."""
    truth = rng.choice(len(p), size=n_items, p=p)
    guess = rng.choice(len(p), size=(n_items, n_raters), p=p)
    informed = rng.random((n_items, n_raters)) < q
    return np.where(informed, truth[:, None], guess)


def test_cohen_interval_covers_true_kappa_at_nominal_rate() -> None:
    rng = np.random.default_rng(7)
    p, q = np.array([0.5, 0.3, 0.2]), math.sqrt(0.5)
    covered = 0
    n_sim = 400
    for _ in range(n_sim):
        r = informed_ratings(rng, 200, 2, q, p)
        res = cohen_kappa(r[:, 0].tolist(), r[:, 1].tolist())
        covered += res.low <= 0.5 <= res.high
    assert 0.92 <= covered / n_sim <= 0.98  # 0.95 ± 2.7 binomial SD


# --- Fleiss' kappa -------------------------------------------------------------------------


def test_fleiss_kappa_matches_fleiss_1971() -> None:
    res = fleiss_kappa(FLEISS_1971, n_boot=200)
    assert res.observed_agreement == pytest.approx(0.556, abs=5e-4)
    assert res.expected_agreement == pytest.approx(0.220, abs=5e-4)
    assert res.kappa == pytest.approx(0.430, abs=5e-4)
    assert res.n_items == 30 and res.method == "bootstrap"
    assert res.low < res.kappa < res.high


def test_fleiss_kappa_matches_wikipedia_example() -> None:
    res = fleiss_kappa(WIKIPEDIA_FLEISS, n_boot=0)
    assert res.observed_agreement == pytest.approx(0.378, abs=5e-4)
    assert res.expected_agreement == pytest.approx(0.213, abs=5e-4)
    assert res.kappa == pytest.approx(0.210, abs=5e-4)
    assert math.isnan(res.low) and res.ok


def test_fleiss_kappa_unequal_raters_by_hand() -> None:
    # P_i = 1, 0, 1/3 (the one-rater item is left out): P̄o = 4/9;
    # p = mean of shares = (13/18, 5/18): P̄e = 97/162; kappa = -25/65
    res = fleiss_kappa([[2, 0], [1, 1], [2, 1], [0, 1]], n_boot=0)
    assert res.n_items == 3
    assert res.observed_agreement == pytest.approx(4 / 9)
    assert res.expected_agreement == pytest.approx(97 / 162)
    assert res.kappa == pytest.approx(-5 / 13)


def test_fleiss_kappa_two_raters_equals_scott_pi() -> None:
    # With two raters per item Fleiss' kappa is Scott's pi: P_e from the pooled margins.
    a, b = expand([[20, 5], [10, 15]])
    counts = np.zeros((50, 2), dtype=int)
    np.add.at(counts, (np.arange(50), a), 1)
    np.add.at(counts, (np.arange(50), b), 1)
    pooled = (np.bincount(a, minlength=2) + np.bincount(b, minlength=2)) / 100
    pi = (0.7 - pooled @ pooled) / (1 - pooled @ pooled)
    assert fleiss_kappa(counts, n_boot=0).kappa == pytest.approx(pi)


def test_fleiss_kappa_perfect_degenerate_and_empty() -> None:
    perfect = fleiss_kappa([[3, 0, 0], [0, 3, 0], [0, 0, 3], [3, 0, 0]], n_boot=300)
    assert (perfect.kappa, perfect.low, perfect.high) == (1.0, 1.0, 1.0)
    one = fleiss_kappa([[4, 0], [2, 0], [3, 0]])
    assert math.isnan(one.kappa) and "one category" in (one.reason or "")
    empty = fleiss_kappa(np.zeros((0, 3)))
    assert math.isnan(empty.kappa) and empty.reason == "no item rated by two raters"
    singles = fleiss_kappa([[1, 0], [0, 1]])
    assert singles.n_items == 0 and not singles.ok


def test_fleiss_kappa_bad_counts_raise() -> None:
    with pytest.raises(ValueError, match=r"counts must be an \(N, K\) array"):
        fleiss_kappa([1, 2, 3])
    with pytest.raises(ValueError, match="non-negative"):
        fleiss_kappa([[1, -1]])
    with pytest.raises(ValueError, match="whole numbers"):
        fleiss_kappa([[1.5, 1]])
    with pytest.raises(ValueError, match="n_boot"):
        fleiss_kappa([[1, 1]], n_boot=-1)


def test_fleiss_bootstrap_is_seeded() -> None:
    a = fleiss_kappa(FLEISS_1971, n_boot=300, seed=3)
    b = fleiss_kappa(FLEISS_1971, n_boot=300, seed=3)
    c = fleiss_kappa(FLEISS_1971, n_boot=300, seed=4)
    assert (a.low, a.high) == (b.low, b.high)
    assert (a.low, a.high) != (c.low, c.high)


def test_fleiss_bootstrap_by_rows_matches_resampling_the_items() -> None:
    """The bootstrap draws how often each distinct row of counts comes; resampling the items
    one by one (the definition) must give the same spread and interval."""
    rng = np.random.default_rng(5)
    r = informed_ratings(rng, 400, 3, math.sqrt(0.6), np.array([0.6, 0.3, 0.1]))
    counts = np.stack([(r == k).sum(axis=1) for k in range(3)], axis=1).astype(float)
    res = fleiss_kappa(counts, n_boot=4000, seed=1)
    direct = []
    for _ in range(4000):
        sample = counts[rng.integers(0, len(counts), len(counts))]
        n = sample.sum(axis=1)
        p_o = ((sample * (sample - 1)).sum(axis=1) / (n * (n - 1))).mean()
        p_e = ((sample / n[:, None]).mean(axis=0) ** 2).sum()
        direct.append((p_o - p_e) / (1 - p_e))
    assert res.se == pytest.approx(float(np.std(direct, ddof=1)), rel=0.06)
    low, high = np.quantile(direct, [0.025, 0.975])
    assert (res.low, res.high) == pytest.approx((low, high), abs=0.25 * res.se)


def test_fleiss_kappa_near_zero_for_independent_raters() -> None:
    rng = np.random.default_rng(2)
    ratings = rng.integers(0, 3, size=(20_000, 4))
    counts = np.stack([(ratings == k).sum(axis=1) for k in range(3)], axis=1)
    res = fleiss_kappa(counts, n_boot=200)
    assert abs(res.kappa) < 0.02
    assert res.low < 0.0 < res.high


def test_fleiss_interval_covers_true_kappa_at_nominal_rate() -> None:
    rng = np.random.default_rng(11)
    p, q = np.array([0.5, 0.3, 0.2]), math.sqrt(0.5)
    covered = 0
    n_sim = 200
    for seed in range(n_sim):
        r = informed_ratings(rng, 100, 4, q, p)
        counts = np.stack([(r == k).sum(axis=1) for k in range(3)], axis=1)
        res = fleiss_kappa(counts, n_boot=400, seed=seed)
        covered += res.low <= 0.5 <= res.high
    assert 0.90 <= covered / n_sim <= 0.99  # 0.95 ± 3 binomial SD


# --- from records --------------------------------------------------------------------------


def test_agreement_matrix_agrees_with_the_pairwise_and_overall_functions() -> None:
    m = agreement_matrix(RECORDS, n_boot=100)
    assert m.reviewers == ("ann", "bob", "cy")
    assert np.all(np.isnan(np.diag(m.kappa)))
    np.testing.assert_array_equal(m.kappa, m.kappa.T)
    ann_bob = m.pairs[("ann", "bob")]
    # ann and bob both rated A1, A2, A3, A5, B1: found/found ×2, not/not, found/not, unsure ×2
    expected = cohen_kappa(
        ["found", "not_found", "found", "found", "unsure"],
        ["found", "not_found", "found", "not_found", "unsure"],
        categories=scoring.REVIEWER_VERDICTS,
    )
    assert ann_bob.n_items == 5
    assert ann_bob.kappa == pytest.approx(expected.kappa)
    assert m.kappa[0, 1] == pytest.approx(expected.kappa)
    overall = fleiss_kappa(rating_counts(RECORDS), n_boot=100)
    assert m.overall == overall
    assert m.overall.n_items == 7  # all but A4 (one reviewer) and A6 (none)
    decisive = agreement_matrix(RECORDS, categories=("found", "not_found"), n_boot=0)
    assert decisive.pairs[("ann", "bob")].n_items == 4


def test_rating_counts_per_record() -> None:
    counts = rating_counts(RECORDS)
    assert counts.shape == (9, 3)
    np.testing.assert_array_equal(counts[1], [1, 2, 0])
    np.testing.assert_array_equal(counts[5], [0, 0, 0])
    np.testing.assert_array_equal(counts[7], [0, 1, 1])
