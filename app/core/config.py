"""The app's settings: one :class:`Settings`, read from the environment (``KVRES_*``).

>>> s = Settings(data_dir="/tmp/kv", environment="development")
>>> s.resolved_database_url
'sqlite:////tmp/kv/kvres.sqlite3'

There is no built-in secret key. A configured ``KVRES_SECRET_KEY`` must have at least 32
characters; without one, :func:`resolve_secret_key` makes a random key on first start and
keeps it in the data folder (file ``secret_key``, mode 0600).
"""

from __future__ import annotations

import logging
import os
import secrets
from functools import lru_cache
from pathlib import Path
from typing import Literal, Self

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.jobs.cluster import PathMap

__all__ = ["SECRET_KEY_FILE", "Settings", "get_settings", "resolve_secret_key"]

log = logging.getLogger(__name__)

#: The file in the data folder that keeps the generated key.
SECRET_KEY_FILE = "secret_key"

_MIN_KEY_CHARS = 32


class Settings(BaseSettings):
    """Everything the web app reads from its environment.

    Attributes
    ----------
    environment : {"development", "production", "test"}
    data_dir : Path
        The data folder (``KVRES_DATA_DIR``, default ``./kvres-data``): the default SQLite
        database, the generated secret key, score maps, previews and exports live there.
    database_url : str, optional
        Any SQLAlchemy URL; default an SQLite file ``kvres.sqlite3`` in ``data_dir``.
    secret_key : str, optional
        Signs session cookies; at least 32 characters. None: the data folder's key.
    cookie_secure : bool, optional
        The session cookie's ``Secure`` flag: True always, False never, None (default) when
        the request came over HTTPS (directly or through a proxy trusted by uvicorn's
        ``--forwarded-allow-ips``).
    session_max_age_s, session_idle_s : int
        A login ends this long after it began, or this long after its last request.
    workers : int
        Processes of the local job pool.
    executor : {"process", "thread", "dask"}
        Where job items run: a local pool of processes (or threads, for tests and
        debugging), or a Dask cluster (see app.jobs.cluster).
    dask_scheduler : str, optional
        With ``executor="dask"``: the scheduler's address (``tcp://host:8786``); None starts
        a ``LocalCluster`` of ``workers`` processes.
    worker_paths : str, optional
        ``SERVER_PREFIX=WORKER_PREFIX`` pairs (comma-separated): where the workers see the
        server's image and data folders (another mount point, or an fsspec URL for images).
    run_jobs : bool
        Whether the server starts the job runner (off for an API-only server).
    job_poll_interval_s : float
        How often the job runner looks at the queue and at cancel requests.
    pipeline : str
        ``module:function`` that the detect job calls per pose (see app.services.pipeline).
    max_concurrent_requests : int
        Requests handled at once; the database pool has a connection for each, plus the
        job runner's. Others wait up to ``request_queue_timeout_s``, then get 503.
    request_queue_timeout_s : float
    max_image_pixels : int
        Images with more pixels are refused at ingest and never decoded to serve.
    max_active_jobs : int
        Jobs a reviewer may have queued or running at once, unless an admin set their own.
    """

    model_config = SettingsConfigDict(env_prefix="KVRES_", extra="ignore")

    environment: Literal["development", "production", "test"] = "development"
    data_dir: Path = Path("kvres-data")
    database_url: str | None = None
    secret_key: str | None = None
    cookie_secure: bool | None = None
    session_max_age_s: int = Field(default=7 * 24 * 3600, gt=0)
    session_idle_s: int = Field(default=8 * 3600, gt=0)
    workers: int = Field(default=2, ge=1, le=256)
    executor: Literal["process", "thread", "dask"] = "process"
    dask_scheduler: str | None = None
    worker_paths: str | None = None
    run_jobs: bool = True
    job_poll_interval_s: float = Field(default=0.5, gt=0)
    pipeline: str = "app.services.pipeline:safe_detect_pose_request"
    max_concurrent_requests: int = Field(default=8, ge=1, le=1000)
    request_queue_timeout_s: float = Field(default=5.0, ge=0)
    max_image_pixels: int = Field(default=40_000_000, ge=1)
    max_active_jobs: int = Field(default=3, ge=0, le=10_000)

    @model_validator(mode="after")
    def _refuse_short_keys(self) -> Self:
        if self.secret_key is not None and len(self.secret_key) < _MIN_KEY_CHARS:
            raise ValueError(
                f"KVRES_SECRET_KEY has {len(self.secret_key)} characters, "
                f"expected at least {_MIN_KEY_CHARS}"
            )
        return self

    @model_validator(mode="after")
    def _check_worker_paths(self) -> Self:
        PathMap.parse(self.worker_paths)  # raises ValueError naming the bad entry
        return self

    @property
    def resolved_database_url(self) -> str:
        """``database_url``, or the SQLite file in the data folder."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'kvres.sqlite3').resolve()}"

    @property
    def database_pool_size(self) -> int:
        """Connections: one per concurrent request, and a few for the job runner."""
        return self.max_concurrent_requests + 4


def resolve_secret_key(settings: Settings) -> str:
    """The configured key, else the data folder's (made, mode 0600, on first use)."""
    if settings.secret_key is not None:
        return settings.secret_key
    path = settings.data_dir / SECRET_KEY_FILE
    if not path.exists():
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            pass  # another process made it first
        else:
            with os.fdopen(fd, "w") as out:
                out.write(secrets.token_urlsafe(48))
            log.warning("KVRES_SECRET_KEY is not set: generated a random session key in %s", path)
    key = path.read_text().strip()
    if len(key) < _MIN_KEY_CHARS:
        raise ValueError(
            f"{path} holds {len(key)} characters, expected a key of at least {_MIN_KEY_CHARS}"
        )
    return key


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read once from the environment."""
    return Settings()
