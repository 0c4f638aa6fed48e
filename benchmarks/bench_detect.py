"""Fiducial detectors side by side on a simulated challenge set: this detector, NCC, ellipses.

    python benchmarks/bench_detect.py [--pairs 200] [--seed 4] [--data DIR] [--repeat 3] [--stages]

A simulated mission (``kvres_core.sim``, every nuisance at raised rates, half resolution before
sol 160 and full after, the right camera shifted after landing) is rendered into ``--data`` (a
temporary folder by default; an existing dataset of the same seed and size there is reused).
For every pose the tool pose is predicted with the nominal arm (with deflection) and a seeded
random error of a few millimetres and milliradians (the arm model's error), and every
detector gets the same template of that prediction, the same image and the same search window:

1. ``detect_fiducial``: directed-edge template correlation (KVRes eq. 3);
2. ``detect_ncc``: ``cv2.matchTemplate`` TM_CCOEFF_NORMED with an image template rendered from
   the same prediction, paraboloid peak;
3. ``detect_ellipse``: ``cv2.Canny`` edges and ``cv2.fitEllipse`` on the ring contours.

Columns: **detected** = correct detections (within 1 px of the true centre at full resolution,
0.5 px at half) over plates truly visible and detectable (:func:`kvres_core.detection.metrics.
is_detectable` of the truth, as ``benchmarks/fit_acceptance.py`` labels them); **type I** and
**accepted** = false-positive rate and the share of detectable plates accepted and correct
after each method's own acceptance rule, every method's fitted alike: two-fold over the poses
(fitted on one half, judged on the other, both ways, pooled), with fit_acceptance's metrics and
guard, to the plain training type I ``--target-type1`` (a confidence bound would be held to it
on a fold's hundred-odd detections only by rejecting nearly everything); **median / p95
error** = centre error against the truth, pixels of that resolution, over the visible plates
the method returned a point for;
**ms / image** = median over images of the best of ``--repeat`` timed runs, all methods
interleaved on the same image (then per resolution); **x NCC** = median over images of the
method's time over NCC's on the same image. Times are single calls in one process; a dataset
is detected in parallel over poses.

``--stages`` also prints where the directed-edge detector's time goes, per resolution (median
over images of the best of ``--repeat`` runs of each stage): the score points and their
bilinear weights (:func:`kvres_core.detection.score_maps.search_points`), the integer map
(:func:`~kvres_core.detection.score_maps.coarse_map`, one ``cv2.matchTemplate``), the 0.1 px map
(:func:`~kvres_core.detection.score_maps.fine_map`), and the rest of the call (contrast, peak,
paraboloid,
runner-up, result) as the whole call less those; the template build, outside every method's
timing, for reference, warm (the ring points in the tool frame, which depend only on the
fiducial, from the cache) and cold (cache cleared first); and, per resolution, the directed
edge and NCC each with the template build added (NCC renders its image template from the same
template), with their ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fit_acceptance import FIT_METRICS, FIXED_THRESHOLDS, GUARD_QUANTILE, _true_camera

from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.detection.acceptance import (
    METRIC_SENSE,
    AcceptanceRule,
    evaluate_acceptance,
    fit_acceptance,
)
from kvres_core.detection.baselines import detect_ellipse, detect_ncc
from kvres_core.detection.detector import DEFAULT_WINDOW_PX, detect_fiducial
from kvres_core.detection.metrics import (
    detection_metrics,
    is_correct,
    is_detectable,
    ring_minor_radius_px,
)
from kvres_core.detection.score_maps import coarse_map, fine_cells, fine_map, search_points
from kvres_core.detection.template import build_template, clear_template_cache
from kvres_core.geometry.epipolar import epipolar_departures
from kvres_core.geometry.stereo import triangulate
from kvres_core.io.dataset import Dataset, read_dataset, read_image
from kvres_core.sim import NuisanceRates, simulate
from kvres_core.transforms import matrix_from_rotvec

METHODS: dict[str, Callable[..., Any]] = {
    "directed edge (KVRes)": detect_fiducial,
    "NCC (TM_CCOEFF_NORMED)": detect_ncc,
    "Canny + fitEllipse": detect_ellipse,
}

CHALLENGE = NuisanceRates(
    specular=0.15,
    saturation=0.08,
    shadow=0.15,
    occlusion=0.10,
    dust=0.10,
    low_contrast=0.10,
    edge_on=0.08,
    out_of_view=0.06,
)
"""Every nuisance of the simulator, about twice as often as in an ordinary mission."""


@dataclass
class Record:
    """One method's outcome on one image."""

    pose_index: int
    resolution: str
    visible: bool
    detectable: bool
    true_uv: np.ndarray
    detected_uv: np.ndarray
    ok: bool
    seconds: float
    metrics: dict[str, float] = field(default_factory=dict)


