"""Progress of long commands off a terminal, and what ``kvres simulate`` says it hid."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli.progress import ProgressBar, progress_bar, set_quiet, stage

REPO = Path(__file__).resolve().parents[2]


def test_off_a_terminal_progress_is_plain_lines_then_elapsed_and_rate() -> None:
    stream = io.StringIO()
    with progress_bar("detect atlo", stream=stream, interval_s=0.0) as progress:
        for done in range(1, 5):
            time.sleep(0.01)
            progress(done, 4)
    lines = stream.getvalue().splitlines()
    assert [re.sub(r", [\d.]+ s$", "", line) for line in lines[:3]] == [
        "detect atlo: 1/4 poses (25%)",
        "detect atlo: 2/4 poses (50%)",
        "detect atlo: 3/4 poses (75%)",
    ]
    match = re.fullmatch(r"detect atlo: 4 poses in ([\d.]+) s \(([\d.]+) poses/s\)", lines[3])
    assert match is not None, lines
    assert float(match[1]) >= 0.04 - 0.05 and float(match[2]) > 0
    assert "\r" not in stream.getvalue()  # no bar drawing codes in a log file


def test_progress_lines_are_spaced_by_the_interval() -> None:
    stream = io.StringIO()
    bar = ProgressBar("ingest", unit="label", stream=stream, interval_s=3600.0)
    for done in range(1, 101):
        bar(done, 100)
    bar.close()
    assert stream.getvalue().splitlines()[:-1] == []  # nothing before the hour is up
    assert re.fullmatch(r"ingest: 100 labels in [\d.]+ s \([\d.]+ labels/s\)\n", stream.getvalue())


def test_quiet_silences_bars_and_stages() -> None:
    stream = io.StringIO()
    set_quiet(True)
    try:
        with progress_bar("x", stream=stream, interval_s=0.0) as progress:
            progress(1, 2)
            progress(2, 2)
        with stage("diagnose atlo", stream=stream):
            pass
    finally:
        set_quiet(False)
    assert stream.getvalue() == ""
    with stage("diagnose atlo", stream=stream):
        pass
    assert re.fullmatch(
        r"diagnose atlo \.\.\.\ndiagnose atlo: done in [\d.]+ s\n", stream.getvalue()
    )


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> subprocess.CompletedProcess[str]:
    out = tmp_path_factory.mktemp("sim") / "m"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    args = [sys.executable, "-m", "app.cli", "simulate", "--seed", "3", "--out", str(out)]
    args += ["--poses", "2", "--resolution", "half", "--effect",
             "joint_offset:joint=3,offset_rad=0.004,onset_sol=200"]  # fmt: skip
    return subprocess.run(args, capture_output=True, text=True, env=env, check=True)


def test_simulate_off_a_terminal_ends_with_elapsed_time_and_rate(
    simulated: subprocess.CompletedProcess[str],
) -> None:
    assert re.search(
        r"^simulate mission: 2 poses in [\d.]+ s \([\d.]+ poses/s\)$", simulated.stderr, re.M
    ), simulated.stderr


def test_simulate_says_what_it_hides_and_how_to_leave_the_landing_shift_out(
    simulated: subprocess.CompletedProcess[str],
) -> None:
    lines = simulated.stdout.splitlines()
    assert re.fullmatch(r"wrote 2 poses to .* in [\d.]+ s", lines[0])
    assert lines[1].startswith("hidden effects (the truth is in truth.json")
    # merb's landing shift, (0.7, -2.1, 1.2) mrad, then the asked-for offset
    assert lines[2] == (
        " 1. camera_rotation of the right camera: rotation (+0.700, -2.100, +1.200) mrad "
        "(|rotation| 0.144°), present throughout"
    )
    assert lines[3] == (" 2. joint_offset of joint 3: offset +4.000 mrad (+0.229°), from sol 200")
    assert "--no-landing-shift leaves it out" in lines[4]
