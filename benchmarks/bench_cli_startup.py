"""Start-up time of the ``kvres`` command line: ``kvres --help`` and a subcommand's ``--help``.

    .venv/bin/python benchmarks/bench_cli_startup.py [--runs 5] [--baseline REV]

Each command runs ``--runs`` times in a fresh interpreter (wall time, median and best), and
the modules it imported are counted. ``--baseline REV`` times the command line of git revision
``REV`` too (extracted to a temporary folder, interleaved with this tree's runs so that load on
the machine falls alike on both) and prints the ratio.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMMANDS = (["--help"], ["run", "--help"], ["inspect", "--help"])
COUNT = "import sys, runpy; sys.argv = ['kvres', *sys.argv[1:]]\n" + (
    "try:\n    runpy.run_module('app.cli', run_name='__main__')\n"
    "except SystemExit:\n    pass\n"
    "print(len(sys.modules), file=sys.stderr)\n"
)


def _extract(rev: str, into: Path) -> Path:
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", rev, "app", "kvres_core"],
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return into


def _time(root: Path, args: list[str]) -> tuple[float, int]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", COUNT, *args],
        env=env,
        cwd=root,  # "-c" puts the working directory first on sys.path
        capture_output=True,
        text=True,
        check=True,
    )
    return time.perf_counter() - start, int(done.stderr.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--baseline", default=None, metavar="REV")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this tree": REPO}
        if args.baseline:
            trees[args.baseline] = _extract(args.baseline, Path(tmp))
        rows = []
        for command in COMMANDS:
            times: dict[str, list[float]] = {name: [] for name in trees}
            modules: dict[str, int] = {}
            for _ in range(args.runs):
                for name, root in trees.items():
                    seconds, modules[name] = _time(root, command)
                    times[name].append(seconds)
            for name in trees:
                rows.append((" ".join(["kvres", *command]), name, times[name], modules[name]))
    print(f"| command | tree | median s | best s | modules | median / {args.baseline or '-'} |")
    print("|---|---|---|---|---|---|")
    medians = {(r[0], r[1]): statistics.median(r[2]) for r in rows}
    for command, name, ts, count in rows:
        ratio = (
            f"{medians[(command, name)] / medians[(command, args.baseline)]:.2f}"
            if args.baseline
            else "-"
        )
        print(
            f"| {command} | {name} | {statistics.median(ts):.2f} | {min(ts):.2f} | {count} "
            f"| {ratio} |"
        )


if __name__ == "__main__":
    main()
