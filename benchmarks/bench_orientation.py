"""The plate's measured normal against the truth, by view angle: rings fitted vs ellipse fits.

    python benchmarks/bench_orientation.py [--poses 60] [--seed 15] [--data DIR] [--score]
                                           [--lab-poses 18] [--drawn 8] [--face-on 8]
    python benchmarks/bench_orientation.py --found-faster 4 [--sizes-mrad 1.0,3.0]

Two simulated missions (``kvres_core.sim``, default nuisances), one at full and one at half
resolution, ``--poses`` poses each, are rendered into ``--data`` (a temporary folder by
default; datasets of the same seed and size there are reused). For every pose the tool pose
is predicted with the nominal arm and a seeded random error (``--error-mm``, ``--error-deg``,
1 sigma per axis: the arm model's error), the plate is detected in both images and
triangulated with the true camera models (so that the table measures the normal, not the
camera models), and its normal is measured from that start by:

1. ``rings (edges)``: :func:`kvres_core.detection.plate_normal.measure_plate_normal`, the shipped
method; 2. ``rings (score)``: the same unknowns with the directed-edge score maximised (only with
   ``--score``: a simplex search, about ten times slower);
3. ``ellipse (OpenCV)``: :func:`kvres_core.detection.ellipse_normal.ellipse_normal`, the baseline.

Rows: resolution and the view angle (the mean over the two cameras of the true angle between
the plate's normal and the line of sight), degrees; columns: poses (plates visible in both
images and detected), the median angle between each method's normal and the truth, degrees;
the share of the shipped method's measurements flagged observable; and, over the observable
ones, the share whose azimuth and elevation errors both lie within 2 standard errors
(``cover 2se``, about 91 % if the errors are calibrated and independent: 0.954^2), and of each
component alone (``az`` / ``el``, about 95 %).

Then, with the noise measured above at full resolution (the triangulated centre's error per
axis, the normal's per tilt component), the poses needed to find a hidden wrist (joint 5)
offset or tool rotation at 5 sigma from the position alone and from position and orientation
(one-parameter Fisher information over the mission's poses, in order, cycling:
:mod:`kvres_core.diagnosis.orientation_evidence`), and the ratio of the information per pose with
and without orientation (how many times fewer poses reach the same significance). Last, the HIPS
Table I analogue on a rendered lab session (``--lab-poses``, 0 skips it): the triad's
orientation errors against each plate's rings alone
(:func:`kvres_core.report.orientation_table.plate_table_one`), through the pipeline. And plates
drawn at set view angles from face-on (``--drawn`` per angle, 0 skips), which the missions lack.
With ``--face-on N`` (default 8, 0 skips) the main table gets rows of plates rendered near
face-on (``FACE_ON_DEG`` from the left camera's line of sight) through the mission's own true
cameras at both resolutions, at the distances and image places of the mission's plates, with
the baseline measured on the same images; flagged ones are kept and counted.

``--found-faster SEEDS`` measures the same question through the diagnosis itself
(:func:`kvres_core.diagnosis.diagnose.diagnose`, on ``tests/diagnose_scenes.py``'s synthetic
measurements, no rendering): for a hidden wrist (joint 5) offset, the fewest poses of a grid at
which the top finding is the cause (not a stand-in confounded with it, such as joint 5's link
length) with the truth within 3 of its standard errors, with the image positions alone and
with the measured normals as observations too (``--normal-deg`` per tilt component, about the
full-resolution error measured above), per seed; and over null missions, how many give a
finding.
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

from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.detection.detector import detect_fiducial
from kvres_core.detection.ellipse_normal import ellipse_normal
from kvres_core.detection.fiducials import Fiducial, mbcp, plane_basis
from kvres_core.detection.plate_normal import measure_plate_normal
from kvres_core.detection.template import build_template
from kvres_core.diagnosis.orientation_evidence import detection_z, pose_jacobians
from kvres_core.geometry.orientation import azimuth_elevation
from kvres_core.geometry.stereo import triangulate
from kvres_core.io.dataset import Dataset, read_dataset, read_image
from kvres_core.pipeline import process_pose
from kvres_core.report.orientation_table import plate_table_one
from kvres_core.sim import simulate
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
    joint_angles: np.ndarray
    attitude: np.ndarray
    position_error_m: np.ndarray
    tilt_error_rad: np.ndarray
    source: str = "mission"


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
        t0, t1 = plane_basis(truth_normal)
        tilt = np.array([t0 @ shipped.normal_in_rover, t1 @ shipped.normal_in_rover])
        rows.append(
            Row(
                pose.resolution, view, errors, shipped.observable, z_az, z_el,
                np.asarray(pose.joint_angles, dtype=np.float64),
                np.array([pose.roll_rad or 0.0, pose.pitch_rad or 0.0]),
                np.asarray(tri.points, dtype=np.float64) - np.asarray(seen[0]["xyz_m"]),
                tilt,
            )
        )  # fmt: skip
    return rows


def _median(values: list[float]) -> str:
    v = [x for x in values if math.isfinite(x)]
    return f"{np.median(v):.2f}" if v else "-"


def print_table(rows: list[Row], score: bool) -> None:
    methods = [m for m in METHODS if score or m != METHODS[1]]
    header = ["resolution", "view deg", "poses", *[f"{m} median deg" for m in methods]]
    header += ["observable", "observable median deg", "cover 2se", "az 2se", "el 2se"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for resolution in ("full", "half"):
        for low, high in BINS_DEG:
            for source in ("mission", "face-on"):
                part = [
                    r
                    for r in rows
                    if r.resolution == resolution
                    and low <= r.view_deg < high
                    and r.source == source
                ]
                if not part:
                    continue
                medians = [_median([r.errors_deg.get(m, math.nan) for r in part]) for m in methods]
                obs = [r for r in part if r.observable]
                z = np.array([[r.z_az, r.z_el] for r in obs]).reshape(-1, 2)
                within = np.abs(z) <= 2.0
                cover = f"{100 * np.mean(np.all(within, axis=1)):.0f} %" if obs else "-"
                az = f"{100 * np.mean(within[:, 0]):.0f} %" if obs else "-"
                el = f"{100 * np.mean(within[:, 1]):.0f} %" if obs else "-"
                share = f"{100 * len(obs) / len(part):.0f} % ({len(obs)})"
                obs_median = _median([r.errors_deg[METHODS[0]] for r in obs])
                label = f"{low:.0f}-{high:.0f}" + (
                    " (face-on poses)" if source != "mission" else ""
                )
                cells = [resolution, label, str(len(part)), *medians, share, obs_median]
                print("| " + " | ".join([*cells, cover, az, el]) + " |")


FACE_ON_DEG = (2.0, 6.0, 10.0, 14.0, 18.0)


def face_on_rows(
    dataset: Dataset, truth: dict[str, Any], *, per_angle: int, seed: int
) -> list[Row]:
    """Plates rendered near face-on (the missions have none) through the mission's own true
    camera pair, at both resolutions (half: the full image 2x2-averaged, measured with the
    half-resolution models), at the distances and image places of the mission's plates; the
    start is 2 mm / 2 degrees off, as for the mission's poses. The view angle is the mean of
    the two cameras', as in the missions' rows."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.fiducial_scenes import add_noise, downsample, perturb_pose, plate_pose, render

    fiducial = dataset.fiducials[0]
    world = truth["worlds"][truth["poses"][0]["world"]]
    full = [_true_camera(world[side], "full") for side in ("left", "right")]
    half = [_true_camera(world[side], "half") for side in ("left", "right")]
    places = [
        (
            np.asarray(f["sample_line"], dtype=np.float64),
            float(np.linalg.norm(np.asarray(f["xyz_m"]) - full[0].c)),
        )
        for p in truth["poses"]
        for f in p["cameras"]["left"]["fiducials"]
        if f["fiducial"] == fiducial.name and f["visible"]
    ]
    rng = np.random.default_rng(seed + 2)
    rows = []
    for angle in FACE_ON_DEG:
        for _ in range(per_angle):
            uv, distance = places[int(rng.integers(len(places)))]
            T = plate_pose(full[0], uv=uv, distance_m=distance, view_angle_deg=angle, rng=rng)
            start = perturb_pose(T, rng, translation_m=0.002, rotation_rad=math.radians(2.0))
            truth_normal = T[:3, :3] @ fiducial.unit_normal
            clean = [render(c, [fiducial], T, rng=rng) for c in full]
            for resolution, cams in (("full", full), ("half", half)):
                images = [
                    add_noise(img if resolution == "full" else downsample(img), rng)
                    for img in clean
                ]
                row = _measure_drawn(images, cams, fiducial, T, start, truth_normal, resolution)
                if row is not None:
                    rows.append(row)
    return rows


