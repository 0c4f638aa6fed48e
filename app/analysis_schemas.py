"""Response bodies of the analysis API (pydantic): the dashboard summary, the residual and
orientation trends, the scoring tables, the comparison of model sets, a diagnosis document,
a detection's overlays.

The services build these answers as plain data (the pages' templates read them too); the
routes validate them into these models, so each answer's contract is read here and published
in the OpenAPI schema. A model forbids keys it does not declare, so a service that adds one
must declare it here as well; numbers that may be NaN in the science core come as null.
"""

from __future__ import annotations

from typing import TypeVar

from pydantic import BaseModel, ConfigDict, Field, JsonValue, RootModel

__all__ = [
    "AgreementOut",
    "CameraOverlayOut",
    "CompareBinOut",
    "CompareModelSetOut",
    "CompareOut",
    "ComparePanelOut",
    "DatasetSummaryOut",
    "DiagnosisDocumentOut",
    "DisagreementOut",
    "EvaluationSummaryOut",
    "ExtendedModelOut",
    "KappaOut",
    "KappaPairOut",
    "ModelSetSummaryOut",
    "OrientationPanelOut",
    "OrientationPointOut",
    "OrientationSummaryOut",
    "OrientationTrendOut",
    "OverlaysOut",
    "PairSummaryOut",
    "ResidualSummaryOut",
    "ReviewCountsOut",
    "RigSummaryOut",
    "RingsOut",
    "SavedModelsOut",
    "ScoreMapOut",
    "ScoreRowOut",
    "ScoreTableOut",
    "ScoringOut",
    "SummaryOut",
    "TrendBinOut",
    "TrendModelSetOut",
    "TrendOut",
    "TrendPanelOut",
    "TrendPointOut",
    "as_response",
]

M = TypeVar("M", bound=BaseModel)


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


def as_response(model: type[M], data: object) -> M:
    """``data`` (a service's plain answer) as the response model ``model``."""
    return model.model_validate(data)


# --- the dashboard ---------------------------------------------------------------------------


class ResidualSummaryOut(_Out):
    """Residual lengths of a selection (kvres_core.geometry.residuals.summarize); null when
    there is no value."""

    count: int
    mean_mm: float | None
    median_mm: float | None
    std_mm: float | None
    p95_mm: float | None
    frac_over_spec: float | None


class ReviewCountsOut(_Out):
    """The pair's review queue: its length, over spec and near the boundary in it, and the
    detections the user has not judged."""

    queue: int
    over_spec: int
    near_boundary: int
    mine: int


class RigSummaryOut(_Out):
    id: int
    name: str
    description: str
    datasets: int
    model_sets: int


class DatasetSummaryOut(_Out):
    id: int
    name: str
    rig: str
    source_format: str
    poses: int
    model_set_ids: list[int]
    detected_model_set_ids: list[int]


class ModelSetSummaryOut(_Out):
    id: int
    rig: str
    rig_id: int
    name: str
    version: int
    provenance: str


class PairSummaryOut(_Out):
    """One dataset detected with one model set: counts, residuals, the review queue."""

    dataset_id: int
    dataset: str
    model_set_id: int
    model_set: str = Field(description="'<name> v<version>'")
    detections: int
    found: int
    accepted: int
    summary: ResidualSummaryOut
    review: ReviewCountsOut


class SummaryOut(_Out):
    """The dashboard: rigs, datasets, model sets and one entry per detected pair."""

    rigs: list[RigSummaryOut]
    datasets: list[DatasetSummaryOut]
    model_sets: list[ModelSetSummaryOut]
    pairs: list[PairSummaryOut]


# --- the residual trend ----------------------------------------------------------------------


class TrendModelSetOut(_Out):
    id: int
    name: str
    version: int
    rig_id: int
    rig: str


class TrendPointOut(_Out):
    detection_id: int
    pose_id: int
    pose_key: str
    sol: int
    residual_mm: float | None
    resolution: str
    data_set: str | None
    state: str = Field(description="the consensus state the user may see")
    auto_rejected: bool


class TrendBinOut(_Out):
    sol_min: int
    sol_max: int
    count: int
    min_mm: float
    mean_mm: float
    max_mm: float
    over_spec: int
    auto_rejected: int


class TrendPanelOut(_Out):
    """One model set's residuals against sol: the points, or bins when there are too many."""

    model_set: TrendModelSetOut
    binned: bool
    sol_range: list[int] | None = Field(description="[first sol, last sol], null when empty")
    points: list[TrendPointOut]
    bins: list[TrendBinOut]
    summary: ResidualSummaryOut


class TrendOut(_Out):
    spec_mm: float
    max_points: int
    panels: list[TrendPanelOut]


# --- the orientation trend -------------------------------------------------------------------


class OrientationPointOut(_Out):
    detection_id: int
    sol: int
    angle_deg: float | None
    stderr_deg: float | None
    observable: bool


class OrientationSummaryOut(_Out):
    """Over the observable points: how many, their median, and the share over the spec."""

    measured: int
    median_deg: float | None
    frac_over_spec: float | None


