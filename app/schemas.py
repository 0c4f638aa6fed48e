"""Request and response bodies of the JSON API (pydantic), read from the ORM rows."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, JsonValue, RootModel

#: The largest id or count the database stores (a signed 64-bit integer).
MAX_INT = 2**63 - 1
#: Letters, digits and ``. _ @ -``, starting with a letter or digit, 1-64 characters.
USERNAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._@-]{0,63}$"


def _as_utc(value: dt.datetime) -> dt.datetime:
    # SQLite gives back naive datetimes; every stored time is UTC.
    return value if value.tzinfo is not None else value.replace(tzinfo=dt.UTC)


#: A timestamp, always sent with its time zone (UTC).
UtcDatetime = Annotated[dt.datetime, AfterValidator(_as_utc)]

__all__ = [
    "ERROR_RESPONSES",
    "CameraModelOut",
    "DatasetDetailOut",
    "DatasetOut",
    "DetectIn",
    "DetectionOut",
    "ErrorOrValidationOut",
    "ErrorOut",
    "ExportIn",
    "HealthOut",
    "IngestIn",
    "JobFailureOut",
    "JobLogOut",
    "JobOut",
    "LoginIn",
    "ModelSetDetailOut",
    "ModelSetOut",
    "OpenApiResponses",
    "PasswordIn",
    "PoseOut",
    "ResidualOut",
    "ReviewEventOut",
    "ReviewIn",
    "ReviewOut",
    "ReviewUndoOut",
    "RigOut",
    "SessionOut",
    "UserIn",
    "UserOut",
    "UserPatch",
    "file_response",
]


class _Orm(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class ErrorOut(BaseModel):
    """An expected failure: the message and its code (app.core.errors)."""

    detail: str
    code: str | None = None


class ValidationErrorOut(BaseModel):
    """A request that does not match the schema: one entry per wrong field."""

    detail: list[dict[str, Any]]


class ErrorOrValidationOut(RootModel[ErrorOut | ValidationErrorOut]):
    """A 422: a request that does not match the schema, or a value the service refused."""


#: Extra answers of an operation for the OpenAPI schema (FastAPI's ``responses``).
OpenApiResponses = dict[int | str, dict[str, Any]]

#: The error answers any API operation may give, for the OpenAPI schema.
ERROR_RESPONSES: OpenApiResponses = {
    400: {"model": ErrorOut, "description": "a body that cannot be parsed"},
    401: {"model": ErrorOut, "description": "not logged in"},
    403: {"model": ErrorOut, "description": "no CSRF token, or not allowed"},
    404: {"model": ErrorOut, "description": "not found"},
    409: {"model": ErrorOut, "description": "conflicts with the current state"},
    422: {"model": ErrorOrValidationOut, "description": "invalid request"},
    429: {"model": ErrorOut, "description": "too many attempts or jobs; see Retry-After"},
    503: {"model": ErrorOut, "description": "busy; see Retry-After"},
}


def file_response(description: str, *media_types: str) -> OpenApiResponses:
    """The 200 answer of an operation that sends a file (of one of ``media_types``): bytes,
    or for ``application/json`` a document of any shape."""
    binary = {"schema": {"type": "string", "format": "binary"}}
    content = {m: {} if m == "application/json" else binary for m in media_types}
    return {200: {"description": description, "content": content}}


class HealthOut(BaseModel):
    """``degraded`` when the job runner is stopped or its pool of workers is broken."""

    status: Literal["ok", "degraded"]
    database: Literal["ok"]
    version: str
    job_runner: bool
    job_pool_ok: bool
    job_pool_restarts: int


class LoginIn(BaseModel):
    username: str = Field(max_length=256)
    password: str = Field(max_length=1024)


class UserIn(BaseModel):
    username: str = Field(pattern=USERNAME_PATTERN, description="letters, digits, '._@-'")
    password: str = Field(min_length=8, max_length=1024)
    role: Literal["reviewer", "lead", "admin"] = "reviewer"


class PasswordIn(BaseModel):
    current_password: str = Field(max_length=1024)
    new_password: str = Field(min_length=8, max_length=1024)


class UserPatch(BaseModel):
    max_active_jobs: int | None = Field(
        ge=0, le=10_000, description="jobs queued or running at once (null: server default)"
    )


class UserOut(_Orm):
    id: int
    username: str
    role: str
    max_active_jobs: int | None = None


class RoleIn(BaseModel):
    role: Literal["reviewer", "lead", "admin"]


class SessionOut(BaseModel):
    """Who is logged in (None before login) and the CSRF token to send back."""

    user: UserOut | None
    csrf_token: str


class RigOut(_Orm):
    id: int
    name: str
    description: str


class CameraModelOut(_Orm):
    resolution: str
    camera: str
    model_type: str
    model_text: str
    derived: bool
    source: str


class ModelSetOut(_Orm):
    id: int
    rig_id: int
    name: str
    version: int
    provenance: str
    created_at: UtcDatetime


class ModelSetDetailOut(ModelSetOut):
    models: list[CameraModelOut]


class DatasetOut(_Orm):
    id: int
    name: str
    rig_id: int
    arm_model_id: int | None
    source_format: str
    source_path: str
    description: str
    spec_mm: float
    image_width: int
    image_height: int
    fiducials: list[dict[str, Any]]
    created_at: UtcDatetime


class DatasetDetailOut(DatasetOut):
    poses: int
    model_set_ids: list[int]


class PoseOut(_Orm):
    id: int
    dataset_id: int
    pose_key: str
    sol: int
    resolution: str
    joint_angles_rad: list[float]
    left_image: str | None
    right_image: str | None
    lmst_h: float | None
    data_set: str | None
    temperature_c: float | None
    roll_rad: float | None
    pitch_rad: float | None
    instrument: str | None
    measurements: list[dict[str, Any]]
    extra: dict[str, Any]


class ResidualOut(_Orm):
    vision_m: list[float]
    kinematic_m: list[float]
    residual_m: list[float]
    residual_mm: float
    ray_gap_m: float | None
    image_residual_left_px: list[float] | None
    image_residual_right_px: list[float] | None
    over_spec: bool


class ReviewIn(BaseModel):
    verdict: Literal["found", "not_found", "unsure"]
    comment: str = Field(default="", max_length=4000)


class ReviewUndoIn(BaseModel):
    version: int = Field(
        ge=1,
        description="your review's current version, or the version of the change to take back "
        "(as listed by GET /reviews/mine/undoable)",
    )


class ReviewOut(_Orm):
    id: int
    detection_id: int
    user_id: int
    reviewer: str
    verdict: str
    comment: str
    version: int
    created_at: UtcDatetime
    updated_at: UtcDatetime
    carried_from_detection_id: int | None = Field(
        default=None, description="set when the verdict was carried over from that detection"
    )


class ReviewUndoOut(RootModel[ReviewOut | None]):
    """The user's review as it was before the undone change (null: there was none)."""


