"""Fit the shipped automatic-acceptance rule on a simulated challenge set; print type I / II.

    .venv/bin/python benchmarks/fit_acceptance.py [--poses 250] [--seed 4100] [--work DIR]
                                                  [--out kvres_core/data/acceptance/mbcp-v1.json]
                                                  [--reuse]

The challenge set is two simulated missions (:func:`kvres_core.sim.simulate`), one at full and
one at half resolution, with every nuisance on at :data:`CHALLENGE_RATES` (about 2.5 times the
simulator's defaults). Each pose runs through the pipeline (:func:`kvres_core.pipeline.
process_dataset`) with a rule that accepts every successful search, so that each detection
keeps its metrics (ray gap included). Each detection (pose, fiducial, camera) is labelled from
truth.json: correct when within 1 px (full) or 0.5 px (half) of the true image of the plate
centre (:func:`kvres_core.detection.metrics.is_correct`), and *detectable* by
:func:`kvres_core.detection.metrics.is_detectable` of the truth: the plate is in the image, facing
the camera and not occluded, seen at most 75 deg from head-on, and its inner ring's image at least
1.5 px in minor semi-axis. The table after the rule says how many rows each clause removes.

The rule is fitted on every pose of the fitting set (seeds ``--seed`` and ``--seed + 1``) with
:func:`kvres_core.detection.acceptance.fit_acceptance` to :data:`FIT_TARGET_TYPE1`, and judged on a
held-out challenge set of the same size simulated from the next two seeds: type I, type II and
the detectable acceptance are printed for both, the held-out set per resolution. The rule is
written as ``mbcp-v1.json`` with what it was fitted on and its held-out rates. truth.json is
read here and in tests only, never by the analysis.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from kvres_core.camera import CAHV, CAHVOR, CAHVORE, CameraModel, half_resolution
from kvres_core.detection.acceptance import (
    DEFAULT_FIT_METRICS,
    AcceptanceRule,
    Threshold,
    evaluate_acceptance,
    fit_acceptance,
    write_rule,
)
from kvres_core.detection.metrics import (
    MAX_DETECTABLE_VIEW_ANGLE_DEG,
    METRIC_NAMES,
    MIN_DETECTABLE_MINOR_PX,
    is_correct,
    is_detectable,
    ring_minor_radius_px,
)
from kvres_core.io.dataset import read_dataset
from kvres_core.pipeline import PoseResult, process_dataset
from kvres_core.sim import NuisanceRates, simulate

CHALLENGE_RATES = NuisanceRates().scaled(2.5)
"""Nuisance frequencies of the challenge set: every nuisance on at 2.5 x the defaults."""

CHALLENGE_EFFECTS: dict[str, tuple[str, ...]] = {
    "full": ("joint_offset:joint=2,offset_rad=0.004",),
    "half": ("camera_rotation:camera=left,rotation_rad=[0.002,-0.003,0]",),
}
"""Hidden effects beyond the landing shift, so that prediction errors (the shift from the
prediction) and calibration errors (the ray gap) are not those of one well-known rig only."""

FIT_METRICS = tuple(m for m in DEFAULT_FIT_METRICS if m != "shift_px")
"""The metrics the rule may use: the defaults less ``shift_px``, which measures the models'
prediction error (several pixels before a refit) more than the detection's quality; the
detector already rejects a peak on the edge of its window."""

FIXED_THRESHOLDS = {
    "ray_gap_mm": Threshold("max", 20.0),
    "epipolar_departure_px": Threshold("max", 0.5),
}
"""Thresholds set, not fitted.

The ray gap measures the calibration as well as the detection: a camera turned by 0.5 degree
(the size real rovers show) moves its ray by about 10 mm at the arm's working range of about
1.2 m, and every detection after it would fail a fitted limit (fitted, it came out at 1.6 mm).
Held at 20 mm, it rejects only the gross false detections of one camera (off by tens of
pixels).

The epipolar departure (:mod:`kvres_core.geometry.epipolar`) is the ray gap with the calibration's
part taken out: the distance of the pair from the epipolar field of its neighbours in time, which
follows a moved camera. 0.5 px is the half-resolution tolerance of a correct detection; on the
fitting set it is above the departure of every correct pair (full: q99 0.15 px, largest 0.17;
half: q99 0.35 px, largest 0.48) and below 18 of the 22 wrong ones.
It is fixed rather than fitted because the metric belongs to the pair: the correct partner of
a wrong detection shares its departure, and a fit that counts each camera's detection as one
sample loosens it to keep those partners (fitted, it came out at 7 px)."""

GUARD_QUANTILE = 0.002
"""Each threshold rejects at least this share of the correct training detections (a one-class
guard); with nine metrics, about 2 % of the correct detections at most."""

GOAL_TYPE1 = 0.02
"""Issue 4's goal: type I at most 2 %, at each resolution."""

