"""The server-side ``kvres`` subcommands: ``serve``, ``demo``, ``db upgrade``, ``user add``,
``user logout``.

``app.cli`` parses the arguments and calls these; each returns the exit status.
"""

from __future__ import annotations

import argparse
import getpass
import logging
import sys
from typing import TextIO

__all__ = ["add_arguments", "cmd_db", "cmd_demo", "cmd_serve", "cmd_user"]

log = logging.getLogger("kvres")


def add_arguments(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``serve``, ``db`` and ``user`` subcommands to the ``kvres`` parser."""
    p = sub.add_parser("serve", help="start the review web app (data folder: KVRES_DATA_DIR)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (8000)")
    p.set_defaults(handler=cmd_serve)

    p = sub.add_parser(
        "demo",
        help="start the review web app with a simulated demo mission for both rovers "
        "(seeded when the data folder is empty)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (8000)")
    p.add_argument("--poses", type=int, default=150, help="simulated poses per rover (150)")
    p.add_argument("--seed", type=int, default=2004, help="simulation seed (2004)")
    p.set_defaults(handler=cmd_demo)

    p = sub.add_parser("db", help="database maintenance (upgrade)")
    p.add_argument("action", choices=["upgrade"], help="upgrade: apply the migrations")
    p.set_defaults(handler=cmd_db)

    p = sub.add_parser("user", help="manage reviewer accounts")
    p.add_argument(
        "action",
        choices=["add", "logout"],
        help="add: create an account; logout: end every login of the account at once",
    )
    p.add_argument("name", help="the username")
    p.add_argument("--role", choices=["reviewer", "lead", "admin"], default="reviewer")
    p.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of standard input (else prompt)",
    )
    p.set_defaults(handler=cmd_user)


# The handlers import what they use, so that ``kvres --help`` starts quickly.


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.core.config import get_settings

    settings = get_settings()
    log.info("data folder %s", settings.data_dir.resolve())
    log.info("serving on http://%s:%d/ (API docs at /docs)", args.host, args.port)
    uvicorn.run("app.main:app", host=args.host, port=args.port, log_level="info")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    import uvicorn

    from app.core.config import get_settings
    from app.demo import DEMO_ACCOUNTS, seed_demo, start_follow_up

    settings = get_settings()
    log.info("data folder %s", settings.data_dir.resolve())
    seeded = seed_demo(settings, n_poses=args.poses, seed=args.seed)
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
