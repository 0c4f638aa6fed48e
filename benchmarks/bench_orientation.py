"""The plate's measured normal against the truth, by view angle: rings fitted vs ellipse fits.

    python benchmarks/bench_orientation.py [--poses 60] [--seed 15] [--data DIR] [--no-score]

Two simulated missions (``kvres_core.sim``, default nuisances), one at full and one at half
resolution, ``--poses`` poses each, are rendered into ``--data`` (a temporary folder by
default; datasets of the same seed and size there are reused). For every pose the tool pose
is predicted with the nominal arm and a seeded random error (``--error-mm``, ``--error-deg``,
1 sigma per axis: the arm model's error), the plate is detected in both images and
triangulated with the true camera models (so that the table measures the normal, not the
camera models), and its normal is measured from that start by:

1. ``rings (edges)``: :func:`kvres_core.plate_normal.measure_plate_normal`, the shipped method;
2. ``rings (score)``: the same unknowns with the directed-edge score maximised (``--no-score``
   skips it, the slowest);
3. ``ellipse (OpenCV)``: :func:`kvres_core.ellipse_normal.ellipse_normal`, the baseline.

Rows: resolution and the view angle (the mean over the two cameras of the true angle between
the plate's normal and the line of sight), degrees; columns: poses (plates visible in both
images and detected), the median angle between each method's normal and the truth, degrees;
the share of the shipped method's measurements flagged observable; and, over the observable
ones, the share whose azimuth and elevation errors both lie within 2 standard errors
(``cover 2se``, about 91 % if the errors are calibrated and independent: 0.954^2), and of each
component alone (``az`` / ``el``, about 95 %).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fit_acceptance import _true_camera

from kvres_core.arm import forward_kinematics
from kvres_core.dataset import Dataset, read_dataset, read_image
from kvres_core.detect import detect_fiducial
from kvres_core.ellipse_normal import ellipse_normal
from kvres_core.orientation import azimuth_elevation
from kvres_core.plate_normal import measure_plate_normal
from kvres_core.sim import simulate
from kvres_core.stereo import triangulate
from kvres_core.template import build_template
from kvres_core.transforms import matrix_from_rotvec

BINS_DEG = ((0.0, 20.0), (20.0, 40.0), (40.0, 65.0))
METHODS = ("rings (edges)", "rings (score)", "ellipse (OpenCV)")


@dataclass
class Row:
    resolution: str
    view_deg: float
    errors_deg: dict[str, float]
    observable: bool
    z_az: float
    z_el: float


def mission(data: Path, *, poses: int, seed: int, resolution: str) -> Dataset:
    """Simulate (or reuse) a mission of one resolution in ``data``."""
    truth_path = data / "truth.json"
    if truth_path.exists():
        truth = json.loads(truth_path.read_text())
        if truth.get("seed") == seed and len(truth.get("poses", [])) == poses:
            return read_dataset(data)
    t0 = time.perf_counter()
    simulate("mission", seed=seed, out_dir=data, n_poses=poses, resolution=resolution)
    print(f"simulated {poses} {resolution}-resolution pairs in {time.perf_counter() - t0:.0f} s")
    return read_dataset(data)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), float(np.dot(a, b))))


def _z_scores(measured: Any, truth_normal: np.ndarray) -> tuple[float, float]:
    az_m, el_m = azimuth_elevation(measured.normal_in_rover)
    az_t, el_t = azimuth_elevation(truth_normal)
    d_az = (float(az_m - az_t) + math.pi) % (2 * math.pi) - math.pi
    return d_az / measured.azimuth_stderr_rad, float(el_m - el_t) / measured.elevation_stderr_rad


def measure_dataset(dataset: Dataset, truth: dict[str, Any], args: argparse.Namespace) -> list[Row]:
    rng = np.random.default_rng(args.seed + 1)
    fiducial = dataset.fiducials[0]
    by_pose = {p["pose_id"]: p for p in truth["poses"]}
    rows = []
    for pose in dataset.poses:
        entry = by_pose[pose.pose_id]
        world = truth["worlds"][entry["world"]]
        cams = [_true_camera(world[side], pose.resolution) for side in ("left", "right")]
        seen = [
            next(f for f in entry["cameras"][side]["fiducials"] if f["fiducial"] == fiducial.name)
            for side in ("left", "right")
        ]
        if not all(f["visible"] for f in seen):
            continue
        truth_normal = np.asarray(seen[0]["normal"], dtype=np.float64)
        attitude = None if pose.roll_rad is None else [pose.roll_rad, pose.pitch_rad or 0.0]
        T = forward_kinematics(dataset.arm, pose.joint_angles, attitude_rad=attitude)
        T_pred = np.asarray(T.T_rover_from_tool, dtype=np.float64).copy()
        T_pred[:3, :3] = (
            matrix_from_rotvec(rng.normal(0.0, math.radians(args.error_deg), 3)) @ (T_pred[:3, :3])
        )
        T_pred[:3, 3] += rng.normal(0.0, args.error_mm / 1000.0, 3)
        images = [read_image(p) for p in (pose.left_image, pose.right_image)]
        templates = [build_template(fiducial, T_pred, c, resolution=pose.resolution) for c in cams]
        found = [detect_fiducial(i, t) for i, t in zip(images, templates, strict=True)]
        if not all(f.ok for f in found):
            continue
        tri = triangulate(cams[0], cams[1], found[0].detected_uv, found[1].detected_uv)
        if not bool(tri.ok):
            continue
        start = T_pred[:3, :3] @ fiducial.unit_normal
        errors: dict[str, float] = {}
        shipped = measure_plate_normal(
            images, cams, fiducial, centre_in_rover=tri.points, normal_in_rover=start
        )
        if not shipped.ok:
            continue
        errors[METHODS[0]] = _angle_deg(shipped.normal_in_rover, truth_normal)
        if args.score:
            by_score = measure_plate_normal(
                images, cams, fiducial, centre_in_rover=tri.points, normal_in_rover=start,
                method="score",
            )  # fmt: skip
            errors[METHODS[1]] = _angle_deg(by_score.normal_in_rover, truth_normal)
        base = ellipse_normal(images, cams, templates, normal_in_rover=start)
        errors[METHODS[2]] = (
            _angle_deg(base, truth_normal) if np.all(np.isfinite(base)) else math.nan
        )
        z_az, z_el = _z_scores(shipped, truth_normal)
        view = float(np.mean([f["view_angle_deg"] for f in seen]))
        rows.append(Row(pose.resolution, view, errors, shipped.observable, z_az, z_el))
    return rows


def _median(values: list[float]) -> str:
    v = [x for x in values if math.isfinite(x)]
    return f"{np.median(v):.2f}" if v else "-"


def print_table(rows: list[Row], score: bool) -> None:
    methods = [m for m in METHODS if score or m != METHODS[1]]
    header = ["resolution", "view deg", "poses", *[f"{m} median deg" for m in methods]]
    header += ["observable", "cover 2se", "az 2se", "el 2se"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for resolution in ("full", "half"):
        for low, high in BINS_DEG:
            part = [r for r in rows if r.resolution == resolution and low <= r.view_deg < high]
            if not part:
                continue
            medians = [_median([r.errors_deg.get(m, math.nan) for r in part]) for m in methods]
            obs = [r for r in part if r.observable]
            z = np.array([[r.z_az, r.z_el] for r in obs]).reshape(-1, 2)
            within = np.abs(z) <= 2.0
            cover = f"{100 * np.mean(np.all(within, axis=1)):.0f} %" if obs else "-"
            az = f"{100 * np.mean(within[:, 0]):.0f} %" if obs else "-"
            el = f"{100 * np.mean(within[:, 1]):.0f} %" if obs else "-"
            share = f"{100 * len(obs) / len(part):.0f} %"
            cells = [resolution, f"{low:.0f}-{high:.0f}", str(len(part)), *medians]
            print("| " + " | ".join([*cells, share, cover, az, el]) + " |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=60, help="poses per resolution")
    parser.add_argument("--seed", type=int, default=15)
    parser.add_argument("--data", default=None, help="folder for the simulated datasets")
    parser.add_argument("--error-mm", type=float, default=2.0)
    parser.add_argument("--error-deg", type=float, default=2.0)
    parser.add_argument("--no-score", dest="score", action="store_false")
    args = parser.parse_args(argv)
    root = Path(args.data) if args.data else Path(tempfile.mkdtemp(prefix="kvres-orient-"))
    rows: list[Row] = []
    t0 = time.perf_counter()
    for resolution in ("full", "half"):
        folder = root / resolution
        dataset = mission(folder, poses=args.poses, seed=args.seed, resolution=resolution)
        truth = json.loads((folder / "truth.json").read_text())
        rows += measure_dataset(dataset, truth, args)
    print(f"measured {len(rows)} plates in {time.perf_counter() - t0:.0f} s\n")
    print_table(rows, args.score)
    return 0


if __name__ == "__main__":
    sys.exit(main())
