"""Data versions: figures computed from the database, kept in memory while the data stands.

Two counters in the ``data_version`` table (:class:`app.models.DataVersion`) rise by one with
every committed transaction that wrote their kind of data:

``detections``
    datasets, poses, detections, residuals, the links of datasets to model sets;
``reviews``
    reviews, adjudications, review policies, users (names, roles), and the consensus states
    and verdict counts of detections.

A session notes what it writes, whether through the ORM (objects flushed) or by statements it
runs (``session.execute(insert(Detection) ...)``, :func:`app.core.db.upsert`,
``update(Detection)``, inserts into the tables in bulk), and raises the counters just before
it commits: the version rows are the last rows a transaction locks, so they cannot close a
lock cycle with the data rows. A rolled-back transaction raises nothing.

:class:`FigureCache` keeps computed figures under a key that includes the versions read
(:func:`current`) before the figures' own queries: a figure is reused only while no write of
its kind was committed since. Statements run on a connection, not through a session, are not
seen: only the queue's rank columns and verdict counts are written that way, by the
migrations' and the bulk loaders' backfill (:mod:`app.services.suspicion`), before any figure
is read.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, NamedTuple, TypeVar, cast

from sqlalchemy import Engine, Table, event, inspect, select, update
from sqlalchemy.orm import ORMExecuteState, Session, UOWTransaction

from app.models import (
    Adjudication,
    Dataset,
    DatasetModelSet,
    DataVersion,
    Detection,
    Pose,
    Residual,
    Review,
    ReviewPolicy,
    User,
)

__all__ = ["KINDS", "FigureCache", "Versions", "bump", "current"]

KINDS = ("detections", "reviews")
"""The counters, in the order they are raised and read."""

_OF: dict[type[Any], str] = {
    Dataset: "detections",
    Pose: "detections",
    Detection: "detections",
    Residual: "detections",
    DatasetModelSet: "detections",
    Review: "reviews",
    Adjudication: "reviews",
    ReviewPolicy: "reviews",
    User: "reviews",
}
_OF_TABLE: dict[str | None, str] = {cls.__tablename__: kind for cls, kind in _OF.items()}
# Columns of ``detection`` that follow the reviews, not the detector.
_REVIEW_COLUMNS = frozenset({"consensus", "verdict_count"})
_RANK_COLUMNS = frozenset({"suspicion_tier", "suspicion_key", "near_boundary"})
_PENDING = "kvres_data_versions"


class Versions(NamedTuple):
    """The counters as one session read them, and which database they count."""

    database: str
    detections: int
    reviews: int

    def of_detections(self) -> tuple[str, int]:
        """The key part of figures that do not change with reviews."""
        return self.database, self.detections


def current(session: Session) -> Versions:
    """The counters as the session sees them (0 for a counter not stored).

    ``database`` names the database (its URL, password hidden): one process may serve several
    (the tests do), whose counters may hold equal values. The counters of a new database start
    at a random value (the migration), so a database made again at the same URL does not meet
    the figures of the one it replaced.
    """
    rows = session.execute(select(DataVersion.name, DataVersion.value))
    stored = {name: value for name, value in rows}
    bind = session.get_bind()
    engine = bind if isinstance(bind, Engine) else bind.engine
    database = engine.url.render_as_string(hide_password=True)
    return Versions(database, int(stored.get("detections", 0)), int(stored.get("reviews", 0)))


def bump(session: Session, kinds: set[str]) -> None:
    """Raise the counters ``kinds`` by one (creating a missing one), in :data:`KINDS` order."""
    connection = session.connection()
    for kind in KINDS:
        if kind not in kinds:
            continue
        table = cast(Table, DataVersion.__table__)
        done = connection.execute(
            update(table).where(table.c.name == kind).values(value=table.c.value + 1)
        )
        if not done.rowcount:
            connection.execute(table.insert().values(name=kind, value=1))


def _note(session: Session, kinds: set[str]) -> None:
    if kinds:
        session.info.setdefault(_PENDING, set()).update(kinds)


def _kind_of_detection_change(columns: set[str]) -> set[str]:
    kinds = set()
    if columns & _REVIEW_COLUMNS:
        kinds.add("reviews")
    if columns - _REVIEW_COLUMNS - _RANK_COLUMNS:
        kinds.add("detections")
    return kinds


def _statement_kinds(state: ORMExecuteState) -> set[str]:
    table = getattr(state.statement, "table", None)
    kind = _OF_TABLE.get(getattr(table, "name", None))
    if kind is None:
        return set()
    if getattr(table, "name", None) == Detection.__tablename__ and state.is_update:
        values = getattr(state.statement, "_values", None)
        if values:
            return _kind_of_detection_change({str(getattr(k, "key", k)) for k in values})
        return set(KINDS)
    return {kind}


@event.listens_for(Session, "do_orm_execute")
def _on_statement(state: ORMExecuteState) -> None:
    """Note the kinds an INSERT, UPDATE or DELETE run by the session writes (ORM-enabled or
    on a table)."""
    if state.is_insert or state.is_update or state.is_delete:
        _note(state.session, _statement_kinds(state))


@event.listens_for(Session, "after_flush")
def _on_flush(session: Session, _context: UOWTransaction) -> None:
    """Note the kinds of the objects just flushed (the lists still hold them here)."""
    kinds: set[str] = set()
    for obj in (*session.new, *session.deleted):
        kind = _OF.get(type(obj))
        if kind is not None:
            kinds.add(kind)
    for obj in session.dirty:
        kind = _OF.get(type(obj))
        if kind is None or not session.is_modified(obj):
            continue
        if isinstance(obj, Detection):
            attrs = inspect(obj).attrs
            changed = {a.key for a in attrs if a.history.has_changes()}
            kinds |= _kind_of_detection_change(changed)
        else:
            kinds.add(kind)
    _note(session, kinds)


@event.listens_for(Session, "before_commit")
def _on_commit(session: Session) -> None:
    """Raise the counters of what the transaction wrote, last before it commits."""
    if session.new or session.dirty or session.deleted:
        session.flush()
    kinds = session.info.pop(_PENDING, None)
    if kinds:
        bump(session, kinds)


V = TypeVar("V")


class FigureCache:
    """Figures by key, the ``maxsize`` most recently used kept (thread-safe).

    The caller puts the data versions it read into the key (``(versions, ...)``): a newer
    version is a new key, and the old entries age out.
    """

    def __init__(self, maxsize: int = 32) -> None:
        self._maxsize = maxsize
        self._entries: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable, compute: Callable[[], V]) -> V:
        """The figure kept under ``key``, else ``compute()`` kept under it."""
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                value: V = self._entries[key]
                return value
            self.misses += 1
        value = compute()
        with self._lock:
            self._entries[key] = value
            self._entries.move_to_end(key)
            while len(self._entries) > self._maxsize:
                self._entries.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