def _measure_drawn(
    images: list[np.ndarray],
    cams: list[Any],
    fiducial: Fiducial,
    T: np.ndarray,
    start: np.ndarray,
    truth_normal: np.ndarray,
    resolution: str,
) -> Row | None:
    templates = [build_template(fiducial, start, c, resolution=resolution) for c in cams]
    found = [detect_fiducial(i, t) for i, t in zip(images, templates, strict=True)]
    if not all(f.ok for f in found):
        return None
    tri = triangulate(cams[0], cams[1], found[0].detected_uv, found[1].detected_uv)
    if not bool(tri.ok):
        return None
    n0 = start[:3, :3] @ fiducial.unit_normal
    shipped = measure_plate_normal(
        images, cams, fiducial, centre_in_rover=tri.points, normal_in_rover=n0
    )
    if not shipped.ok:
        return None
    base = ellipse_normal(images, cams, templates, normal_in_rover=n0)
    errors = {
        METHODS[0]: _angle_deg(shipped.normal_in_rover, truth_normal),
        METHODS[2]: _angle_deg(base, truth_normal) if np.all(np.isfinite(base)) else math.nan,
    }
    centre = T[:3, 3]
    views = []
    for c in cams:
        origin, _ = c.unproject(c.project(centre)[0])
        to_camera = np.asarray(origin) - centre
        views.append(_angle_deg(to_camera / np.linalg.norm(to_camera), truth_normal))
    z_az, z_el = _z_scores(shipped, truth_normal)
    return Row(
        resolution, float(np.mean(views)), errors, shipped.observable, z_az, z_el,
        np.zeros(0), np.zeros(2), np.asarray(tri.points) - centre, np.zeros(2), source="face-on",
    )  # fmt: skip


