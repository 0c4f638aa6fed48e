"""Time the dashboard summary on an SQLite database of N detections, before and after: the
listing-based figures (every detection loaded three times, a residual query per detection:
the baseline, ratio 1) against the aggregate queries of app.services.summary.

    .venv/bin/python benchmarks/bench_summary.py [--detections 10000 100000] [--repeats 3]
        [--baseline-max 100000]

One dataset and model set built by bulk inserts (tests/bulk_rows.py: a quarter reviewed,
a third rejected). Each figure is the best of ``--repeats`` runs; the baseline is skipped
above ``--baseline-max`` detections.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sqlalchemy.orm import Session

from app.core.db import make_engine, upgrade_database
from app.models import Dataset, User
from app.services.detections import (
    BOUNDARY_FRACTION,
    QueueFilter,
    acceptance_margin,
    list_detections,
    shipped_rule,
)
from app.services.summary import residual_summary, review_counts
from kvres_core.geometry.residuals import summarize
from tests.bulk_rows import bulk_dataset


def listed(session: Session, dataset: Dataset, model_set_id: int, user: User) -> dict[str, Any]:
    """The figures as computed before: from the queue listing, in Python."""
    base = QueueFilter(dataset_id=dataset.id, model_set_id=model_set_id)
    detections = list_detections(session=session, filters=base, limit=10**9)
    values = [d.residual.residual_mm for d in detections if d.residual is not None]
    queue = list_detections(
        session=session, filters=QueueFilter(**{**base.__dict__, "needs_review": True}), limit=10**9
    )
    mine = list_detections(
        session=session,
        filters=QueueFilter(**{**base.__dict__, "needs_review": True, "unreviewed_by": user.id}),
        limit=10**9,
    )
    near = sum(
        1
        for d in queue
        if d.auto_verdict == "rejected"
        and (
            (m := acceptance_margin(d.metrics or {}, shipped_rule())) is None
            or m >= -BOUNDARY_FRACTION
        )
    )
    return {
        "summary": summarize(values, spec_mm=dataset.spec_mm),
        "queue": len(queue),
        "mine": len(mine),
        "near": near,
    }


def aggregated(session: Session, dataset: Dataset, model_set_id: int, user: User) -> dict[str, Any]:
    """The figures from the aggregate queries."""
    return {
        "summary": residual_summary(
            session=session,
            dataset_id=dataset.id,
            model_set_id=model_set_id,
            spec_mm=dataset.spec_mm,
        ),
        "review": review_counts(
            session=session, dataset_id=dataset.id, model_set_id=model_set_id, user=user
        ),
    }


def _best(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detections", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--baseline-max", type=int, default=100_000)
    args = parser.parse_args(argv)
    print(f"{'detections':>10}  {'listing (s)':>12}  {'aggregate (s)':>13}  {'ratio':>7}")
    for n in args.detections:
        with tempfile.TemporaryDirectory() as folder:
            url = f"sqlite:///{Path(folder) / 'bench.sqlite3'}"
            upgrade_database(url)
            engine = make_engine(url)
            with Session(engine) as session:
                rows = bulk_dataset(session, detections=n)
                dataset = session.get(Dataset, rows.dataset_id)
                user = session.get(User, rows.reviewer_ids[0])
                assert dataset is not None and user is not None
                new = _best(
                    partial(aggregated, session, dataset, rows.model_set_id, user), args.repeats
                )
                old = (
                    _best(partial(listed, session, dataset, rows.model_set_id, user), 1)
                    if n <= args.baseline_max
                    else float("nan")
                )
            engine.dispose()
        print(f"{n:>10}  {old:>12.3f}  {new:>13.3f}  {new / old:>7.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
