"""``kvres ingest FOLDER [--name N] [--arm ARM.JSON]``: store a folder in the web app's database.

The same reading (:func:`app.services.ingest.read_folder`) and storing
(:func:`app.services.ingest.store_payload`) as the server's ingest job, run here at once:
a v1 dataset folder, a folder of PDS3 products, or one of Mars 2020 PDS4 products. It prints
what was stored, every problem (file and what was wrong), and what is missing (an arm model,
for a rover KVRes ships none for).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from app.cli.progress import progress_bar, stage

__all__ = ["batch_ingest", "cmd_ingest", "ingest_summary_lines"]


def ingest_summary_lines(summary: Mapping[str, Any], missing: Sequence[str] = ()) -> list[str]:
    """What ``kvres ingest`` prints of a stored payload's summary."""
    sets = ", ".join(f"{m['name']} v{m['version']}" for m in summary["model_sets"]) or "none"
    lines = [
        f"dataset {summary['dataset']!r} (id {summary['dataset_id']}, {summary['format']}): "
        f"rig {summary['rig']}, {summary['poses']} poses, camera model sets: {sets}"
    ]
    problems = summary.get("problems") or []
    for p in problems:
        where = p["file"] if p.get("line") is None else f"{p['file']} line {p['line']}"
        lines.append(f"  problem: {where}: {p['message']}")
    if problems:
        lines.append(f"  {len(problems)} problems: those items were left out, the rest stored")
    lines.extend(f"  missing: {m}" for m in missing)
    return lines


def batch_ingest(
    folder: str | Path,
    *,
    name: str | None = None,
    arm: str | None = None,
    joint_sensor: str = "hall",
    stdout: TextIO | None = None,
    as_json: bool = False,
) -> int:
    """Read ``folder`` and store it in the database of the settings; returns the exit status."""
    from app.core.config import get_settings
    from app.core.db import make_engine, make_session_factory, session_scope, upgrade_database
    from app.services.ingest import read_folder, store_payload

    url = get_settings().resolved_database_url
    upgrade_database(url)
    item = {"path": str(folder), "name": name, "arm": arm, "joint_sensor": joint_sensor}
    name_shown = Path(folder).name
    with stage(f"read {name_shown}"), progress_bar(f"read {name_shown}", unit="label") as bar:
        payload = read_folder(item, progress=bar)  # counted for PDS4 labels
    engine = make_engine(url)
    try:
        with stage("store"), session_scope(make_session_factory(engine)) as session:
            summary = store_payload(session=session, payload=payload)
    finally:
        engine.dispose()
    missing = list(payload.get("missing", []))
    if stdout is not None and as_json:
        stdout.write(json.dumps({**summary, "missing": missing}, indent=2) + "\n")
    elif stdout is not None:
        stdout.write("\n".join(ingest_summary_lines(summary, missing)) + "\n")
    return 0


def cmd_ingest(args: argparse.Namespace) -> int:
    """``kvres ingest``: the summary, nothing (``--quiet``) or JSON (``--json``)."""
    return batch_ingest(
        args.folder,
        name=args.name,
        arm=args.arm,
        joint_sensor=args.joint_sensor,
        stdout=None if args.quiet else sys.stdout,
        as_json=args.json,
    )
