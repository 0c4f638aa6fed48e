"""The orientation benchmark's near face-on plates (``benchmarks/bench_orientation.py
--face-on``): measured at both resolutions, binned by the mean view angle, flagged ones kept."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from kvres_core.detection.fiducials import mbcp
from tests.fiducial_scenes import (
    add_noise,
    downsample,
    half_model,
    hazcam,
    perturb_pose,
    plate_pose,
    render,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import bench_orientation

FIDUCIAL = mbcp()
FULL = [hazcam(c=(0.0, -0.05, 0.0)), hazcam(c=(0.0, 0.05, 0.0))]
HALF = [half_model(c) for c in FULL]


def _rows(angle_deg: float, seed: int) -> list[bench_orientation.Row]:
    rng = np.random.default_rng(seed)
    T = plate_pose(FULL[0], uv=(512.0, 600.0), distance_m=0.6, view_angle_deg=angle_deg, rng=rng)
    start = perturb_pose(T, rng, translation_m=0.002, rotation_rad=math.radians(2.0))
    truth = T[:3, :3] @ FIDUCIAL.unit_normal
    clean = [render(c, [FIDUCIAL], T, rng=rng) for c in FULL]
    rows = []
    for resolution, cams in (("full", FULL), ("half", HALF)):
        images = [add_noise(i if resolution == "full" else downsample(i), rng) for i in clean]
        row = bench_orientation._measure_drawn(images, cams, FIDUCIAL, T, start, truth, resolution)
        assert row is not None
        rows.append(row)
    return rows


def test_face_on_plates_are_measured_at_both_resolutions_and_flagged_near_face_on() -> None:
    near = _rows(3.0, seed=1)
    assert [r.resolution for r in near] == ["full", "half"]
    for row in near:
        assert row.source == "face-on"
        # the mean of both cameras' view angles (the right one sees it ~5 degrees more)
        assert 2.0 < row.view_deg < 10.0
        assert not row.observable  # within 10 degrees of face-on
        assert math.isfinite(row.errors_deg["ellipse (OpenCV)"])
    seen = _rows(12.0, seed=2)
    assert all(r.observable and 10.0 < r.view_deg < 20.0 for r in seen)
    assert seen[0].errors_deg["rings (edges)"] < 1.0