POWER_CAUSES = (
    ("joint_offset[5]", "wrist (joint 5) offset", 0.1),
    ("tool_rotation[x]", "tool rotation about x", 0.1),
    ("tool_rotation[y]", "tool rotation about y", 0.1),
)
Z_FOUND = 5.0


def _poses_needed(information: np.ndarray, value_rad: float) -> str:
    """Poses (taken in order, cycling) until value / SE reaches Z_FOUND."""
    if not np.sum(information) > 0.0:
        return "never"
    total, n = 0.0, 0
    while n < 100_000:
        total += information[n % information.size]
        n += 1
        if detection_z(np.sqrt([total]), value_rad) >= Z_FOUND:
            return str(n)
    return "> 100000"


def print_power(rows: list[Row], dataset: Dataset, fiducial: Fiducial) -> None:
    """Poses needed to find a hidden wrist offset or tool rotation at 5 sigma (one-parameter
    information, each measurement whitened by the noise measured above at full resolution)."""
    full = [r for r in rows if r.resolution == "full" and r.observable and r.source == "mission"]
    if not full:
        return
    position_sigma = float(np.sqrt(np.mean([r.position_error_m**2 for r in full])))
    normal_sigma = float(np.sqrt(np.mean([r.tilt_error_rad**2 for r in full])))
    q = np.array([r.joint_angles for r in full])
    attitude = np.array([r.attitude for r in full])
    names = [name for name, _, _ in POWER_CAUSES]
    dp, dn = pose_jacobians(dataset.arm, q, fiducial, names, attitude_rad=attitude)
    normals = np.array(
        [
            np.asarray(forward_kinematics(dataset.arm, r.joint_angles).T_rover_from_tool)[:3, :3]
            @ fiducial.unit_normal
            for r in full
        ]
    )
    t0, t1 = plane_basis(normals)
    tangent = np.stack([t0, t1], axis=1)
    print(
        f"\nmeasured noise at full resolution over {len(full)} plates: position "
        f"{1000 * position_sigma:.2f} mm per axis (triangulated centre), normal "
        f"{np.degrees(normal_sigma):.2f} deg per tilt component\n"
    )
    print(
        "| hidden effect | size deg | poses to 5 sigma, position | position + orientation "
        "| information ratio |"
    )
    print("|---|---|---|---|---|")
    for k, (_, label, value_deg) in enumerate(POWER_CAUSES):
        value = np.radians(value_deg)
        info_p = np.sum(dp[..., k] ** 2, axis=1) / position_sigma**2
        info_n = np.sum(np.einsum("pij,pj->pi", tangent, dn[..., k]) ** 2, axis=1) / normal_sigma**2
        n_p, n_po = _poses_needed(info_p, value), _poses_needed(info_p + info_n, value)
        # poses needed for a given significance scale as 1 / information per pose
        total_p, total_po = float(np.sum(info_p)), float(np.sum(info_p + info_n))
        ratio = f"{total_po / total_p:.2f} x" if total_p > 1e-12 * total_po else "position: none"
        print(f"| {label} | {value_deg} | {n_p} | {n_po} | {ratio} |")


