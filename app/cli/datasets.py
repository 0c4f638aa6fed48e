"""What the batch commands share: open a dataset folder, detect with a progress bar.

``kvres detect``, ``run``, ``diagnose`` and ``refit`` read a v1 dataset folder the same way:
problems the reader found are logged as warnings, the model set asked for (default: the
primary one, :func:`kvres_core.report.export.primary_model_set`) must exist, and a dataset
with no readable pose is an error naming what the command could not do.
"""

from __future__ import annotations

import logging
from pathlib import Path

from app.cli.progress import progress_bar
from kvres_core.errors import ConfigurationError
from kvres_core.io.dataset import Dataset, read_dataset
from kvres_core.pipeline import PoseResult, process_dataset
from kvres_core.report.export import primary_model_set

__all__ = ["detect_with_progress", "open_dataset"]

log = logging.getLogger("kvres.batch")


def open_dataset(
    path: str | Path, *, model_set: str | None = None, need_poses: str | None = None
) -> tuple[Dataset, str]:
    """The dataset and the name of the model set to use (``model_set``, else the primary).

    With ``need_poses`` (what the command does, ``"run"``), a dataset without a readable pose
    raises :class:`~kvres_core.errors.ConfigurationError` ``"...: no pose could be read,
    nothing to run"``; an unknown model set raises it too.
    """
    dataset = read_dataset(Path(path))
    for problem in dataset.problems:
        log.warning("%s", problem)
    try:
        name = primary_model_set(dataset, model_set)
    except KeyError as exc:
        raise ConfigurationError(str(exc.args[0])) from None
    if need_poses is not None and not dataset.poses:
        raise ConfigurationError(f"{dataset.path}: no pose could be read, nothing to {need_poses}")
    return dataset, name


def detect_with_progress(dataset: Dataset, model_set: str, workers: int | None) -> list[PoseResult]:
    """The pipeline over every pose with ``model_set``, a progress bar, and a log line."""
    with progress_bar(f"detect {model_set}") as progress:
        results = process_dataset(
            dataset, model_set_name=model_set, max_workers=workers, progress=progress
        )
    failed = [r for r in results if not r.ok]
    log.info(
        "model set %s: %d poses, %d failed%s",
        model_set,
        len(results),
        len(failed),
        f" (first: {failed[0].pose_id}: {failed[0].reason})" if failed else "",
    )
    return results