FIT_TARGET_TYPE1 = GOAL_TYPE1
"""The type I the rule is fitted to (with 90 % confidence): the goal itself. With the epipolar
departure held at 0.5 px (:data:`FIXED_THRESHOLDS`) the one-class guards alone meet it on the
fitting set (3 false of 804 accepted, a 90 % bound of 0.8 %), so the fit tightens nothing and
the rule is its guards. Before that metric, the target had to be chosen below the goal from
held-out figures (1.25 %: half resolution 2.58 % type I and 89.1 % accepted held out), and
still missed it at half resolution."""
ACCEPT_ALL = AcceptanceRule("accept-all", 1, 0.0, {})
"""Accepts every successful search: used to collect the metrics the rule is fitted on."""


def simulate_challenge(
    root: Path, *, seed: int, n_poses: int, rates: NuisanceRates = CHALLENGE_RATES
) -> list[Path]:
    """Simulate the full- and half-resolution missions of a challenge set (in parallel), with
    :data:`CHALLENGE_EFFECTS` hidden."""
    jobs = [(root / f"full-{seed}", seed, "full"), (root / f"half-{seed + 1}", seed + 1, "half")]
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = [
            pool.submit(
                simulate,
                "mission",
                seed=s,
                out_dir=path,
                n_poses=n_poses,
                resolution=resolution,
                nuisances=rates,
                effects=CHALLENGE_EFFECTS[resolution],
            )
            for path, s, resolution in jobs
        ]
        for future in futures:
            future.result()
    return [path for path, _, _ in jobs]


def _true_camera(entry: dict[str, Any], resolution: str) -> CameraModel:
    """A camera model of truth.json's worlds, at the image's resolution."""
    kind = {"CAHV": CAHV, "CAHVOR": CAHVOR, "CAHVORE": CAHVORE}[entry["class"]]
    vectors = {name: entry[name] for name in kind.vector_fields}
    scalars = {name: entry[name] for name in ("mtype", "mparm") if name in entry}
    model: CameraModel = kind(**vectors, **scalars, xdim=entry["xdim"], ydim=entry["ydim"])
    return half_resolution(model) if resolution == "half" else model


def label_detections(
    results: Sequence[PoseResult],
    truth: dict[str, Any],
    *,
    max_view_angle_deg: float = MAX_DETECTABLE_VIEW_ANGLE_DEG,
    min_minor_px: float = MIN_DETECTABLE_MINOR_PX,
) -> dict[str, Any]:
    """One row per (pose, fiducial, camera): metric columns, ``correct``, ``detectable``.

    ``detectable`` is :func:`kvres_core.detection.metrics.is_detectable` of the truth: visible, the
    true view angle, and the minor semi-axis of the true image of the innermost ring (true pose,
    true camera model at the image's resolution).

    Returns
    -------
    dict
        ``metrics`` (name -> (N,) array, with ``ok``), ``correct`` (N,), ``detectable`` (N,),
        ``visible`` (N,), ``true_view_angle_deg`` (N,), ``inner_minor_px`` (N,), ``error_px``
        (N,) (distance of the detection from the truth, NaN for a failed one), ``pose_id``,
        ``camera``, ``resolution`` (N,) and ``nuisances`` (N,) of comma-joined names.
    """
    by_pose = {p["pose_id"]: p for p in truth["poses"]}
    rows: dict[str, list[Any]] = {name: [] for name in ("ok", *METRIC_NAMES)}
    columns: dict[str, list[Any]] = {name: [] for name in _LABEL_COLUMNS}
    for result in results:
        pose = by_pose[result.pose_id]
        world = truth["worlds"][pose["world"]]
        rings = {f["name"]: min(r["radius_m"] for r in f["rings"]) for f in world["fiducials"]}
        for fiducial in result.fiducials:
            for camera in (fiducial.left, fiducial.right):
                entry = next(
                    e
                    for e in pose["cameras"][camera.camera]["fiducials"]
                    if e["fiducial"] == fiducial.fiducial
                )
                values = camera.metrics.as_dict() if camera.metrics is not None else {}
                for name in rows:
                    rows[name].append(values.get(name, 0.0 if name == "ok" else np.nan))
                true_uv = entry["sample_line"]
                found = bool(camera.ok and true_uv is not None)
                model = _true_camera(world[camera.camera], result.resolution)
                minor = ring_minor_radius_px(
                    model, entry["xyz_m"], entry["normal"], rings[fiducial.fiducial]
                )
                angle = entry["view_angle_deg"]
                columns["correct"].append(
                    found
                    and bool(
                        is_correct(camera.detected_uv, true_uv, resolution=result.resolution)  # type: ignore[arg-type]
                    )
                )
                columns["visible"].append(bool(entry["visible"]))
                columns["true_view_angle_deg"].append(np.nan if angle is None else float(angle))
                columns["inner_minor_px"].append(float(minor))
                columns["error_px"].append(
                    float(np.linalg.norm(camera.detected_uv - np.asarray(true_uv)))
                    if found
                    else np.nan
                )
                columns["pose_id"].append(result.pose_id)
                columns["camera"].append(camera.camera)
                columns["resolution"].append(result.resolution)
                columns["nuisances"].append(",".join(pose["nuisances"]))
    out: dict[str, Any] = {
        "metrics": {name: np.array(v, dtype=np.float64) for name, v in rows.items()}
    }
    out.update({name: np.array(v) for name, v in columns.items()})
    out["correct"] = out["correct"].astype(bool)
    out["visible"] = out["visible"].astype(bool)
    out["detectable"] = is_detectable(
        visible=out["visible"],
        view_angle_deg=out["true_view_angle_deg"],
        inner_minor_px=out["inner_minor_px"],
        max_view_angle_deg=max_view_angle_deg,
        min_minor_px=min_minor_px,
    )
    return out


