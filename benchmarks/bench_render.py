"""Render time per stereo pair of the simulator, by stage, on one core.

    .venv/bin/python benchmarks/bench_render.py [--pairs 40] [--rig merb] [--baseline REV]
                                                [--example docs/images/sim_hazcam_pair.png]

Prints one table: the one-off cost per camera (rays and background), then per pair the
ray-cast scene (radiance), the sensor (blur, noise, quantisation), PNG encoding, and the
total, with the pairs per minute that follows. Times are CPU seconds of this process, with
OpenCV held to one thread, so that other work on the machine disturbs them little.

``--baseline REV`` also times the simulator of git revision ``REV`` (its ``kvres_core`` is
extracted to a temporary folder and run in a subprocess, one after the other on the same
poses) and prints the ratio of each stage. ``--example PATH`` writes the README's example
instead: the full- and half-resolution left/right frames of one placement, in a 2 x 2 grid
at half scale, 8-bit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from kvres_core.sim import mer_rig, true_world
from kvres_core.sim.background import Site
from kvres_core.sim.imaging import Exposure, Sensor, blur, downsample_2x2, expose, quantise
from kvres_core.sim.poses import sample_poses
from kvres_core.sim.render import Renderer, build_scene
from kvres_core.sim.scenario import sun_direction
from kvres_core.sim.scene import Lighting

STAGES = ("setup", "scene", "sensor", "png")
LABELS = {
    "setup": "rays + background, both cameras",
    "scene": "scene ray-cast per pair",
    "sensor": "sensor per pair",
    "png": "PNG encoding per pair",
}


def _writer() -> Any:
    try:
        from kvres_core.sim.generate import write_frame

        return write_frame
    except ImportError:  # an older simulator: the dataset writer at zlib level 1
        from kvres_core.io.dataset import write_image

        return lambda path, image: write_image(path, image, compression=1)


def measure(n_pairs: int, rig_name: str) -> dict[str, float]:
    """CPU seconds: ``setup`` once, the other stages per pair."""
    cv2.setNumThreads(1)
    rig = mer_rig(rig_name)
    world = true_world(rig, (), 0)
    sensor = Sensor()
    site = Site(seed=1)
    rng = np.random.default_rng(0)
    poses = sample_poses(rig, {"placement": n_pairs}, np.random.default_rng(0)).joint_angles
    write = _writer()
    renderer = Renderer(rig)
    t0 = time.process_time()
    for model in (world.left, world.right):
        renderer.background(model, site)
    times = dict.fromkeys(STAGES, 0.0)
    times["setup"] = time.process_time() - t0
    with tempfile.TemporaryDirectory() as tmp:
        for k, q in enumerate(poses):
            light = Lighting(sun=sun_direction(10.0 + 5.0 * k / max(n_pairs - 1, 1)))
            t0 = time.process_time()
            prims, plates = build_scene(rig, world, q)
            radiance = [
                renderer.render(m, site, prims, plates, light) for m in (world.left, world.right)
            ]
            t1 = time.process_time()
            images = [
                quantise(expose(blur(r, sensor.blur_sigma_px), Exposure(), sensor, rng), sensor)
                for r in radiance
            ]
            t2 = time.process_time()
            for side, image in zip("LR", images, strict=True):
                write(Path(tmp) / f"{k}{side}.png", image)
            t3 = time.process_time()
            times["scene"] += (t1 - t0) / n_pairs
            times["sensor"] += (t2 - t1) / n_pairs
            times["png"] += (t3 - t2) / n_pairs
    return times


def _baseline(rev: str, n_pairs: int, rig_name: str) -> dict[str, float]:
    """The same measurement with the simulator of git revision ``rev``."""
    root = Path(__file__).resolve().parent.parent
    archive = subprocess.run(
        ["git", "archive", rev, "kvres_core"], cwd=root, check=True, capture_output=True
    ).stdout
    with tempfile.TemporaryDirectory() as tmp:
        with tarfile.open(fileobj=BytesIO(archive)) as tar:
            tar.extractall(tmp, filter="data")
        env = {**os.environ, "PYTHONPATH": tmp}
        out = subprocess.run(
            [sys.executable, __file__, "--pairs", str(n_pairs), "--rig", rig_name, "--json"],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    return dict(json.loads(out.strip().splitlines()[-1]))


def _total(times: dict[str, float]) -> float:
    return times["scene"] + times["sensor"] + times["png"]


def write_example(path: Path, rig_name: str) -> None:
    """The README's example: one placement, full and half resolution, both cameras."""
    rig = mer_rig(rig_name)
    world = true_world(rig, (), 0)
    sensor = Sensor()
    rng = np.random.default_rng(2)
    # of a few placements, the one whose plate is nearest the middle of the left frame
    draws = sample_poses(rig, {"placement": 12}, np.random.default_rng(4)).joint_angles
    scenes = [build_scene(rig, world, q) for q in draws]
    where = np.array([world.left.project(plates[0].centre)[0] for _, plates in scenes])
    prims, plates = scenes[int(np.argmin(np.linalg.norm(where - [512.0, 420.0], axis=1)))]
    renderer = Renderer(rig)
    light = Lighting(sun=sun_direction(14.6))
    tiles = []
    for resolution in ("full", "half"):
        row = []
        for model in (world.left, world.right):
            radiance = renderer.render(model, Site(seed=3), prims, plates, light)
            dn = expose(blur(radiance, sensor.blur_sigma_px), Exposure(), sensor, rng)
            if resolution == "half":
                dn = downsample_2x2(dn)
            image = quantise(dn, sensor, bit_depth=8)
            row.append(cv2.resize(image, (400, 400), interpolation=cv2.INTER_AREA))
        tiles.append(np.hstack(row))
    grid = np.vstack(tiles)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), grid, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--pairs", type=int, default=40)
    parser.add_argument("--rig", default="merb")
    parser.add_argument("--baseline", metavar="REV", help="also time git revision REV")
    parser.add_argument("--example", type=Path, metavar="PATH", help="write the example image")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.example is not None:
        write_example(args.example, args.rig)
        return
    times = measure(args.pairs, args.rig)
    if args.json:
        print(json.dumps(times))
        return
    base = _baseline(args.baseline, args.pairs, args.rig) if args.baseline else None
    print(f"rig {args.rig}, {args.pairs} pairs of 1024x1024, CPU seconds on one thread")
    head = f"{'stage':<34}{'seconds':>10}"
    if base is not None:
        head += f"{args.baseline:>12}{'speed-up':>10}"
    print(head)
    rows = [(LABELS[s], times[s], base[s] if base else None) for s in STAGES]
    rows.append(("total per pair", _total(times), _total(base) if base else None))
    for label, now, old in rows:
        line = f"{label:<34}{now:>10.3f}"
        if old is not None:
            line += f"{old:>12.3f}{old / now:>9.2f}x"
        print(line)
    line = f"{'pairs per minute':<34}{60.0 / _total(times):>10.0f}"
    if base is not None:
        line += f"{60.0 / _total(base):>12.0f}"
    print(line)


if __name__ == "__main__":
    main()
