"""A whole dataset through the pipeline, in parallel; score maps to files."""

from __future__ import annotations

import functools
import multiprocessing
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from os import PathLike
from pathlib import Path

import numpy as np

from kvres_core.detection.acceptance import AcceptanceRule, default_rule
from kvres_core.errors import ConfigurationError
from kvres_core.io.dataset import Dataset, Measurement
from kvres_core.pipeline._consistency import judge_dataset
from kvres_core.pipeline._pose import ImageLoader, load_image, process_pose
from kvres_core.pipeline._types import DetectOptions, PoseResult

__all__ = ["process_dataset", "save_score_maps"]

Progress = Callable[[int, int], None]


# --- score maps -------------------------------------------------------------------------------


def save_score_maps(
    result: PoseResult, folder: str | PathLike[str], *, prefix: str, fine: bool = False
) -> dict[tuple[str, str], Path]:
    """Save the coarse score map (and with ``fine`` the 0.1 px map) of every detection.

    Files are ``folder/PREFIX_FIDUCIAL_CAMERA.npy`` (float32, rows = line shifts, NaN where
    the template would leave the image; KVRes Fig. 3 c) and ``..._fine.npy`` (Fig. 3 d).

    Returns
    -------
    dict
        ``{(fiducial, camera): path of the coarse map}`` for the detections that have one.
    """
    out_dir = Path(folder)
    saved: dict[tuple[str, str], Path] = {}
    for f in result.fiducials:
        for c in (f.left, f.right):
            if c.detection is None or c.detection.coarse_scores.size == 0:
                continue
            out_dir.mkdir(parents=True, exist_ok=True)
            path = out_dir / f"{prefix}_{f.fiducial}_{c.camera}.npy"
            np.save(path, np.asarray(c.detection.coarse_scores, dtype=np.float32))
            if fine and c.detection.fine_scores.size:
                fine_path = out_dir / f"{prefix}_{f.fiducial}_{c.camera}_fine.npy"
                np.save(fine_path, np.asarray(c.detection.fine_scores, dtype=np.float32))
            saved[(f.fiducial, c.camera)] = path
    return saved


# --- a whole dataset --------------------------------------------------------------------------


def _pool(max_workers: int | None) -> ProcessPoolExecutor:
    # fork is unsafe once threads (BLAS, OpenCV) exist; forkserver is cheap and safe.
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    return ProcessPoolExecutor(max_workers=max_workers, mp_context=context)


def process_dataset(
    dataset: Dataset,
    *,
    model_set_name: str,
    executor: Executor | None = None,
    max_workers: int | None = None,
    rule: AcceptanceRule | None = None,
    detect_options: DetectOptions | None = None,
    image_loader: ImageLoader = load_image,
    progress: Progress | None = None,
) -> list[PoseResult]:
    """:func:`process_pose` for every pose of a dataset, in parallel.

    Parameters
    ----------
    dataset : Dataset
    model_set_name : str
        A key of ``dataset.model_sets``.
    executor : concurrent.futures.Executor, optional
        Runs the poses (any ``concurrent.futures.Executor``). Default: a process pool of
        ``max_workers`` processes, or the calling process when ``max_workers`` is 1.
    max_workers : int, optional
        For the default pool; default the machine's CPU count.
    rule, detect_options, image_loader
        As for :func:`process_pose` (picklable when a process pool runs them). Once every pose
        is in, each stereo pair's departure from the epipolar field of the others is measured
        and the rule's thresholds on it applied (:func:`judge_dataset`).
    progress : callable(done, total), optional
        Called in the calling process as poses finish.

    Returns
    -------
    list of PoseResult
        In the order of ``dataset.poses``.

    Raises
    ------
    ConfigurationError
        When the dataset has no model set called ``model_set_name``.
    """
    if model_set_name not in dataset.model_sets:
        raise ConfigurationError(
            f"model set {model_set_name!r} is not in the dataset; it has "
            f"{sorted(dataset.model_sets)!r}"
        )
    if max_workers is not None and max_workers < 1:
        raise ValueError(f"max_workers must be at least 1, got {max_workers!r}")
    model_set = dataset.model_sets[model_set_name]
    acceptance = rule if rule is not None else default_rule()
    work = functools.partial(
        process_pose,
        arm=dataset.arm,
        fiducials=dataset.fiducials,
        model_set=model_set,
        image_loader=image_loader,
        rule=acceptance,
        detect_options=detect_options,
        spec_mm=dataset.meta.spec_mm,
    )
    by_pose: dict[str, list[Measurement]] = {}
    for m in dataset.measurements:
        by_pose.setdefault(m.pose_id, []).append(m)
    poses = dataset.poses
    total = len(poses)
    results: list[PoseResult | None] = [None] * total
    if executor is None and max_workers == 1:
        for k, pose in enumerate(poses):
            results[k] = work(pose, measurements=by_pose.get(pose.pose_id, []))
            if progress is not None:
                progress(k + 1, total)
        return judge_dataset([r for r in results if r is not None], model_set, acceptance)
    own = executor is None
    pool = _pool(max_workers) if executor is None else executor
    try:
        futures = {
            pool.submit(work, pose, measurements=by_pose.get(pose.pose_id, [])): k
            for k, pose in enumerate(poses)
        }
        for done, future in enumerate(as_completed(futures), start=1):
            results[futures[future]] = future.result()
            if progress is not None:
                progress(done, total)
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    return judge_dataset([r for r in results if r is not None], model_set, acceptance)
