"""Rigs and camera model sets."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.deps import CurrentUser, ModelSetDep, OptionalIdQuery, SessionDep
from app.schemas import ModelSetDetailOut, ModelSetOut, RigOut
from app.services.catalog import list_model_sets, list_rigs

router = APIRouter(tags=["model sets"])


@router.get("/rigs")
def read_rigs(session: SessionDep, user: CurrentUser) -> list[RigOut]:
    return [RigOut.model_validate(r) for r in list_rigs(session=session)]


@router.get("/model-sets")
def read_model_sets(
    session: SessionDep,
    user: CurrentUser,
    rig_id: OptionalIdQuery = None,
    dataset_id: OptionalIdQuery = None,
) -> list[ModelSetOut]:
    sets = list_model_sets(session=session, rig_id=rig_id, dataset_id=dataset_id)
    return [ModelSetOut.model_validate(s) for s in sets]


@router.get("/model-sets/{model_set_id}")
def read_model_set(model_set: ModelSetDep) -> ModelSetDetailOut:
    return ModelSetDetailOut.model_validate(model_set)