def challenge_set(data: Path, *, pairs: int, seed: int) -> Dataset:
    """Simulate (or reuse) the challenge mission in ``data``."""
    marker = data / "dataset.json"
    if marker.exists():
        meta = json.loads(marker.read_text())
        truth = json.loads((data / "truth.json").read_text())
        if truth.get("seed") == seed and len(truth.get("poses", [])) == pairs:
            print(f"reusing {meta['name']} in {data}")
            return read_dataset(data)
    t0 = time.perf_counter()
    simulate("mission", seed=seed, out_dir=data, n_poses=pairs, nuisances=CHALLENGE)
    print(f"simulated {pairs} pairs in {time.perf_counter() - t0:.0f} s into {data}")
    return read_dataset(data)


def predicted_tool_poses(
    dataset: Dataset, rng: np.random.Generator, *, translation_m: float, rotation_rad: float
) -> list[np.ndarray]:
    """Nominal arm with deflection, then a random error of the given sizes (1 sigma per axis)."""
    out = []
    for pose in dataset.poses:
        attitude = None if pose.roll_rad is None else [pose.roll_rad, pose.pitch_rad or 0.0]
        T = forward_kinematics(
            dataset.arm, pose.joint_angles, attitude_rad=attitude
        ).T_rover_from_tool.copy()
        T[:3, :3] = matrix_from_rotvec(rng.normal(0.0, rotation_rad, 3)) @ T[:3, :3]
        T[:3, 3] += rng.normal(0.0, translation_m, 3)
        out.append(T)
    return out


STAGES = (
    "template build",
    "template, cold",
    "score points",
    "integer map",
    "0.1 px map",
    "rest of the call",
)


def stage_seconds(
    image: np.ndarray, template: Any, window: int, repeat: int, build: Callable[[], Any]
) -> dict[str, float]:
    """Best of ``repeat`` runs of each stage of ``detect_fiducial`` (default options)."""
    img = np.asarray(image)
    half = window // 2
    steps = 0.1 * np.arange(-10, 11)
    n_cells = fine_cells(steps.size, 10)

    def points() -> Any:
        return search_points(template, steps_per_px=10, n_cells=n_cells)

    pts = points()
    coarse = coarse_map(img, pts, half)
    j, i = divmod(int(coarse.raw.argmax()), window)
    shift = (float(i - half), float(j - half))

    def cold() -> Any:
        clear_template_cache()  # what depends only on the fiducial, made anew
        return build()

    stages: dict[str, Callable[[], Any]] = {
        "template build": build,
        "template, cold": cold,
        "score points": points,
        "integer map": lambda: coarse_map(img, pts, half),
        "0.1 px map": lambda: fine_map(img, pts, coarse, half, shift, steps),
        "whole call": lambda: detect_fiducial(img, template, window_px=window),
    }
    best = dict.fromkeys(stages, math.inf)
    for _ in range(repeat):
        for name, stage in stages.items():
            t0 = time.perf_counter()
            stage()
            best[name] = min(best[name], time.perf_counter() - t0)
    parts = best["score points"] + best["integer map"] + best["0.1 px map"]
    best["rest of the call"] = best.pop("whole call") - parts
    return best