class UndoableVerdictOut(BaseModel):
    """One change of your verdict that an undo can still take back, and its pose."""

    detection_id: int
    version: int = Field(description="the version of the change, which its undo names")
    verdict: str
    comment: str
    updated_at: UtcDatetime
    sol: int
    pose_key: str


class ReviewEventOut(_Orm):
    id: int
    review_id: int
    detection_id: int
    user_id: int
    version: int
    verdict: str
    comment: str
    created_at: UtcDatetime
    kind: Literal["verdict", "withdrawn"] = Field(
        default="verdict", description="'withdrawn': the reviewer withdrew this first verdict"
    )


class MetricCheckOut(BaseModel):
    """One threshold of the acceptance rule against one camera's (or both cameras') value."""

    name: str
    side: Literal["left", "right", "both"]
    sense: Literal["min", "max"]
    threshold: float
    value: float | None = Field(description="None when the metric is not a finite number")
    passes: bool


class DetectionOut(_Orm):
    """A detection; image positions are [sample, line] pixels or None."""

    id: int
    pose_id: int
    model_set_id: int
    dataset_id: int
    pose_key: str
    sol: int
    resolution: str
    data_set: str | None
    fiducial: str
    ok: bool
    reason: str
    predicted_left: list[float] | None
    predicted_right: list[float] | None
    detected_left: list[float] | None
    detected_right: list[float] | None
    score_left: float | None
    score_right: float | None
    metrics: dict[str, Any]
    auto_verdict: str | None
    acceptance_margin: float | None = Field(
        default=None, description="smallest relative margin to the acceptance rule (< 0 fails)"
    )
    near_boundary: bool = False
    queue_reason: str = ""
    consensus: str = Field(
        default="unreviewed",
        description="the consensus state (README 'Curation'); 'hidden' for a reviewer who has "
        "not judged a detection others have (blind mode)",
    )
    verdict_count: int = 0
    has_score_map_left: bool
    has_score_map_right: bool
    residual: ResidualOut | None
    my_verdict: str | None = None
    reviews: list[ReviewOut] | None = Field(
        description="the reviews the user may see (blind mode: None until they gave theirs)"
    )
    rig: str = Field(default="", description="the rover (rig) of the pose")
    dataset: str = Field(default="", description="the dataset's name")
    model_set: str = Field(default="", description="the camera model set's name")
    model_set_version: int = 1
    checks: list[MetricCheckOut] = Field(
        default_factory=list, description="each threshold of the acceptance rule, with the value"
    )
    rejected_by: list[str] = Field(
        default_factory=list, description="the rules a rejected detection fails"
    )