def print_lab_table(root: Path, *, poses: int, seed: int) -> None:
    """The HIPS Table I analogue on a rendered lab session: orientation from each plate's
    rings against the triad's, per model set, through the whole pipeline."""
    folder = root / "lab"
    truth_path = folder / "truth.json"
    reuse = truth_path.exists() and json.loads(truth_path.read_text()).get("seed") == seed
    if not reuse:
        simulate("lab", seed=seed, out_dir=folder, n_poses=poses)
    dataset = read_dataset(folder)
    results = {
        name: [
            process_pose(p, arm=dataset.arm, fiducials=dataset.fiducials, model_set=m)
            for p in dataset.poses
        ]
        for name, m in dataset.model_sets.items()
    }
    table = plate_table_one(results, dataset.fiducials)
    print(f"\nTable I analogue, lab session of {len(dataset.poses)} poses (triad of 3 plates):\n")
    print("| model set | from | n | azimuth deg | elevation deg | orientation deg |")
    print("|---|---|---|---|---|---|")
    for name, rows in table.items():
        for kind, label, count in (
            ("triad", "triad (3 centres)", "poses"),
            ("plate", "one plate's rings", "plates"),
        ):
            row = rows[kind]
            if not row.get(count):
                print(f"| {name} | {label} | 0 | - | - | - |")
                continue
            cells = [
                f"{row[k]['mean']:.2f} +- {row[k]['std']:.2f}"
                for k in ("azimuth_deg", "elevation_deg", "orientation_deg")
            ]
            print(f"| {name} | {label} | {row[count]} | " + " | ".join(cells) + " |")


DRAWN_ANGLES_DEG = (3.0, 8.0, 13.0, 18.0, 30.0, 50.0)


