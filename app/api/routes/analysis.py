"""What the pages show: the dashboard summary, the residual trend, the scoring tables."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.analysis_schemas import ScoringOut, SummaryOut, TrendOut, as_response
from app.api.deps import (
    CurrentUser,
    DatasetDep,
    IdListQuery,
    IdQuery,
    OptionalIdQuery,
    OptionalSolQuery,
    SessionDep,
)
from app.core.errors import AppError
from app.services.catalog import dataset_model_set_ids
from app.services.scoring import scoring_report
from app.services.summary import dashboard_summary
from app.services.trend import DEFAULT_MAX_POINTS, TrendFilter, residual_trend

router = APIRouter(tags=["analysis"])


@router.get("/summary")
def read_summary(session: SessionDep, user: CurrentUser) -> SummaryOut:
    """Rigs, datasets, model sets, headline residuals per model set and review counts."""
    return as_response(SummaryOut, dashboard_summary(session=session, user=user))


@router.get("/trend")
def read_trend(
    session: SessionDep,
    user: CurrentUser,
    model_set_id: IdListQuery,
    rig_id: OptionalIdQuery = None,
    dataset_id: OptionalIdQuery = None,
    resolution: str | None = None,
    data_set: str | None = None,
    sol_min: OptionalSolQuery = None,
    sol_max: OptionalSolQuery = None,
    max_points: Annotated[int, Query(ge=100, le=50_000)] = DEFAULT_MAX_POINTS,
) -> TrendOut:
    """Residual length vs sol, one panel per ``model_set_id`` (repeat the parameter); a panel
    of more than ``max_points`` points comes binned by sol (ask a narrower sol range)."""
    filters = TrendFilter(
        rig_id=rig_id,
        dataset_id=dataset_id,
        resolution=resolution,
        data_set=data_set,
        sol_min=sol_min,
        sol_max=sol_max,
    )
    trend = residual_trend(
        session=session,
        user=user,
        model_set_ids=model_set_id,
        filters=filters,
        max_points=max_points,
    )
    return as_response(TrendOut, trend)


@router.get("/datasets/{dataset_id}/scoring")
def read_scoring(
    session: SessionDep, user: CurrentUser, dataset: DatasetDep, model_set_id: IdQuery
) -> ScoringOut:
    """KVRes Tables 1 and 2 (consensus, per reviewer), agreement, disagreements."""
    if model_set_id not in dataset_model_set_ids(session=session, dataset=dataset):
        raise AppError("model_set_not_in_dataset", model_set_id=model_set_id, dataset_id=dataset.id)
    report = scoring_report(session=session, dataset=dataset, model_set_id=model_set_id, user=user)
    return as_response(ScoringOut, report)
