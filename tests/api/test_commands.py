from __future__ import annotations

import io
from pathlib import Path

import pytest
from sqlalchemy import select

from app.cli import build_parser, main
from app.cli import server as commands
from app.core.config import get_settings
from app.core.db import make_engine, make_session_factory
from app.core.security import verify_password
from app.models import User


@pytest.fixture
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("KVRES_DATA_DIR", str(tmp_path / "data"))
    get_settings.cache_clear()
    yield tmp_path / "data"
    get_settings.cache_clear()


def _users(data_dir: Path) -> list[User]:
    engine = make_engine(f"sqlite:///{data_dir / 'kvres.sqlite3'}")
    with make_session_factory(engine)() as session:
        users = list(session.scalars(select(User).order_by(User.id)))
    engine.dispose()
    return users


def test_db_upgrade_creates_the_database(data_dir: Path) -> None:
    assert main(["db", "upgrade"]) == 0
    assert (data_dir / "kvres.sqlite3").is_file()
    assert _users(data_dir) == []


def test_user_add_reads_the_password_from_stdin(data_dir: Path) -> None:
    args = build_parser().parse_args(["user", "add", "ada", "--role", "admin", "--password-stdin"])
    assert commands.cmd_user(args, stdin=io.StringIO("s3cret-password\n")) == 0
    (user,) = _users(data_dir)
    assert (user.username, user.role) == ("ada", "admin")
    assert verify_password(user.password_hash, "s3cret-password")
    assert not verify_password(user.password_hash, "wrong")


def test_user_add_twice_fails_with_reason(
    data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = build_parser().parse_args(["user", "add", "ada", "--password-stdin"])
    assert commands.cmd_user(args, stdin=io.StringIO("s3cret-password\n")) == 0
    assert commands.cmd_user(args, stdin=io.StringIO("s3cret-password\n")) == 1
    assert "kvres user add: user 'ada' already exists" in capsys.readouterr().err
    assert len(_users(data_dir)) == 1


def test_user_add_short_password_is_refused(
    data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = build_parser().parse_args(["user", "add", "bob", "--password-stdin"])
    assert commands.cmd_user(args, stdin=io.StringIO("short\n")) == 1
    assert "password must have at least 8 characters" in capsys.readouterr().err


def test_settings_refuse_a_short_secret_key_in_every_mode() -> None:
    from pydantic import ValidationError

    from app.core.config import Settings

    for environment in ("development", "production", "test"):
        with pytest.raises(ValidationError, match="KVRES_SECRET_KEY has 5 characters"):
            Settings(environment=environment, secret_key="short")


def test_user_logout_ends_every_login_of_the_account(data_dir: Path) -> None:
    from app.models import UserSession
    from app.services.sessions import start_session

    args = build_parser().parse_args(["user", "add", "ada", "--password-stdin"])
    assert commands.cmd_user(args, stdin=io.StringIO("long enough\n")) == 0
    engine = make_engine(f"sqlite:///{data_dir / 'kvres.sqlite3'}")
    factory = make_session_factory(engine)
    with factory() as session:
        user = session.scalars(select(User)).one()
        for _ in range(2):
            start_session(session=session, user=user)
        session.commit()
    assert main(["user", "logout", "ada"]) == 0
    with factory() as session:
        assert list(session.scalars(select(UserSession))) == []
    engine.dispose()
    assert main(["user", "logout", "nobody"]) == 1
