"""The database engine and sessions.

SQLite connections are put in WAL mode with foreign keys enforced and a busy timeout, by a
``connect`` event, so that the server and the job runner can write at the same time. The
schema is made only by the Alembic migrations (:func:`upgrade_database`), never by
``create_all``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, insert, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker

__all__ = [
    "MIGRATIONS_DIR",
    "alembic_config",
    "make_engine",
    "make_session_factory",
    "rows_of_detection",
    "session_scope",
    "upgrade_database",
    "upsert",
]

#: The Alembic scripts, shipped inside the package so that an installed KVRes can make its database.
MIGRATIONS_DIR = Path(str(resources.files("app") / "migrations"))


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA busy_timeout=30000")
    finally:
        cursor.close()


def make_engine(url: str, *, pool_size: int = 5, pool_timeout_s: float = 10.0) -> Engine:
    """An engine for ``url``; SQLite gets WAL, foreign keys and a busy timeout.

    The pool holds ``pool_size`` connections and no overflow: the server sizes it to the
    requests it runs at once, so waiting ``pool_timeout_s`` for one is the exception (and
    answered 503). The folder of an SQLite file is created when missing.
    """
    pool = {"pool_size": pool_size, "max_overflow": 0, "pool_timeout": pool_timeout_s}
    if url.startswith("sqlite") and ":memory:" in url:
        engine = create_engine(url, connect_args={"check_same_thread": False})
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    if url.startswith("sqlite"):
        engine = create_engine(
            url, connect_args={"check_same_thread": False, "timeout": 30}, **pool
        )
        database = engine.url.database
        if database and database != ":memory:":
            Path(database).parent.mkdir(parents=True, exist_ok=True)
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    return create_engine(url, pool_pre_ping=True, **pool)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep loaded objects usable after commit (and that raise the data
    versions of what they write, :mod:`app.services.versions`)."""
    import app.services.versions  # noqa: F401 - registers the sessions' write hooks

    return sessionmaker(bind=engine, expire_on_commit=False)


@contextmanager
def session_scope(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session committed on success and rolled back on error."""
    session = factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def alembic_config(url: str) -> Config:
    """The Alembic configuration of the migrations in the package, pointed at ``url``.

    Built here rather than read from an ``alembic.ini``, which an installed package does not
    have; the repository's ``alembic.ini`` points at the same folder for the ``alembic`` command.
    """
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    config.attributes["configure_logger"] = False
    return config


def upgrade_database(url: str, revision: str = "head") -> None:
    """Apply the migrations up to ``revision`` (idempotent)."""
    if url.startswith("sqlite"):
        make_engine(url).dispose()  # creates the folder of the file
    command.upgrade(alembic_config(url), revision)


def upsert(
    session: Session,
    model: type[DeclarativeBase],
    rows: Sequence[Mapping[str, Any]],
    *,
    keys: Sequence[str],
    update: Sequence[str] = (),
) -> None:
    """Insert ``rows``; where a row with the same ``keys`` exists, update ``update`` columns.

    With ``update`` empty the existing row is left alone. This is what makes per-pose writes
    idempotent: a job that resumes after a restart writes the same rows again harmlessly.
    """
    if not rows:
        return
    name = session.get_bind().dialect.name
    if name == "sqlite":
        stmt: Any = sqlite.insert(model).values(list(rows))
    elif name == "postgresql":
        stmt = postgresql.insert(model).values(list(rows))
    else:  # pragma: no cover - other back ends: plain insert
        session.execute(insert(model), list(rows))
        return
    if update:
        stmt = stmt.on_conflict_do_update(
            index_elements=list(keys), set_={c: stmt.excluded[c] for c in update}
        )
    else:
        stmt = stmt.on_conflict_do_nothing(index_elements=list(keys))
    session.execute(stmt)


_Row = TypeVar("_Row", bound=DeclarativeBase)


def rows_of_detection(session: Session, model: type[_Row], detection_id: int) -> list[_Row]:
    """The rows of ``model`` (a table with ``detection_id`` and ``id``) about one detection,
    oldest first: its reviews, their history, withdrawals, adjudications."""
    columns = model.__table__.c
    query = select(model).where(columns.detection_id == detection_id).order_by(columns.id)
    return list(session.scalars(query))
