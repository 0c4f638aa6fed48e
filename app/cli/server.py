"""The server-side ``kvres`` subcommands: ``serve``, ``jobs``, ``demo``, ``db upgrade``,
``user add``, ``user logout``.

:mod:`app.cli.parser` holds their arguments; each handler returns the exit status.
"""

from __future__ import annotations

import argparse
import getpass
import logging
import os
import signal
import subprocess
import sys
import threading
from typing import TextIO

__all__ = ["cmd_db", "cmd_demo", "cmd_jobs", "cmd_serve", "cmd_user"]

log = logging.getLogger("kvres")


# Each handler imports what it uses: ``kvres db upgrade`` needs no web server.


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.core.config import get_settings

    settings = get_settings()
    log.info("data folder %s", settings.data_dir.resolve())
    log.info("serving on http://%s:%d/ (API docs at /docs)", args.host, args.port)
    if args.workers == 1:
        uvicorn.run("app.main:app", host=args.host, port=args.port, log_level="info")
        return 0
    from app.core.db import upgrade_database

    # Migrated once here: processes starting together would each apply the same migrations.
    upgrade_database(settings.resolved_database_url)
    # Several web workers: none runs jobs (each runner would put the others' running jobs back
    # in the queue at start); one ``kvres jobs`` process beside them does, unless jobs are off.
    jobs = _JobProcess() if settings.run_jobs else None
    os.environ["KVRES_RUN_JOBS"] = "false"  # what the workers uvicorn spawns read
    try:
        uvicorn.run(
            "app.main:app",
            host=args.host,
            port=args.port,
            log_level="info",
            workers=args.workers,
        )
    finally:
        if jobs is not None:
            jobs.stop()
    return 0


class _JobProcess:
    """``kvres jobs`` as a child with this process's environment; an early exit is logged."""

    def __init__(self) -> None:
        self._stopping = threading.Event()
        # Its own session: a Ctrl+C in the terminal reaches the web workers, and this process
        # stops the job process after them (so it does not look like an early exit).
        self._process = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "jobs"], start_new_session=True
        )
        log.info("job runner in process %d", self._process.pid)
        threading.Thread(target=self._watch, name="kvres-jobs-watch", daemon=True).start()

    def _watch(self) -> None:
        status = self._process.wait()
        if not self._stopping.is_set():
            log.error("the job process exited with status %d: no jobs run now", status)

    def stop(self, *, timeout_s: float = 40.0) -> None:
        """SIGTERM, then SIGKILL if it is still there after ``timeout_s``."""
        self._stopping.set()
        if self._process.poll() is None:
            self._process.terminate()
        try:
            self._process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            log.warning("the job process did not stop in %.0f s: killed", timeout_s)
            self._process.kill()
            self._process.wait()


def cmd_jobs(args: argparse.Namespace) -> int:
    from app.core.config import get_settings
    from app.jobs.setup import running_jobs

    settings = get_settings()
    log.info("data folder %s", settings.data_dir.resolve())
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        with running_jobs(settings) as (_, runner):
            runner.start()
            log.info("running jobs (%d workers) until SIGTERM or SIGINT", settings.workers)
            stop.wait()
            log.info("stopping: a running job stays running and resumes at the next start")
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    import uvicorn

    from app.core.config import get_settings
    from app.demo import DEMO_ACCOUNTS, DEMO_POSES, seed_demo, start_follow_up

    settings = get_settings()
    log.info("data folder %s", settings.data_dir.resolve())
    poses = DEMO_POSES if args.poses is None else args.poses
    seeded = seed_demo(settings, n_poses=poses, seed=args.seed)
    if seeded is None:
        log.info("the data folder already has datasets: serving them as they are")
    else:
        start_follow_up(settings, seeded)
        log.info("the demo's jobs go on (simulate, ingest, detect, refit: see the dashboard)")
    url = f"http://{args.host}:{args.port}/"
    accounts = ", ".join(f"{u} / {p} ({r})" for u, p, r in DEMO_ACCOUNTS)
    sys.stdout.write(f"KVRes demo at {url}\nlog in as {accounts}\n")
    sys.stdout.flush()
    uvicorn.run("app.main:app", host=args.host, port=args.port, log_level="info")
    return 0


def cmd_db(args: argparse.Namespace) -> int:
    from app.core.config import get_settings
    from app.core.db import upgrade_database

    url = get_settings().resolved_database_url
    upgrade_database(url)
    log.info("database at the latest schema: %s", url)
    return 0


def _read_password(from_stdin: bool, stdin: TextIO) -> str:
    if from_stdin:
        return stdin.readline().rstrip("\r\n")
    first = getpass.getpass("password: ")
    if first != getpass.getpass("again: "):
        raise ValueError("the two passwords differ")
    return first


def _logout_everywhere(url: str, name: str) -> int:
    from app.core.db import make_engine, make_session_factory, session_scope
    from app.services.sessions import end_user_sessions
    from app.services.users import get_user_by_name

    engine = make_engine(url)
    try:
        with session_scope(make_session_factory(engine)) as session:
            user = get_user_by_name(session=session, username=name)
            if user is None:
                sys.stderr.write(f"kvres user logout: no user {name!r}\n")
                return 1
            ended = end_user_sessions(session=session, user=user)
    finally:
        engine.dispose()
    log.info("ended %d logins of %r", ended, name)
    return 0


def cmd_user(args: argparse.Namespace, *, stdin: TextIO | None = None) -> int:
    from app.core.config import get_settings
    from app.core.db import make_engine, make_session_factory, session_scope, upgrade_database
    from app.core.errors import AppError
    from app.services.users import create_user

    url = get_settings().resolved_database_url
    upgrade_database(url)
    if args.action == "logout":
        return _logout_everywhere(url, args.name)
    password = _read_password(args.password_stdin, stdin or sys.stdin)
    engine = make_engine(url)
    try:
        with session_scope(make_session_factory(engine)) as session:
            create_user(session=session, username=args.name, password=password, role=args.role)
    except (AppError, ValueError) as exc:
        sys.stderr.write(f"kvres user add: {exc}\n")
        return 1
    finally:
        engine.dispose()
    log.info("added %s %r", args.role, args.name)
    return 0
