"""A work function for the pool tests whose worker process kills itself (kept import-light:
each new worker process imports this module)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def square_or_die(item: tuple[int, str, int]) -> int:
    """Square ``n``; the worker kills itself on ``n == die_at`` while the marker is absent
    (a marker whose name ends in ``always`` is never made, so that item always kills)."""
    n, marker, die_at = item
    if n == die_at and not os.path.exists(marker):
        if not marker.endswith("always"):
            Path(marker).touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return n * n


def process_or_die(request: dict[str, object]) -> dict[str, object]:
    """The fake detect pipeline, whose worker kills itself once on pose ``p1`` (the marker file
    named by KVRES_TEST_DIE_MARKER says it already did)."""
    marker = os.environ["KVRES_TEST_DIE_MARKER"]
    if request["pose_key"] == "p1" and not os.path.exists(marker):
        Path(marker).touch()
        os.kill(os.getpid(), signal.SIGKILL)
    from tests.api.fake_pipeline import process_pose

    return process_pose(request)  # type: ignore[arg-type]
