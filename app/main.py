"""The KVRes web app: ``app.main:app`` for uvicorn, :func:`create_app` for tests.

At start-up the database is migrated to the latest schema, the job runner resumes the jobs a
previous server left running and starts on the queue; at shut-down it stops (a running job
stays ``running`` and resumes next time). With ``KVRES_RUN_JOBS=false`` the process runs no jobs
(``kvres jobs`` runs them beside several web workers: :mod:`app.jobs.setup` builds the runner for
both).
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from concurrent.futures import Executor
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.middleware.sessions import SessionMiddleware
from starlette.types import ASGIApp

from app.api.main import api_router
from app.core.config import Settings, get_settings, resolve_secret_key
from app.core.errors import AppError, app_error_handler
from app.core.middleware import ConcurrencyLimitMiddleware, SecurityHeadersMiddleware
from app.core.throttle import LoginThrottle
from app.jobs.setup import make_executor, running_jobs
from app.web.api_docs import router as api_docs_router
from app.web.pages import STATIC_DIR
from app.web.pages import router as pages_router
from app.web.refit_pages import router as refit_pages_router
from kvres_core import __version__

__all__ = ["app", "create_app", "make_executor"]

_POOL_RETRY_S = 2


class _KeyedSessionMiddleware(SessionMiddleware):
    """The signed session cookie; the key is resolved when the app first starts, not at import."""

    def __init__(self, app: ASGIApp, *, settings: Settings) -> None:
        super().__init__(
            app,
            secret_key=resolve_secret_key(settings),
            session_cookie="kvres_session",
            max_age=settings.session_max_age_s,
            same_site="lax",
            https_only=settings.cookie_secure is True,
        )


async def _pool_timeout_handler(request: Request, exc: Exception) -> JSONResponse:
    """No database connection came free in time: 503, try again shortly."""
    return await app_error_handler(request, AppError("server_busy", retry_after_s=_POOL_RETRY_S))


def create_app(settings: Settings | None = None, *, executor: Executor | None = None) -> FastAPI:
    """The app for ``settings`` (default: from the environment).

    ``executor`` replaces the local pool (any ``concurrent.futures.Executor``); the
    app shuts down only a pool it made itself.
    """
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        with running_jobs(settings, executor=executor) as (sessions, runner):
            app.state.settings = settings
            app.state.sessions = sessions
            app.state.runner = runner
            if settings.run_jobs:
                runner.start()
            yield

    app = FastAPI(
        title="KVRes",
        version=__version__,
        summary="Kinematic-vision residuals: review, score and curate fiducial detections.",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
    )
    app.state.account_throttle = LoginThrottle(free_failures=5)
    app.state.address_throttle = LoginThrottle(free_failures=20)
    # The last added runs first: headers on every answer, then the limit, then the session.
    app.add_middleware(_KeyedSessionMiddleware, settings=settings)
    app.add_middleware(
        ConcurrencyLimitMiddleware,
        limit=settings.max_concurrent_requests,
        queue_timeout_s=settings.request_queue_timeout_s,
    )
    app.add_middleware(SecurityHeadersMiddleware, cookie_secure=settings.cookie_secure)
    app.add_exception_handler(AppError, app_error_handler)
    app.add_exception_handler(PoolTimeoutError, _pool_timeout_handler)
    app.include_router(api_router, prefix="/api/v1")
    app.include_router(pages_router)
    app.include_router(refit_pages_router)
    app.include_router(api_docs_router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app


app = create_app()