def add_epipolar_departures(records: list[Record], dataset: Dataset) -> None:
    """Each pair's departure from the epipolar field of the other poses (the metric
    :func:`kvres_core.pipeline.process_dataset` adds), for both records of the pair, per
    resolution: one method's records, in pose order, left then right."""
    model_set = dataset.model_sets["atlo"]
    for resolution in ("full", "half"):
        pairs = [
            (left, right)
            for left, right in zip(records[0::2], records[1::2], strict=True)
            if left.resolution == resolution and left.ok and right.ok
        ]
        for left, right in zip(records[0::2], records[1::2], strict=True):
            for record in (left, right):
                record.metrics.setdefault("epipolar_departure_px", math.nan)
        if not pairs:
            continue
        departures = epipolar_departures(
            *model_set.for_resolution(resolution),
            np.array([left.detected_uv for left, _ in pairs]),
            np.array([right.detected_uv for _, right in pairs]),
            np.array([dataset.poses[left.pose_index].sol for left, _ in pairs], dtype=float),
        )
        for (left, right), departure in zip(pairs, departures, strict=True):
            left.metrics["epipolar_departure_px"] = float(departure)
            right.metrics["epipolar_departure_px"] = float(departure)


def run(args: argparse.Namespace) -> dict[str, list[Record]]:
    data = Path(args.data) if args.data else Path(tempfile.mkdtemp(prefix="kvres-bench-"))
    dataset = challenge_set(data, pairs=args.pairs, seed=args.seed)
    truth = json.loads(Path(dataset.truth_path or data / "truth.json").read_text())
    truth_by_pose = {p["pose_id"]: p for p in truth["poses"]}
    model_set = dataset.model_sets["atlo"]
    fiducial = dataset.fiducials[0]
    rng = np.random.default_rng(args.seed + 1)
    predictions = predicted_tool_poses(
        dataset, rng, translation_m=args.error_mm / 1000.0, rotation_rad=args.error_mrad / 1000.0
    )
    records: dict[str, list[Record]] = {name: [] for name in METHODS}
    stages: dict[str, list[dict[str, float]]] = {"full": [], "half": []}
    names = list(METHODS)
    for k, (pose, T) in enumerate(zip(dataset.poses, predictions, strict=True)):
        cameras = model_set.for_resolution(pose.resolution)
        window = args.window or DEFAULT_WINDOW_PX[pose.resolution]
        pair: dict[str, list[Record]] = {name: [] for name in names}
        for side, camera, path in (
            ("left", cameras[0], pose.left_image),
            ("right", cameras[1], pose.right_image),
        ):
            entry = next(
                f
                for f in truth_by_pose[pose.pose_id]["cameras"][side]["fiducials"]
                if f["fiducial"] == fiducial.name
            )
            true_uv = np.array(entry["sample_line"] or [np.nan, np.nan], dtype=np.float64)
            world = truth["worlds"][truth_by_pose[pose.pose_id]["world"]]
            inner_m = min(
                r["radius_m"]
                for f in world["fiducials"]
                if f["name"] == fiducial.name
                for r in f["rings"]
            )
            angle = entry["view_angle_deg"]
            detectable = bool(
                is_detectable(
                    visible=bool(entry["visible"]),
                    view_angle_deg=np.nan if angle is None else float(angle),
                    inner_minor_px=ring_minor_radius_px(
                        _true_camera(world[side], pose.resolution),
                        entry["xyz_m"],
                        entry["normal"],
                        inner_m,
                    ),
                )
            )
            image = read_image(path)
            template = build_template(fiducial, T, camera, resolution=pose.resolution)
            best = dict.fromkeys(names, math.inf)
            results: dict[str, Any] = {}
            for rep in range(args.repeat):
                order = names[(k + rep) % len(names) :] + names[: (k + rep) % len(names)]
                for name in order:
                    t0 = time.perf_counter()
                    results[name] = METHODS[name](image, template, window_px=window)
                    best[name] = min(best[name], time.perf_counter() - t0)
            if args.stages and template.ok and results[names[0]].ok:
                row = stage_seconds(
                    image,
                    template,
                    window,
                    args.repeat,
                    lambda T=T, camera=camera, res=pose.resolution: build_template(
                        fiducial, T, camera, resolution=res
                    ),
                )
                # Each method with the template it needs (NCC renders its image from it).
                for name in names[:2]:
                    row[f"with template: {name}"] = best[name] + row["template build"]
                stages[pose.resolution].append(row)
            for name in names:
                detection = results[name]
                if name == names[0]:
                    metrics = detection_metrics(image, template, detection, camera=camera).as_dict()
                else:
                    metrics = detection.metrics()
                pair[name].append(
                    Record(
                        pose_index=k,
                        resolution=pose.resolution,
                        visible=bool(entry["visible"]),
                        detectable=detectable,
                        true_uv=true_uv,
                        detected_uv=np.asarray(detection.detected_uv, dtype=np.float64),
                        ok=bool(detection.ok) and template.ok,
                        seconds=best[name] if template.ok else math.nan,
                        metrics=metrics,
                    )
                )
        # The pair's ray gap and (after the loop) its epipolar departure: metrics every method
        # can use.
        for name in names:
            left, right = pair[name]
            gap_mm = math.nan
            if left.ok and right.ok:
                tri = triangulate(cameras[0], cameras[1], left.detected_uv, right.detected_uv)
                gap_mm = 1000.0 * float(tri.ray_gap_m)
            for record in pair[name]:
                record.metrics["ray_gap_mm"] = gap_mm
            records[name].extend(pair[name])
        if (k + 1) % 25 == 0:
            print(f"  {k + 1}/{len(dataset.poses)} pairs")
    for name in names:
        add_epipolar_departures(records[name], dataset)
    if args.stages:
        print(
            "\ndirected edge, where the time goes (ms per image, median; template build is not "
            "part of any method's time)"
        )
        print(f"| {'stage':18s} | full  | half  |")
        print("|--------------------|-------|-------|")
        for stage in STAGES:
            cells = [
                f"{1000 * float(np.median([row[stage] for row in stages[res]])):5.3f}"
                if stages[res]
                else "  -  "
                for res in ("full", "half")
            ]
            print(f"| {stage:18s} | {cells[0]} | {cells[1]} |")
        edge, ncc = (f"with template: {name}" for name in names[:2])
        for res in ("full", "half"):
            if stages[res]:
                ratio = np.median([row[edge] / row[ncc] for row in stages[res]])
                ms = [1000 * float(np.median([row[k] for row in stages[res]])) for k in (edge, ncc)]
                print(
                    f"{res}: {names[0]} + template {ms[0]:.3f} ms, {names[1]} + template "
                    f"{ms[1]:.3f} ms per image (median); x NCC with templates {ratio:.2f}"
                )
    return records


