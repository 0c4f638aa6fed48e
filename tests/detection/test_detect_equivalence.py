"""The fast detector against a straightforward one: same detections, same maps.

``reference_detect`` below follows KVRes section 2 with no speed tricks: the image clipped at
the 98th percentile of the searched pixels (``np.percentile``, ``method="lower"``), every score
by direct bilinear sampling (:func:`kvres_core.detection.detector.score_shifts`), the contrast by
``np.percentile``, the local maxima by ``scipy.ndimage.maximum_filter``, the peak the highest
unless the best local maximum apart from it scores at least half as much, then among the five
highest by the median step of each ring (direct sampling), the paraboloid by
``np.linalg.lstsq``. A future speed-up of :func:`kvres_core.detection.detector.detect_fiducial` must
keep agreeing with it on these plates: the integer map to the float32 rounding of its correlation
(1e-6 of a point's full-contrast score), everything derived from the 0.1 px map to 1e-9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import ndimage

from kvres_core.detection.detector import (
    DEFAULT_WINDOW_PX,
    detect_fiducial,
    edge_points,
    score_shifts,
)
from kvres_core.detection.fiducials import mbcp
from kvres_core.detection.template import Template, build_template
from tests.detection.test_detect import ghost_scene
from tests.fiducial_scenes import (
    add_noise,
    downsample,
    half_model,
    hazcam,
    perturb_pose,
    plate_pose,
    render,
)

CAMERA = hazcam()
PLATE = mbcp()


@dataclass
class Reference:
    integer_shift_px: np.ndarray
    coarse_scores: np.ndarray
    fine_scores: np.ndarray
    shift_px: np.ndarray
    peak_score: float
    peak_sharpness: float
    contrast: float
    second_peak_score: float


def reference_detect(image: np.ndarray, template: Template, *, window_px: int) -> Reference:
    """KVRes section 2 step by step (edge offset 1 px, 0.1 px steps over +-1 px)."""
    half = window_px // 2
    points, _ = edge_points(template)
    base = np.floor(points)
    low, high = base.min(axis=0).astype(int), base.max(axis=0).astype(int)
    # The searched pixels: every pixel a shift in the window reads, edges repeated.
    rows = np.clip(np.arange(low[1] - half, high[1] + half + 2), 0, image.shape[0] - 1)
    cols = np.clip(np.arange(low[0] - half, high[0] + half + 2), 0, image.shape[1] - 1)
    patch = image[np.ix_(rows, cols)].astype(np.float64)
    contrast = float(np.percentile(patch, 95) - np.percentile(patch, 5))
    scale = 1.0 / (template.n_samples * contrast)
    image = np.minimum(image.astype(np.float64), np.percentile(patch, 98, method="lower"))

    offsets = np.arange(-half, half + 1, dtype=np.float64)
    shifts = np.stack(np.meshgrid(offsets, offsets), axis=-1)
    coarse = score_shifts(image, template, shifts) * scale
    # A shift is possible when every point's 2 x 2 neighbourhood lies in the image.
    size = np.array([image.shape[1], image.shape[0]])
    valid = np.all((low + shifts >= 0) & (high + shifts + 1 <= size - 1), axis=-1)
    coarse = np.where(valid, coarse, np.nan)
    filled = np.where(valid, coarse, -np.inf)
    local = filled == ndimage.maximum_filter(filled, size=3, mode="nearest")
    local[[0, -1], :] = local[:, [0, -1]] = False  # inside the window's border
    separation = max(2.0, 0.5 * float(np.min(template.ring_radius_px)))
    yy, xx = np.mgrid[0:window_px, 0:window_px]

    def runner_up(j: int, i: int) -> float:
        """The best local maximum more than ``separation`` from (j, i)."""
        far = local & valid & ((xx - i) ** 2 + (yy - j) ** 2 > separation**2)
        return float(filled[far].max()) if far.any() else -math.inf

    # The peak: the highest, unless the best local maximum well apart from it scores at least
    # half as much; then, of the five highest positive local maxima, the one whose rings'
    # median steps are the highest at their lowest.
    j, i = np.unravel_index(int(np.argmax(filled)), filled.shape)
    if runner_up(j, i) >= 0.5 * filled[j, i]:
        maxima = np.argwhere(local & valid & (filled > 0))
        maxima = maxima[np.argsort(-filled[maxima[:, 0], maxima[:, 1]], kind="stable")][:5]
        m = template.n_samples
        support = []
        for mj, mi in maxima:
            values = ndimage.map_coordinates(
                image,
                (points + np.array([offsets[mi], offsets[mj]]))[:, ::-1].T,
                order=1,
                mode="nearest",
            )
            steps = template.polarity * (values[:m] - values[m:])
            rings = np.unique(template.ring_index)
            support.append(min(np.median(steps[template.ring_index == r]) for r in rings))
        j, i = maxima[int(np.argmax(support))]
    integer_shift = np.array([offsets[i], offsets[j]])

    steps = 0.1 * np.arange(-10, 11)
    fine_shifts = integer_shift + np.stack(np.meshgrid(steps, steps), axis=-1)
    fine = score_shifts(image, template, fine_shifts) * scale
    fj, fi = np.unravel_index(int(np.argmax(fine)), fine.shape)
    assert 0 < fi < 20 and 0 < fj < 20, "the reference covers peaks inside the fine grid"
    y, x = np.mgrid[-1:2, -1:2].astype(np.float64)
    design = np.stack(
        [np.ones(9), x.ravel(), y.ravel(), x.ravel() ** 2, (x * y).ravel(), y.ravel() ** 2], axis=1
    )
    c = np.linalg.lstsq(design, fine[fj - 1 : fj + 2, fi - 1 : fi + 2].ravel(), rcond=None)[0]
    hessian = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    offset = np.linalg.solve(hessian, -c[1:3])
    assert np.all(np.linalg.eigvalsh(hessian) < 0) and np.all(np.abs(offset) <= 1.0)
    peak = float(c[0] + c[1:3] @ offset + 0.5 * offset @ hessian @ offset)
    shift = integer_shift + 0.1 * (np.array([fi, fj]) - 10 + offset)
    sharpness = -float(np.linalg.eigvalsh(hessian).max()) / 0.1**2 / peak

    second = runner_up(j, i)
    second = second if second > -math.inf else math.nan
    return Reference(integer_shift, coarse, fine, shift, peak, sharpness, contrast, second)


def plates() -> list[tuple[str, np.ndarray, Template]]:
    """A few rendered plates: noise-free and noisy, 16 and 8 bit, float, half resolution, one
    whose window overlaps the image's edge, and one beside a brighter copy of its outer rings."""
    out = []
    for seed in range(3):
        rng = np.random.default_rng(300 + seed)
        T = plate_pose(
            CAMERA,
            uv=rng.uniform(250.0, 770.0, size=2),
            distance_m=rng.uniform(0.5, 0.9),
            view_angle_deg=rng.uniform(0.0, 50.0),
            rng=rng,
        )
        predicted = perturb_pose(T, rng, translation_m=0.01, rotation_rad=0.02)
        template = build_template(PLATE, predicted, CAMERA)
        image = render(CAMERA, [PLATE], T, rng=rng)
        out.append((f"clean {seed}", image, template))
        out.append((f"16-bit {seed}", add_noise(image, rng), template))
        if seed == 0:
            out.append(
                (f"8-bit {seed}", add_noise(image / 16.0, rng, bits=8, dtype=np.uint8), template)
            )
            half = half_model(CAMERA)
            out.append(
                (
                    "half",
                    downsample(add_noise(image, rng)),
                    build_template(PLATE, predicted, half, resolution="half"),
                )
            )
    rng = np.random.default_rng(9)
    T = plate_pose(CAMERA, uv=(30.0, 500.0), distance_m=0.8, view_angle_deg=10.0, rng=rng)
    edge = build_template(PLATE, T, CAMERA)
    out.append(("window over the edge", add_noise(render(CAMERA, [PLATE], T, rng=rng), rng), edge))
    image, template, _ = ghost_scene(700)  # the runner-up close: the candidates are weighed
    out.append(("a brighter partial copy nearby", image, template))
    return out


