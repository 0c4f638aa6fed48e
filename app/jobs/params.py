"""The parameters of each job kind (pydantic), checked when a job is created.

A job row stores its parameters as JSON (``Job.params``); these models are that JSON's
contract. A job is stored with the keys it was given (defaults are not written), so rows
written before these models load unchanged, and :func:`job_params` reads any row back as
its kind's model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from app.core.errors import AppError
from app.models import Job
from app.schemas import MAX_INT

__all__ = [
    "JOB_PARAMS",
    "DatasetJobParams",
    "IngestParams",
    "JobParams",
    "RefitParams",
    "SimulateMission",
    "SimulateParams",
    "check_job_params",
    "job_params",
]

_Id = Field(ge=1, le=MAX_INT)
P = TypeVar("P", bound="JobParams")


class JobParams(BaseModel):
    """The parameters of one kind of job; unknown keys are refused."""

    model_config = ConfigDict(extra="forbid")


class IngestParams(JobParams):
    """Read a dataset folder (format v1) or a folder of PDS3 or PDS4 products."""

    path: str = Field(min_length=1, description="the folder, as the workers see it")
    name: str | None = Field(None, description="the dataset's name; default from the folder")
    arm: str | None = Field(None, description="an arm.json to use")


class DatasetJobParams(JobParams):
    """A job on one dataset with one of its model sets: detect, export, diagnose."""

    dataset_id: int = _Id
    model_set_id: int = _Id


class RefitParams(DatasetJobParams):
    """A HIPS refit: the free parameters, the weights, the loss, the name, the data window."""

    subset: Literal["pose", "pose+intrinsics", "all"]
    weights: Literal["unity", "target", "approach"]
    loss: Literal["linear", "soft_l1", "huber"]
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    sol_min: int | None = None
    sol_max: int | None = None
    data_sets: list[str] | None = None
    resolution: Literal["full", "half"] | None = None
    target_m: list[float] | None = Field(None, min_length=3, max_length=3)


class SimulateMission(BaseModel):
    """One simulated mission to render into ``folder``."""

    model_config = ConfigDict(extra="forbid")

    rig: str = Field(min_length=1)
    folder: str = Field(min_length=1)
    n_poses: int = Field(ge=1)
    seed: int
    effects: list[str] = Field(
        default_factory=list,
        description="hidden effects, written as for `kvres simulate --effect`",
    )

    @field_validator("effects")
    @classmethod
    def _effects_parse(cls, effects: list[str]) -> list[str]:
        from kvres_core.errors import ConfigurationError
        from kvres_core.sim import parse_effect

        for text in effects:
            try:
                parse_effect(text)
            except ConfigurationError as exc:
                raise ValueError(str(exc)) from None
        return effects


class SimulateParams(JobParams):
    @field_validator("nuisance_rates")
    @classmethod
    def _known_nuisances(cls, rates: dict[str, float]) -> dict[str, float]:
        from kvres_core.sim import NUISANCES

        for name, rate in rates.items():
            if name not in NUISANCES:
                raise ValueError(f"no nuisance {name!r}; expected one of {', '.join(NUISANCES)}")
            if not 0.0 <= rate <= 1.0:
                raise ValueError(f"the rate of {name} is {rate!r}, expected 0..1")
        return rates

    missions: list[SimulateMission] = Field(min_length=1)
    nuisance_scale: float = Field(1.0, ge=0.0, description="scale of the nuisance rates")
    nuisance_rates: dict[str, float] = Field(
        default_factory=dict,
        description="per-pose rates (0..1) that replace the scaled ones, by nuisance name",
    )
    demo: bool = Field(False, description="queued by `kvres demo` (a restart of it finds it)")


#: The parameters of each job kind of this version.
JOB_PARAMS: dict[str, type[JobParams]] = {
    "ingest": IngestParams,
    "detect": DatasetJobParams,
    "export": DatasetJobParams,
    "refit": RefitParams,
    "diagnose": DatasetJobParams,
    "simulate": SimulateParams,
}


def check_job_params(kind: str, params: Mapping[str, object] | JobParams) -> JobParams:
    """``params`` as ``kind``'s model; a 422 (``bad_job_params``) names the first wrong field."""
    model = JOB_PARAMS[kind]
    if isinstance(params, model):
        return params
    raw = params.model_dump(exclude_unset=True) if isinstance(params, JobParams) else params
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        error = exc.errors()[0]
        field = ".".join(str(part) for part in error["loc"]) or "(all)"
        raise AppError("bad_job_params", kind=kind, field=field, reason=error["msg"]) from exc


def job_params(job: Job, model: type[P]) -> P:
    """The stored parameters of ``job`` as ``model`` (one of :data:`JOB_PARAMS`)."""
    return model.model_validate(job.params)
