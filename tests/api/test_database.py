from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from app.core.db import MIGRATIONS_DIR, make_engine, make_session_factory, upgrade_database
from app.models import Base, Pose


def test_sqlite_is_in_wal_mode_with_foreign_keys(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'sub' / 'db.sqlite3'}"
    upgrade_database(url)
    engine = make_engine(url)
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
    with make_session_factory(engine)() as session:
        session.add(
            Pose(dataset_id=999, pose_key="p", sol=1, resolution="full", joint_angles_rad=[])
        )
        with pytest.raises(IntegrityError, match="FOREIGN KEY constraint failed"):
            session.commit()
    engine.dispose()


def test_migrations_make_the_schema_of_the_models(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url)
    upgrade_database(url)  # idempotent
    engine = make_engine(url)
    tables = set(inspect(engine).get_table_names())
    engine.dispose()
    assert tables == set(Base.metadata.tables) | {"alembic_version"}


def test_models_and_migrations_do_not_drift(tmp_path: Path) -> None:
    from alembic import command

    from app.core.db import alembic_config

    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url)
    command.check(alembic_config(url))  # raises when autogenerate would find a change


def test_the_repositorys_alembic_ini_names_the_packaged_migrations() -> None:
    """``alembic revision`` from the checkout writes where the package (and the wheel) reads."""
    from alembic.config import Config
    from alembic.script import ScriptDirectory

    ini = Path(__file__).resolve().parents[2] / "alembic.ini"
    scripts = ScriptDirectory.from_config(Config(str(ini)))
    assert Path(scripts.dir).resolve() == MIGRATIONS_DIR.resolve()
    assert MIGRATIONS_DIR.parent == Path(__file__).resolve().parents[2] / "app"