PLATES = plates()


@pytest.mark.parametrize(("name", "image", "template"), PLATES, ids=[p[0] for p in PLATES])
def test_detection_equals_the_straightforward_reference(name: str, image, template) -> None:
    window = DEFAULT_WINDOW_PX[template.resolution]
    fast = detect_fiducial(image, template, window_px=window)
    ref = reference_detect(image, template, window_px=window)
    assert fast.ok, fast.reason
    assert fast.contrast == ref.contrast  # exact order statistics
    np.testing.assert_array_equal(fast.integer_shift_px, ref.integer_shift_px)
    np.testing.assert_array_equal(np.isnan(fast.coarse_scores), np.isnan(ref.coarse_scores))
    np.testing.assert_allclose(fast.coarse_scores, ref.coarse_scores, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fast.fine_scores, ref.fine_scores, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.shift_px, ref.shift_px, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        fast.detected_uv, template.centre_uv + ref.shift_px, rtol=0, atol=1e-9
    )
    assert fast.peak_score == pytest.approx(ref.peak_score, rel=1e-9)
    assert fast.peak_sharpness == pytest.approx(ref.peak_sharpness, rel=1e-9)
    assert fast.second_peak_score == pytest.approx(ref.second_peak_score, abs=1e-6)
    assert fast.second_peak_ratio == pytest.approx(
        max(ref.second_peak_score, 0.0) / ref.peak_score, abs=1e-6
    )
