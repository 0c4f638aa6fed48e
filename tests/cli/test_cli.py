from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import build_parser, main

SUBCOMMANDS = [
    "inspect",
    "simulate",
    "detect",
    "run",
    "refit",
    "diagnose",
    "serve",
    "jobs",
    "demo",
    "ingest",
]


def test_help_lists_every_subcommand() -> None:
    text = build_parser().format_help()
    for name in [*SUBCOMMANDS, "db", "user"]:
        assert name in text


def test_console_script_help_exits_zero() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0
    assert "inspect" in done.stdout


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage: kvres" in capsys.readouterr().out


def test_simulate_bad_effect_names_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", "--seed", "1", "--out", str(tmp_path), "--effect", "joint_offset:joint=9"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "kvres simulate: effect 'joint_offset:joint=9'" in err


def test_help_imports_neither_the_numerics_nor_the_database() -> None:
    code = (
        "import sys; from app.cli import build_parser; build_parser().format_help(); "
        "print(sorted(m for m in ('numpy', 'scipy', 'sqlalchemy', 'fastapi', 'cv2', 'tqdm') "
        "if m in sys.modules))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert done.stdout.strip() == "[]"


def test_serve_workers_default_one_and_refuses_zero(capsys: pytest.CaptureFixture[str]) -> None:
    assert build_parser().parse_args(["serve"]).workers == 1
    assert build_parser().parse_args(["serve", "--workers", "3"]).workers == 3
    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--workers", "0"])
    assert "argument --workers: expected at least 1, got 0" in capsys.readouterr().err