def print_drawn(per_angle: int, seed: int) -> None:
    """Plates drawn by ``tests/fiducial_scenes.py`` (a hazcam-like CAHV pair, 10 cm baseline,
    0.8 m, shot and read noise) at set view angles, face-on ones included, which the simulated
    missions do not have: median error of the shipped method and the baseline, share flagged
    observable, and the median error over the observable ones."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.fiducial_scenes import add_noise, hazcam, perturb_pose, plate_pose, render

    fiducial = mbcp()
    left, right = hazcam(c=(0.0, -0.05, 0.0)), hazcam(c=(0.0, 0.05, 0.0))
    rng = np.random.default_rng(seed)
    print("\nDrawn plates (tests/fiducial_scenes.py), full resolution:\n")
    print("| view deg | plates | rings (edges) median deg | ellipse (OpenCV) median deg "
          "| observable | observable median deg |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for angle in DRAWN_ANGLES_DEG:
        errors, base_errors, observable = [], [], []
        for _ in range(per_angle):
            uv = (512.0 + rng.uniform(-100, 100), 600.0 + rng.uniform(-60, 60))
            T = plate_pose(left, uv=uv, distance_m=0.8, view_angle_deg=angle, rng=rng)
            images = [add_noise(render(c, [fiducial], T, rng=rng), rng) for c in (left, right)]
            start = perturb_pose(T, rng, translation_m=0.002, rotation_rad=math.radians(2.0))
            truth = T[:3, :3] @ fiducial.unit_normal
            n0 = start[:3, :3] @ fiducial.unit_normal
            templates = [build_template(fiducial, start, c) for c in (left, right)]
            found = [detect_fiducial(i, t) for i, t in zip(images, templates, strict=True)]
            if not all(f.ok for f in found):
                continue
            tri = triangulate(left, right, found[0].detected_uv, found[1].detected_uv)
            shipped = measure_plate_normal(
                images, [left, right], fiducial, centre_in_rover=tri.points, normal_in_rover=n0
            )
            if not shipped.ok:
                continue
            errors.append(_angle_deg(shipped.normal_in_rover, truth))
            observable.append(shipped.observable)
            base = ellipse_normal(images, [left, right], templates, normal_in_rover=n0)
            base_errors.append(_angle_deg(base, truth) if np.all(np.isfinite(base)) else math.nan)
        seen = [e for e, o in zip(errors, observable, strict=True) if o]
        print(
            f"| {angle:.0f} (view of the left camera) | {len(errors)} | {_median(errors)} | "
            f"{_median(base_errors)} | {100 * np.mean(observable):.0f} % | {_median(seen)} |"
        )


FASTER_GRID = (10, 14, 20, 28, 40, 56, 80, 113, 160, 226)
NULL_GRID = (20, 56, 113, 226)


def _found(result: Any, cause: Any, truth: float) -> tuple[bool, bool]:
    """Whether the top finding is ``cause`` (not a stand-in confounded with it) with the truth
    within 3 of its standard errors; and whether, besides, no other cause is confounded with
    it (the data tell it apart from, say, joint 5's link length)."""
    if not result.findings or result.findings[0].cause != cause:
        return False, False
    top = result.findings[0]
    found = bool(abs(float(top.estimate[0]) - truth) <= 3.0 * float(top.stderr[0]))
    return found, found and not top.confounded_with


def print_found_faster(
    seeds: int, *, sizes_mrad: tuple[float, ...], noise_px: float, normal_deg: float
) -> None:
    """Poses needed until the diagnosis finds a hidden wrist offset, and until it tells it
    apart from every other cause, with and without the orientation observations (module
    docs); and false findings on null missions.

    Each seed's poses are one mission of ``FASTER_GRID[-1]`` poses taken in a random order, so
    that a mission of n poses is the first n of them (nested, as a mission grows)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from kvres_core.diagnosis.causes import Cause
    from kvres_core.diagnosis.diagnose import diagnose
    from kvres_core.io.dataset import ModelSet
    from kvres_core.sim import Effect
    from tests.diagnose_scenes import _rig, make_scene

    fiducials = _rig().fiducials
    cause = Cause.make("joint_offset", joint=5)
    t0 = time.perf_counter()
    # (size, criterion, with orientation) -> poses needed per seed
    needed: dict[tuple[float, int, bool], list[float]] = {}
    null_found = {False: 0, True: 0}
    null_trials = 0
    for size in (*sizes_mrad, 0.0):
        for seed in range(seeds):
            truth = (1.0 if seed % 2 == 0 else -1.0) * size * 1e-3
            effects = [] if size == 0.0 else [Effect("joint_offset", (("joint", 5),), (truth,))]
            scene = make_scene(
                effects, seed=7000 + seed, n_poses=FASTER_GRID[-1], pose_seed=seed,
                noise_px=noise_px, normal_stderr_deg=normal_deg,
            )  # fmt: skip
            w = scene.nominal
            assert w.left is not None and w.right is not None
            model_set = ModelSet("atlo", w.left, w.right)
            order = np.random.default_rng(seed).permutation(FASTER_GRID[-1])
            first = {(k, use): math.inf for k in (0, 1) for use in (False, True)}
            for n in FASTER_GRID if size > 0.0 else NULL_GRID:
                meas = scene.measurements.subset(np.sort(order[:n]))
                for use in (False, True):
                    if size > 0.0 and math.isfinite(first[(1, use)]):
                        continue
                    result = diagnose(
                        meas, arm=w.arm, fiducials=fiducials, model_set=model_set, seed=seed,
                        orientation=use, noise_ratio=1.0,  # independent noise in the two images
                    )  # fmt: skip
                    if size == 0.0:
                        null_found[use] += int(bool(result.findings))
                        null_trials += int(use)
                        continue
                    for k, ok in enumerate(_found(result, cause, truth)):
                        if ok and not math.isfinite(first[(k, use)]):
                            first[(k, use)] = n
                if size > 0.0 and all(math.isfinite(v) for v in first.values()):
                    break
            if size > 0.0:
                for key, value in first.items():
                    needed.setdefault((size, *key), []).append(value)
    print(
        f"\nFound faster, through the diagnosis: hidden wrist (joint 5) offset, {seeds} seeds, "
        f"image noise {noise_px} px, normals {normal_deg} deg per tilt component, nested "
        f"missions of {FASTER_GRID[0]}-{FASTER_GRID[-1]} poses ({time.perf_counter() - t0:.0f} s)"
        "\n"
    )
    print(
        "| offset mrad (deg) | poses until | position (median) | position + orientation "
        "| per seed |"
    )
    print("|---|---|---|---|---|")

    def cell(values: list[float]) -> str:
        finite = [v for v in values if math.isfinite(v)]
        med = float(np.median(values))
        text = f"{med:.0f}" if math.isfinite(med) else f"> {FASTER_GRID[-1]}"
        return f"{text} (found in {len(finite)} of {len(values)})"

    labels = ("the top finding, truth within 3 se", "... and confounded with no other cause")
    for size in sizes_mrad:
        for k, label in enumerate(labels):
            pos, both = needed[(size, k, False)], needed[(size, k, True)]
            pairs = ", ".join(
                f"{a:.0f}->{b:.0f}".replace("inf", f">{FASTER_GRID[-1]}")
                for a, b in zip(pos, both, strict=True)
            )
            deg = math.degrees(size * 1e-3)
            print(f"| {size} ({deg:.3f}) | {label} | {cell(pos)} | {cell(both)} | {pairs} |")
    print(
        f"\nnull missions ({null_trials} missions of {NULL_GRID} poses): with a finding, "
        f"position {null_found[False]}, position + orientation {null_found[True]}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=60, help="poses per resolution")
    parser.add_argument("--seed", type=int, default=15)
    parser.add_argument("--data", default=None, help="folder for the simulated datasets")
    parser.add_argument("--error-mm", type=float, default=2.0)
    parser.add_argument("--error-deg", type=float, default=2.0)
    parser.add_argument(
        "--score", action="store_true", help="also the score-maximising variant (slow)"
    )
    parser.add_argument("--lab-poses", type=int, default=18, help="lab session (0: none)")
    parser.add_argument("--drawn", type=int, default=8, help="drawn plates per angle (0: none)")
    parser.add_argument(
        "--face-on", type=int, default=8, metavar="N",
        help="plates per angle of FACE_ON_DEG rendered through the mission's cameras (0: none)",
    )  # fmt: skip
    parser.add_argument(
        "--found-faster", type=int, default=0, metavar="SEEDS",
        help="only the diagnosis's found-faster sweep, over SEEDS seeds (no rendering)",
    )  # fmt: skip
    parser.add_argument("--sizes-mrad", default="1.0,3.0", help="wrist offsets of the sweep")
    parser.add_argument("--noise-px", type=float, default=0.2, help="image noise of the sweep")
    parser.add_argument("--normal-deg", type=float, default=0.25, help="normal error, sweep")
    args = parser.parse_args(argv)
    if args.found_faster:
        sizes = tuple(float(v) for v in args.sizes_mrad.split(","))
        print_found_faster(
            args.found_faster, sizes_mrad=sizes, noise_px=args.noise_px,
            normal_deg=args.normal_deg,
        )  # fmt: skip
        return 0
    root = Path(args.data) if args.data else Path(tempfile.mkdtemp(prefix="kvres-orient-"))
    rows: list[Row] = []
    t0 = time.perf_counter()
    datasets = {}
    for resolution in ("full", "half"):
        folder = root / resolution
        datasets[resolution] = mission(
            folder, poses=args.poses, seed=args.seed, resolution=resolution
        )
        truth = json.loads((folder / "truth.json").read_text())
        rows += measure_dataset(datasets[resolution], truth, args)
    if args.face_on:
        truth = json.loads((root / "full" / "truth.json").read_text())
        rows += face_on_rows(datasets["full"], truth, per_angle=args.face_on, seed=args.seed)
    print(f"measured {len(rows)} plates in {time.perf_counter() - t0:.0f} s\n")
    print_table(rows, args.score)
    print_power(rows, datasets["full"], datasets["full"].fiducials[0])
    if args.lab_poses:
        print_lab_table(root, poses=args.lab_poses, seed=args.seed)
    if args.drawn:
        print_drawn(args.drawn, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