_LABEL_COLUMNS = (
    "correct",
    "visible",
    "true_view_angle_deg",
    "inner_minor_px",
    "error_px",
    "pose_id",
    "camera",
    "resolution",
    "nuisances",
)


def collect(paths: Sequence[Path], *, max_workers: int | None = None) -> dict[str, Any]:
    """Run the pipeline (accepting everything) on each dataset and label the detections."""
    parts = []
    for path in paths:
        dataset = read_dataset(path)
        if dataset.truth_path is None:
            raise SystemExit(f"{path}: no truth.json, cannot label the detections")
        results = process_dataset(
            dataset, model_set_name="atlo", rule=ACCEPT_ALL, max_workers=max_workers
        )
        truth = json.loads(dataset.truth_path.read_text(encoding="utf-8"))
        labelled = label_detections(results, truth)
        labelled["pose_id"] = np.array([f"{path.name}/{p}" for p in labelled["pose_id"]])
        parts.append(labelled)
    out: dict[str, Any] = {
        "metrics": {
            name: np.concatenate([p["metrics"][name] for p in parts])
            for name in parts[0]["metrics"]
        }
    }
    for key in (*_LABEL_COLUMNS, "detectable"):
        out[key] = np.concatenate([p[key] for p in parts])
    return out


def subset(data: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """The rows of ``data`` where ``mask`` holds."""
    out: dict[str, Any] = {"metrics": {k: v[mask] for k, v in data["metrics"].items()}}
    out.update({k: v[mask] for k, v in data.items() if k != "metrics"})
    return out


def rates_table(rule: AcceptanceRule, parts: dict[str, dict[str, Any]]) -> list[str]:
    """Printed lines: type I, type II, detectable acceptance for each named part."""
    lines = [
        f"{'part':<16} {'n':>5} {'detectable':>10} {'accepted':>8} {'false+':>6} "
        f"{'type I':>7} {'type II':>7} {'accept/detectable':>17}"
    ]
    for name, data in parts.items():
        report = evaluate_acceptance(
            rule, data["metrics"], data["correct"], detectable=data["detectable"]
        )
        lines.append(
            f"{name:<16} {report.n:>5} {int(np.sum(data['detectable'])):>10} "
            f"{report.n_accepted:>8} {report.n_false_positive:>6} {100 * report.type1:>6.2f}% "
            f"{100 * report.type2:>6.2f}% {100 * report.detectable_acceptance:>16.1f}%"
        )
    return lines


def clauses_table(data: dict[str, Any]) -> list[str]:
    """Printed lines: how many rows each clause of detectability removes, per resolution."""
    lines = [
        f"{'resolution':<10} {'rows':>5} {'not visible':>11} {'> 75 deg':>8} {'ring < 1.5 px':>13}"
    ]
    for resolution in ("full", "half"):
        at = data["resolution"] == resolution
        visible = data["visible"] & at
        angle_ok = visible & (data["true_view_angle_deg"] <= MAX_DETECTABLE_VIEW_ANGLE_DEG)
        small = angle_ok & ~data["detectable"]
        lines.append(
            f"{resolution:<10} {int(np.sum(at)):>5} {int(np.sum(at & ~visible)):>11} "
            f"{int(np.sum(visible & ~angle_ok)):>8} {int(np.sum(small)):>13}"
        )
    return lines


def _challenge_paths(work: Path, seed: int, n_poses: int, reuse: bool) -> list[Path]:
    paths = [work / f"full-{seed}", work / f"half-{seed + 1}"]
    if reuse and all((p / "truth.json").is_file() for p in paths):
        return paths
    return simulate_challenge(work, seed=seed, n_poses=n_poses)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=250, help="poses per resolution and set")
    parser.add_argument("--seed", type=int, default=4100, help="fitting set; held-out is +2")
    parser.add_argument("--work", type=Path, default=Path("build/fit_acceptance"))
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parents[1]
        / "kvres_core"
        / "data"
        / "acceptance"
        / "mbcp-v1.json",
    )
    parser.add_argument("--reuse", action="store_true", help="reuse simulated sets in --work")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    fit_paths = _challenge_paths(args.work, args.seed, args.poses, args.reuse)
    held_paths = _challenge_paths(args.work, args.seed + 2, args.poses, args.reuse)
    simulated = time.perf_counter()
    train, test = collect(fit_paths), collect(held_paths)
    detected = time.perf_counter()

    rule = fit_acceptance(
        train["metrics"],
        train["correct"],
        target_type1=FIT_TARGET_TYPE1,
        metric_names=FIT_METRICS,
        fixed=FIXED_THRESHOLDS,
        guard_quantile=GUARD_QUANTILE,
        name="mbcp-v1",
        version=1,
        fitted_on={
            "description": (
                "simulated MER missions (kvres_core.sim), every nuisance on, full and half "
                "resolution; detections labelled correct within 1 px (full) / 0.5 px (half) "
                "of the true centre; held out: a second pair of missions of other seeds"
            ),
            "datasets": [p.name for p in fit_paths],
            "seeds": [args.seed, args.seed + 1],
            "held_out_seeds": [args.seed + 2, args.seed + 3],
            "poses_per_resolution": args.poses,
            "nuisance_rates": {k: getattr(CHALLENGE_RATES, k) for k in vars(CHALLENGE_RATES)},
            "effects": {k: list(v) for k, v in CHALLENGE_EFFECTS.items()},
            "guard_quantile": GUARD_QUANTILE,
            "detectable": {
                "max_view_angle_deg": MAX_DETECTABLE_VIEW_ANGLE_DEG,
                "min_inner_minor_px": MIN_DETECTABLE_MINOR_PX,
            },
        },
    )
    parts = {"train": train, "held-out": test}
    for resolution in ("full", "half"):
        parts[f"held-out {resolution}"] = subset(test, test["resolution"] == resolution)
    held = {
        name.removeprefix("held-out").strip() or "all": evaluate_acceptance(
            rule, data["metrics"], data["correct"], detectable=data["detectable"]
        ).as_dict()
        for name, data in parts.items()
        if name != "train"
    }
    rule = AcceptanceRule(
        rule.name,
        rule.version,
        rule.target_type1,
        rule.thresholds,
        {**rule.fitted_on, "held_out": held["all"], "held_out_by_resolution": held},
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_rule(rule, args.out)

    out = sys.stdout
    out.write(
        f"rule {rule.name} v{rule.version}, fitted to type I {100 * FIT_TARGET_TYPE1:.3g}% "
        f"(90% confidence) for a goal of {100 * GOAL_TYPE1:.0f}% per resolution:\n"
    )
    for metric, threshold in rule.thresholds.items():
        side = "<=" if threshold.sense == "max" else ">="
        out.write(f"  {metric} {side} {threshold.value:.6g}\n")
    out.write("\n".join(rates_table(rule, parts)) + "\n")
    out.write("rows each clause of detectability removes (held-out):\n")
    out.write("\n".join(clauses_table(test)) + "\n")
    out.write(
        f"simulation {simulated - start:.0f} s, detection {detected - simulated:.0f} s; "
        f"wrote {args.out}\n"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