class IngestIn(BaseModel):
    path: str = Field(
        description="a dataset folder (format v1), or a folder of PDS3 or Mars 2020 PDS4 products"
    )
    name: str | None = Field(default=None, description="dataset name; default from the folder")
    arm: str | None = Field(
        default=None,
        description="path of an arm.json to use (required to detect in Mars 2020 products)",
    )


class DetectIn(BaseModel):
    model_set_id: int = Field(ge=1, le=MAX_INT)


class ExportIn(BaseModel):
    model_set_id: int = Field(ge=1, le=MAX_INT)


class JobOut(_Orm):
    id: int
    kind: str
    status: str
    params: dict[str, JsonValue] = Field(description="the kind's parameters (app.jobs.params)")
    progress_done: int
    progress_total: int
    result: dict[str, JsonValue] | None = Field(
        description="the kind's result (app.jobs.results), once it finished"
    )
    error: str | None
    attempts: int
    failure_count: int = Field(description="items that failed (a job may succeed with some)")
    cancel_requested: bool
    created_by_id: int | None
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None


class JobLogOut(_Orm):
    id: int
    at: UtcDatetime
    level: str
    message: str


class ReviewPolicyIn(BaseModel):
    """A dataset's review policy (README "Curation")."""

    required_verdicts: int = Field(default=2, ge=1, le=10)
    review_over_spec: bool = True
    review_near_boundary: bool = True
    review_all: bool = False
    auto_accept_suffices: bool = True


class ReviewPolicyOut(ReviewPolicyIn):
    dataset_id: int


class AdjudicationIn(BaseModel):
    verdict: Literal["found", "not_found"]
    reason: str = Field(min_length=1, max_length=4000)


class AdjudicationOut(_Orm):
    id: int
    detection_id: int
    user_id: int
    lead: str
    verdict: str
    reason: str
    active: bool
    carried_from_detection_id: int | None
    created_at: UtcDatetime
    reopened_at: UtcDatetime | None


class AuditEventOut(_Orm):
    id: int
    at: UtcDatetime
    user_id: int | None
    username: str
    action: str
    dataset_id: int | None
    detection_id: int | None
    detail: dict[str, Any]


class AdjudicationItemOut(BaseModel):
    """One detection of the lead's queue: every verdict with its comment and history."""

    detection: DetectionOut
    history: list[ReviewEventOut]
    adjudications: list[AdjudicationOut]


class JobFailureOut(_Orm):
    item: str
    reason: str
    created_at: UtcDatetime
