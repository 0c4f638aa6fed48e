"""Time the curation queries on an SQLite database of N detections; print a table with the
cost over a plain listing of the same detections (the baseline, ratio 1).

    .venv/bin/python benchmarks/bench_curation.py [--detections 1000 4000] [--repeats 3]

One dataset, one model set, one detection per pose with a residual (every tenth over the
spec, every fourth rejected), two reviewers who judged half of them (a tenth disputed). Rows:

- ``list`` (baseline): the detections, most suspect first, no review filter;
- ``queue (needs my verdict)``: the default queue of a third reviewer;
- ``recompute consensus``: every detection's consensus recomputed (a policy change);
- ``curated selection``: the export's and refit's selection with its manifest.

Each row is timed ``--repeats`` times and the best is shown.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from sqlalchemy.orm import Session

from app.core.db import make_engine, make_session_factory, upgrade_database
from app.models import (
    CameraModel,
    CameraModelSet,
    Dataset,
    Detection,
    Pose,
    Residual,
    Review,
    Rig,
    User,
)
from app.services.consensus import recompute_dataset
from app.services.curated import curated_selection
from app.services.detections import QueueFilter, list_detections


def _populate(session: Session, n: int) -> tuple[Dataset, CameraModelSet, User]:
    rig = Rig(name="bench")
    session.add(rig)
    session.flush()
    model_set = CameraModelSet(
        rig_id=rig.id,
        name="atlo",
        digest="bench",
        models=[
            CameraModel(resolution="full", camera=c, model_type="CAHV", model_text="")
            for c in ("left", "right")
        ],
    )
    dataset = Dataset(
        name="bench",
        rig_id=rig.id,
        source_format="v1",
        source_path="/nowhere",
        image_width=1024,
        image_height=1024,
    )
    users = [User(username=u, password_hash="x") for u in ("ann", "bob", "cyd")]
    session.add_all([model_set, dataset, *users])
    session.flush()
    poses = [
        Pose(
            dataset_id=dataset.id,
            pose_key=f"p{i}",
            sol=i // 10,
            resolution="full",
            joint_angles_rad=[0.0] * 5,
        )
        for i in range(n)
    ]
    session.add_all(poses)
    session.flush()
    detections = [
        Detection(
            pose_id=p.id,
            model_set_id=model_set.id,
            fiducial="mbcp",
            ok=True,
            detected_left_sample=500.0,
            detected_left_line=400.0,
            detected_right_sample=480.0,
            detected_right_line=400.0,
            auto_verdict="rejected" if i % 4 == 3 else "accepted",
        )
        for i, p in enumerate(poses)
    ]
    session.add_all(detections)
    session.flush()
    for i, d in enumerate(detections):
        mm = 12.0 if i % 10 == 0 else 3.0
        session.add(
            Residual(
                detection_id=d.id,
                vision_m=[1.0, 0.0, 0.5],
                kinematic_m=[1.0, 0.0, 0.5],
                residual_m=[0.0, 0.0, mm / 1e3],
                residual_mm=mm,
                over_spec=mm > 10.0,
            )
        )
        if i % 2 == 0:
            second = "not_found" if i % 20 == 0 else "found"
            for user, verdict in ((users[0], "found"), (users[1], second)):
                session.add(Review(detection_id=d.id, user_id=user.id, verdict=verdict))
    session.flush()
    recompute_dataset(session=session, dataset_id=dataset.id)
    session.commit()
    return dataset, model_set, users[2]


def _best(function: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def _rows(session: Session, n: int, repeats: int) -> list[tuple[str, float]]:
    dataset, model_set, reviewer = _populate(session, n)
    base = QueueFilter(dataset_id=dataset.id, model_set_id=model_set.id)
    mine = QueueFilter(**{**base.__dict__, "needs_review": True, "unreviewed_by": reviewer.id})
    return [
        (
            "list",
            _best(lambda: list_detections(session=session, filters=base, limit=10**9), repeats),
        ),
        (
            "queue (needs my verdict)",
            _best(lambda: list_detections(session=session, filters=mine, limit=10**9), repeats),
        ),
        (
            "recompute consensus",
            _best(lambda: recompute_dataset(session=session, dataset_id=dataset.id), repeats),
        ),
        (
            "curated selection",
            _best(
                lambda: curated_selection(session=session, dataset=dataset, model_set=model_set),
                repeats,
            ),
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detections", type=int, nargs="+", default=[1000, 4000])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    out = sys.stdout
    out.write(f"{'detections':>10}  {'operation':<26} {'best s':>8} {'x list':>7}\n")
    for n in args.detections:
        with tempfile.TemporaryDirectory() as folder:
            url = f"sqlite:///{Path(folder) / 'bench.sqlite'}"
            upgrade_database(url)
            engine = make_engine(url)
            try:
                with make_session_factory(engine)() as session:
                    rows = _rows(session, n, args.repeats)
            finally:
                engine.dispose()
        baseline = rows[0][1]
        for name, seconds in rows:
            out.write(f"{n:>10}  {name:<26} {seconds:>8.3f} {seconds / baseline:>7.2f}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
