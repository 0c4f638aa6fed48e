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


def test_migrations_0003_and_0004_rank_and_flag_the_stored_detections(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    from alembic import command

    from app.core.db import alembic_config

    upgrade_database(url, "0002_i15_orientation")
    engine = make_engine(url)
    rows = [  # (residual mm or None, auto verdict, metrics JSON, verdicts)
        (12.0, "accepted", "{}", 1),
        (3.0, "rejected", '{"acceptance_margin": -0.1}', 0),
        (None, "rejected", '{"acceptance_margin": -0.9}', 2),
        (4.0, "accepted", "{}", 0),
    ]
    with engine.begin() as c:
        c.execute(
            text("INSERT INTO rig (id, name, description, created_at) VALUES (1, 'r', '', 0)")
        )
        c.execute(
            text(
                "INSERT INTO camera_model_set (id, rig_id, name, version, digest, provenance,"
                " created_at) VALUES (1, 1, 'm', 1, 'd', '', 0)"
            )
        )
        c.execute(
            text(
                "INSERT INTO dataset (id, name, rig_id, source_format, source_path, description,"
                " spec_mm, image_width, image_height, fiducials, meta_extra, created_at)"
                " VALUES (1, 'ds', 1, 'v1', '/x', '', 10, 8, 8, '[]', '{}', 0)"
            )
        )
        for user in (1, 2):
            c.execute(
                text(
                    "INSERT INTO user (id, username, password_hash, role, is_active, created_at)"
                    f" VALUES ({user}, 'u{user}', 'h', 'reviewer', 1, 0)"
                )
            )
        for i, (mm, verdict, metrics, verdicts) in enumerate(rows, start=1):
            c.execute(
                text(
                    "INSERT INTO pose (id, dataset_id, pose_key, sol, resolution,"
                    " joint_angles_rad, measurements, extra)"
                    f" VALUES ({i}, 1, 'p{i}', {i}, 'full', '[]', '[]', '{{}}')"
                )
            )
            c.execute(
                text(
                    "INSERT INTO detection (id, pose_id, model_set_id, fiducial, ok, reason,"
                    " metrics, auto_verdict, detector_config, consensus, created_at)"
                    f" VALUES ({i}, {i}, 1, 'f', 1, '', :metrics, :verdict, '{{}}',"
                    " 'unreviewed', 0)"
                ),
                {"metrics": metrics, "verdict": verdict},
            )
            if mm is not None:
                c.execute(
                    text(
                        "INSERT INTO residual (detection_id, vision_m, kinematic_m, residual_m,"
                        f" residual_mm, over_spec) VALUES ({i}, '[]', '[]', '[]', {mm}, {mm > 10})"
                    )
                )
            for user in range(1, verdicts + 1):
                c.execute(
                    text(
                        "INSERT INTO review (detection_id, user_id, verdict, comment, version,"
                        f" created_at, updated_at) VALUES ({i}, {user}, 'found', '', 1, 0, 0)"
                    )
                )
    upgrade_database(url, "0003_i17_queue_rank")
    with engine.connect() as c:
        ranked = c.execute(
            text(
                "SELECT id, suspicion_tier, suspicion_key, near_boundary, verdict_count"
                " FROM detection ORDER BY suspicion_tier, suspicion_key, id"
            )
        ).all()
    assert [tuple(r) for r in ranked] == [
        (1, 0, -12.0, 0, 1),
        (2, 1, 0.1, 1, 0),
        (3, 2, 1.0e300, 0, 2),
        (4, 3, -4.0, 0, 0),
    ]
    # 0004: whether each still needs verdicts under the default policy (2 verdicts; over the
    # spec or rejected near the boundary, or begun): 1 (1 verdict) and 2, not 3 (2 verdicts)
    # nor 4 (accepted, within the spec); with a policy of one verdict, 2 alone.
    upgrade_database(url)
    with engine.connect() as c:
        queued = c.execute(text("SELECT id FROM detection WHERE queued ORDER BY id")).all()
    assert [r.id for r in queued] == [1, 2]
    command.downgrade(alembic_config(url), "0003_i17_queue_rank")
    with engine.begin() as c:
        c.execute(
            text(
                "INSERT INTO review_policy (dataset_id, required_verdicts, review_over_spec,"
                " review_near_boundary, review_all, auto_accept_suffices, updated_at)"
                " VALUES (1, 1, 1, 1, 0, 1, 0)"
            )
        )
    upgrade_database(url)
    with engine.connect() as c:
        queued = c.execute(text("SELECT id FROM detection WHERE queued ORDER BY id")).all()
        indexes = {i["name"] for i in inspect(c).get_indexes("review")}
    assert [r.id for r in queued] == [2]
    assert "ix_review_user" in indexes
    command.downgrade(alembic_config(url), "0002_i15_orientation")
    with engine.connect() as c:
        kept = [
            c.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in ("residual", "review")
        ]
        columns = {column["name"] for column in inspect(c).get_columns("detection")}
    engine.dispose()
    assert kept == [3, 3]
    assert "suspicion_tier" not in columns


def test_upgrading_a_database_with_reviews_keeps_every_row(tmp_path: Path) -> None:
    """SQLite alters a table by copying it: with foreign keys on, dropping the old copy would
    cascade to the rows that point at it (a review's history, a detection's residual)."""
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade_database(url, "0001")
    engine = make_engine(url)
    with engine.begin() as c:
        for statement in (
            "INSERT INTO rig (id, name, description, created_at) VALUES (1, 'r', '', 0)",
            "INSERT INTO camera_model_set (id, rig_id, name, version, digest, provenance,"
            " created_at) VALUES (1, 1, 'm', 1, 'd', '', 0)",
            "INSERT INTO dataset (id, name, rig_id, source_format, source_path, description,"
            " spec_mm, image_width, image_height, fiducials, meta_extra, created_at)"
            " VALUES (1, 'ds', 1, 'v1', '/x', '', 10, 8, 8, '[]', '{}', 0)",
            "INSERT INTO user (id, username, password_hash, role, is_active, created_at)"
            " VALUES (1, 'u1', 'h', 'reviewer', 1, 0)",
            "INSERT INTO pose (id, dataset_id, pose_key, sol, resolution, joint_angles_rad,"
            " measurements, extra) VALUES (1, 1, 'p1', 1, 'full', '[]', '[]', '{}')",
            "INSERT INTO detection (id, pose_id, model_set_id, fiducial, ok, reason, metrics,"
            " auto_verdict, detector_config, created_at)"
            " VALUES (1, 1, 1, 'f', 1, '', '{}', 'accepted', '{}', 0)",
            "INSERT INTO residual (detection_id, vision_m, kinematic_m, residual_m, residual_mm,"
            " over_spec) VALUES (1, '[]', '[]', '[]', 12.0, 1)",
            "INSERT INTO review (id, detection_id, user_id, verdict, comment, version,"
            " created_at, updated_at) VALUES (1, 1, 1, 'found', 'first', 2, 0, 0)",
            "INSERT INTO review_event (review_id, detection_id, user_id, version, verdict,"
            " comment, created_at) VALUES (1, 1, 1, 1, 'not_found', '', 0)",
            "INSERT INTO review_event (review_id, detection_id, user_id, version, verdict,"
            " comment, created_at) VALUES (1, 1, 1, 2, 'found', 'first', 0)",
        ):
            c.execute(text(statement))
    upgrade_database(url)
    tables = ("detection", "residual", "review", "review_event")
    with engine.connect() as c:
        counts = [c.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in tables]
        problems = c.execute(text("PRAGMA foreign_key_check")).all()
        enforced = c.execute(text("PRAGMA foreign_keys")).scalar()
    engine.dispose()
    assert counts == [1, 1, 1, 2]
    assert problems == []
    assert enforced == 1
