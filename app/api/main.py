"""The API router: one router per resource, all under ``/api/v1``."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.api.deps import verify_csrf
from app.api.routes import (
    analysis,
    curation,
    datasets,
    detections,
    diagnosis,
    health,
    images,
    jobs,
    login,
    model_sets,
    orientation,
    poses,
    refit,
    reviews,
    users,
)
from app.schemas import ERROR_RESPONSES

__all__ = ["api_router"]

api_router = APIRouter(dependencies=[Depends(verify_csrf)], responses=ERROR_RESPONSES)
for module in (
    health,
    login,
    users,
    model_sets,
    datasets,
    poses,
    detections,
    reviews,
    curation,
    jobs,
    images,
    analysis,
    orientation,
    refit,
    diagnosis,
):
    api_router.include_router(module.router)
api_router.include_router(reviews.mine_router)
