"""Reviewers' verdicts: the consensus rule, the detector scored against reviewers, and the
reviewers against each other.

Depends on nothing else in KVRes: the app's review service and the batch scoring share it.

Modules and their public names (import them from the module):

``scoring``
    Scoring the automatic detector against reviewers, and the reviewers against each other.
    AUTO_VERDICTS, REVIEWER_VERDICTS, AgreementMatrix, Disagreement, KappaResult, ScoreRecord,
    ScoreRow, ScoreTable, agreement_matrix, cohen_kappa, consensus, disagreements, fleiss_kappa,
    rating_counts, reviewer_names, score_tables
"""
