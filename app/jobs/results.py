"""The result of each job kind (pydantic), checked when a job succeeds.

``Job.result`` is JSON; these models are its contract. The runner validates a finished job's
result with its kind's model and stores the keys it was given (defaults are not written), so
the stored shape is unchanged. Documents the science core writes (a refit's statistics, the
diagnosis's findings, an export's counts) stay JSON values here: their shape is the core's.
Results stored by earlier versions may hold other keys: they are kept.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, JsonValue

__all__ = [
    "JOB_RESULTS",
    "DetectResult",
    "DiagnoseResult",
    "ExportResult",
    "IngestResult",
    "JobResult",
    "ModelSetRef",
    "RefitResult",
    "SimulateResult",
    "check_job_result",
]


class JobResult(BaseModel):
    """What a job of one kind gave; keys of an earlier version are kept."""

    model_config = ConfigDict(extra="allow")


class ModelSetRef(BaseModel):
    id: int
    name: str
    version: int


class IngestResult(JobResult):
    """The dataset stored, its model sets and the problems of the folder."""

    dataset_id: int
    dataset: str
    format: str
    rig: str
    poses: int
    model_sets: list[ModelSetRef]
    problems: list[dict[str, JsonValue]] = Field(description="file, line, field, message")
    missing: list[str] | None = Field(None, description="files named but not found")


class DetectResult(JobResult):
    """Counts of the dataset's detections with the model set, and residual statistics."""

    dataset_id: int
    model_set_id: int
    detections: int
    found: int
    residuals: int
    epipolar: dict[str, JsonValue]
    summary: dict[str, JsonValue] | None = Field(None, description="only with residuals")


class ExportResult(JobResult):
    """Where the export's files are and what it selected."""

    folder: str = Field(description="relative to the data folder")
    files: list[str] | None = None
    rows: int | None = None
    selection_sha256: str
    counts: dict[str, JsonValue]
    included_by: JsonValue


class RefitResult(JobResult):
    """The refit's statistics and manifest; the model set made and the jobs queued after it
    (absent when no model set was made)."""

    refit: dict[str, JsonValue]
    manifest: dict[str, JsonValue]
    model_set_id: int | None = None
    model_set: ModelSetRef | None = None
    detect_job_id: int | None = None
    export_job_id: int | None = None


class DiagnoseResult(JobResult):
    """Where the diagnosis document is, and its findings."""

    file: str = Field(description="relative to the data folder")
    ok: bool
    reason: str
    detections: int
    findings: list[JsonValue]
    baseline: JsonValue


class SimulateResult(JobResult):
    ingest_jobs: dict[str, int] = Field(description="the ingest job of each rendered folder")


#: The result of each job kind of this version.
JOB_RESULTS: dict[str, type[JobResult]] = {
    "ingest": IngestResult,
    "detect": DetectResult,
    "export": ExportResult,
    "refit": RefitResult,
    "diagnose": DiagnoseResult,
    "simulate": SimulateResult,
}


def check_job_result(kind: str, result: dict[str, JsonValue]) -> dict[str, JsonValue]:
    """``result`` checked against ``kind``'s model, as the JSON to store: the keys given, in
    their order. An empty result (a job whose every item failed) and a kind outside
    :data:`JOB_RESULTS` (a test's) are stored as they are."""
    model = JOB_RESULTS.get(kind)
    if model is None or not result:
        return result
    return model.model_validate(result).model_dump(mode="json", exclude_unset=True)