class OrientationPanelOut(_Out):
    model_set_id: int
    points: list[OrientationPointOut]
    summary: OrientationSummaryOut


class OrientationTrendOut(_Out):
    spec_deg: float
    panels: list[OrientationPanelOut]


# --- scoring (KVRes Tables 1 and 2) -----------------------------------------------------------


class ScoreRowOut(_Out):
    """One data set's line of a table (kvres_core.review.scoring.ScoreRow)."""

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
    false_positive_rate: float | None
    one_minus_false_positive_rate: float | None


class ScoreTableOut(_Out):
    reviewer: str | None = Field(description="null for the consensus table")
    rows: list[ScoreRowOut]
    total: ScoreRowOut


class KappaOut(_Out):
    """A kappa with its confidence interval (kvres_core.review.scoring.KappaResult)."""

    kappa: float | None
    low: float | None
    high: float | None
    n_items: int
    observed_agreement: float | None
    expected_agreement: float | None
    se: float | None
    method: str
    confidence: float
    reason: str | None


class KappaPairOut(KappaOut):
    """Cohen's kappa of reviewers ``a`` and ``b``."""

    a: str
    b: str


class AgreementOut(_Out):
    reviewers: list[str]
    pairs: list[KappaPairOut]
    overall: KappaOut = Field(description="Fleiss' kappa over every reviewer")


class DisagreementOut(_Out):
    """A detection with both ``found`` and ``not_found`` verdicts; the verdicts and counts
    are null for a reviewer who did not judge it (blind mode)."""

    detection_id: int
    pose_key: str
    sol: int
    data_set: str
    auto_verdict: str | None
    n_found: int | None
    n_not_found: int | None
    n_unsure: int | None
    consensus: str | None
    state: str
    contest: float | None
    verdicts: dict[str, str] | None
    adjudication_url: str | None = Field(description="for leads and admins")


class ScoringOut(_Out):
    dataset_id: int
    model_set_id: int
    can_adjudicate: bool
    adjudicated: int
    consensus: ScoreTableOut
    reviewers: list[str]
    per_reviewer: list[ScoreTableOut]
    agreement: AgreementOut | None = Field(description="null with fewer than two reviewers")
    disagreements: list[DisagreementOut]


# --- comparing model sets ---------------------------------------------------------------------


class EvaluationSummaryOut(ResidualSummaryOut):
    """A residual summary plus the image-plane RMS per camera (null when none)."""

    rms_left_px: float | None
    rms_right_px: float | None


class CompareBinOut(EvaluationSummaryOut):
    sol_min: int
    sol_max: int


class CompareModelSetOut(_Out):
    id: int
    name: str
    version: int


class ComparePanelOut(_Out):
    model_set: CompareModelSetOut
    label: str = Field(description="'<name> v<version>', the key of ``table``")
    bins: list[CompareBinOut]


class CompareOut(_Out):
    dataset_id: int
    data_model_set_id: int
    rows: int
    spec_mm: float
    windows: list[str]
    table: dict[str, dict[str, EvaluationSummaryOut]] = Field(
        description="statistics by model set label, then by window"
    )
    panels: list[ComparePanelOut]


# --- diagnosis --------------------------------------------------------------------------------


class ExtendedModelOut(_Out):
    """The extended model: the arm (arm.json) and/or camera model texts by resolution and
    camera; null for what the findings do not change."""

    arm: dict[str, JsonValue] | None
    models: dict[str, dict[str, str]] | None


class DiagnosisDocumentOut(BaseModel):
    """The document a diagnose job stored. A diagnosis that could not run has only ``ok``,
    ``reason``, ``rows`` and the ids; ``diagnosis`` and ``structure`` are the report's
    sections as the science core writes them."""

    # A document written by an earlier version may hold keys this one does not.
    model_config = ConfigDict(extra="allow")

    ok: bool
    reason: str | None = None
    rows: int
    sol: float | None = None
    pose_db_id: list[int] | None = Field(None, description="the pose of each row")
    detection_id: list[int] | None = None
    diagnosis: dict[str, JsonValue] | None = None
    structure: dict[str, JsonValue] | None = None
    extended: ExtendedModelOut | None = None
    dataset_id: int
    model_set_id: int
    model_set: str


class SavedModelsOut(_Out):
    """What saving the extended model stored (null: the findings do not change it)."""

    arm_model_id: int | None
    model_set_id: int | None


# --- a detection's images ---------------------------------------------------------------------


class RingsOut(_Out):
    centre: list[float] = Field(description="[sample, line] pixels")
    rings: list[list[list[float]]] = Field(description="polylines of [sample, line]")


class CameraOverlayOut(_Out):
    image_size: list[int] = Field(description="[samples, lines]")
    predicted: RingsOut | None
    detected: RingsOut | None
    note: str = Field(description="why the rings could not be drawn, or ''")


class OverlaysOut(_Out):
    left: CameraOverlayOut
    right: CameraOverlayOut


class ScoreMapOut(RootModel[list[list[float]]]):
    """A score map: rows are lines of shifts."""