def summarise(records: list[Record], *, target_type1: float, seed: int) -> dict[str, float]:
    n = len(records)
    resolution = np.array([r.resolution for r in records])
    visible = np.array([r.visible for r in records])
    ok = np.array([r.ok for r in records])
    detected = np.array([r.detected_uv for r in records])
    truth = np.array([r.true_uv for r in records])
    correct = np.zeros(n, dtype=bool)
    for res in ("full", "half"):
        rows = resolution == res
        if np.any(rows):
            correct[rows] = is_correct(detected[rows], np.nan_to_num(truth[rows]), resolution=res)
    correct &= visible & ok
    error = np.linalg.norm(detected - truth, axis=1)

    # Acceptance: each method's own metrics, fitted on half the poses and judged on the other,
    # both ways; the two held-out halves pooled.
    detectable = np.array([r.detectable for r in records])
    columns = {
        name: np.array([r.metrics.get(name, math.nan) for r in records], dtype=np.float64)
        for name in ("ok", *METRIC_SENSE)
    }
    usable = [m for m in FIT_METRICS if np.any(np.isfinite(columns[m][ok]))]
    poses = np.array([r.pose_index for r in records])
    order = np.random.default_rng(seed).permutation(np.unique(poses))
    first = np.isin(poses, order[: order.size // 2])
    accepted = np.zeros(n, dtype=bool)
    for train in (first, ~first):
        rule = fit_acceptance(
            {m: c[train] for m, c in columns.items()},
            correct[train],
            target_type1=target_type1,
            metric_names=usable,
            fixed={m: t for m, t in FIXED_THRESHOLDS.items() if m in usable},
            confidence=None,
            guard_quantile=GUARD_QUANTILE,
        )
        held = ~train
        accepted[held] = rule.accept({m: c[held] for m, c in columns.items()})
    report = evaluate_acceptance(
        AcceptanceRule("judged", 1, target_type1, {}),
        {"ok": accepted.astype(np.float64)},
        correct,
        detectable=detectable,
    )
    out = {
        "images": float(n),
        "visible": float(np.sum(visible)),
        "detected": float(np.sum(correct & detectable) / max(1, np.sum(detectable))),
        "type1": report.type1,
        "accepted": report.detectable_acceptance,
        "ms": 1000.0 * float(np.nanmedian([r.seconds for r in records])),
    }
    for res in ("full", "half"):
        rows = visible & ok & (resolution == res)
        out[f"median_{res}"] = float(np.median(error[rows])) if np.any(rows) else math.nan
        out[f"p95_{res}"] = float(np.percentile(error[rows], 95)) if np.any(rows) else math.nan
        out[f"n_{res}"] = float(np.sum(visible & (resolution == res)))
        out[f"detectable_{res}"] = float(np.sum(detectable & (resolution == res)))
        seconds = [r.seconds for r in records if r.resolution == res]
        out[f"ms_{res}"] = 1000.0 * float(np.nanmedian(seconds)) if seconds else math.nan
    return out


def table(summary: dict[str, dict[str, float]]) -> str:
    head = (
        f"| {'method':24s} | detected | type I | accepted | median full px | p95 full px "
        f"| median half px | p95 half px | ms / image | x NCC | ms full, half |"
    )
    rule = "|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|"
    lines = [head, rule]
    for name, s in summary.items():
        lines.append(
            f"| {name:24s} | {100 * s['detected']:7.1f}% | {100 * s['type1']:5.1f}% "
            f"| {100 * s['accepted']:7.1f}% | {s['median_full']:14.3f} | {s['p95_full']:11.3f} "
            f"| {s['median_half']:14.3f} | {s['p95_half']:11.3f} | {s['ms']:10.2f} "
            f"| {s['x_ncc']:5.2f} | {s['ms_full']:5.2f}, {s['ms_half']:5.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=200, help="stereo pairs (poses)")
    parser.add_argument("--seed", type=int, default=4)
    parser.add_argument("--data", help="dataset folder (reused when it holds the same set)")
    parser.add_argument("--window", type=int, default=None, help="search window, odd px")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per image")
    parser.add_argument("--error-mm", type=float, default=4.0, help="prediction error, 1 sigma")
    parser.add_argument("--error-mrad", type=float, default=5.0, help="prediction error, 1 sigma")
    parser.add_argument("--target-type1", type=float, default=0.02)
    parser.add_argument(
        "--stages", action="store_true", help="also time the directed edge's stages"
    )
    args = parser.parse_args()
    t0 = time.perf_counter()
    records = run(args)
    summary = {
        name: summarise(rows, target_type1=args.target_type1, seed=args.seed)
        for name, rows in records.items()
    }
    ncc_seconds = np.array([r.seconds for r in records["NCC (TM_CCOEFF_NORMED)"]])
    for name, rows in records.items():
        ratio = np.array([r.seconds for r in rows]) / ncc_seconds
        summary[name]["x_ncc"] = float(np.nanmedian(ratio))
    any_rows = next(iter(summary.values()))
    print(
        f"\n{args.pairs} pairs (seed {args.seed}), {int(any_rows['images'])} images, "
        f"{int(any_rows['visible'])} with the plate visible ({int(any_rows['n_full'])} full, "
        f"{int(any_rows['n_half'])} half resolution; detectable {int(any_rows['detectable_full'])}"
        f" full, {int(any_rows['detectable_half'])} half); prediction error {args.error_mm} mm, "
        f"{args.error_mrad} mrad (1 sigma per axis); type I target {args.target_type1:.0%}; "
        f"{time.perf_counter() - t0:.0f} s\n"
    )
    print(table(summary))


if __name__ == "__main__":
    main()
