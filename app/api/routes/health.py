"""GET /health: the server, its database and its job runner."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text

from app.api.deps import RunnerDep, SessionDep, SettingsDep
from app.schemas import HealthOut
from kvres_core import __version__

router = APIRouter(tags=["health"])


@router.get("/health")
def health(session: SessionDep, settings: SettingsDep, runner: RunnerDep) -> HealthOut:
    """The database answers; the job runner's loop and pool are in order."""
    session.execute(text("SELECT 1"))
    state = runner.state()
    healthy = state.pool_ok and (state.running or not settings.run_jobs)
    return HealthOut(
        status="ok" if healthy else "degraded",
        database="ok",
        version=__version__,
        job_runner=state.running,
        job_pool_ok=state.pool_ok,
        job_pool_restarts=state.pool_restarts,
    )
