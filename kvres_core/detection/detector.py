"""Fiducial detection by directed-edge template correlation, pixel then sub-pixel.

The search (KVRes section 2) scores a template (KVRes eq. 3, :mod:`kvres_core.detection.score_maps`)
at every integer shift in a window around the prediction, then at shifts of 0.1 px over +-1 px
about the best integer shift, then refines below the step by fitting a paraboloid to the peak.
The detected point is the predicted centre plus the shift: the image of the plate's centre,
which needs no foreshortening correction. Both score maps are kept for display (KVRes Fig. 3
c, d), with the peak's sharpness and its best separated runner-up for the acceptance rule.

Two guards against what the challenge sets showed (a glint on the plate, dust dimming its
rings): the searched pixels are clipped at the 98th percentile of the searched patch before
scoring, so that a glint adds no more than the plate's brightest ring; and the peak is chosen,
among the five highest local maxima of the integer map, as the one whose every ring supports it
best (the smallest over rings of the median step across the ring), so that a few strong edges
do not outvote a whole dimmed plate (README, "What it measures", gives what the two gain on
the challenge sets of ``benchmarks/fit_acceptance.py``). The choice among candidates is made
only when it can matter, when the best runner-up apart from the highest peak scores at least
half of it (:data:`DEFAULT_CANDIDATE_RATIO`). The maps are KVRes eq. 3 of the clipped pixels;
``clip_quantile=None, n_candidates=1`` gives the plain search.

Scores are reported raw and normalised: divided by the number of template points and by a
robust contrast of the searched patch (95th minus 5th percentile), so that one threshold
works across exposures and bit depths. A perfect step edge of the patch's full contrast scores
1 per point.

Speed: the maps cost one ``cv2.matchTemplate`` and one small splat (see
:mod:`kvres_core.detection.score_maps`), and the peak analysis reads the integer map in float32,
where it was computed (scaling by a positive constant keeps its order and its ties), so a detection
is a few dozen array operations; ``benchmarks/bench_detect.py`` times it against image
correlation.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray, IntArray
from kvres_core.detection.score_maps import (
    CoarseMap,
    SearchPoints,
    check_image,
    coarse_map,
    edge_points,
    fine_cells,
    fine_map,
    sample_image,
    score_shifts,
    search_points,
    steps_at,
)
from kvres_core.detection.template import Resolution, Template

__all__ = [
    "DEFAULT_CANDIDATES",
    "DEFAULT_CANDIDATE_RATIO",
    "DEFAULT_CLIP_QUANTILE",
    "DEFAULT_WINDOW_PX",
    "Detection",
    "default_separation",
    "detect_fiducial",
    "detect_fiducials",
    "edge_points",
    "resolve_window",
    "sample_image",
    "score_shifts",
]


DEFAULT_WINDOW_PX: dict[str, int] = {"full": 41, "half": 21}
"""Default search window (odd width, pixels) per resolution: +-20 px at full resolution covers
the ~1-2 cm prediction errors of an arm and camera model at hazcam range (~0.7 m, 2.2 mrad/px);
half resolution halves it."""


DEFAULT_CLIP_QUANTILE = 0.98
"""The searched pixels are clipped at this quantile of the searched patch before scoring: a
specular glint, a small spot brighter than anything else around the plate, then adds no more
to the score than the plate's own brightest ring, while a plate's pattern (its bright rings
cover far more than 2 % of the patch) is untouched."""

DEFAULT_CANDIDATES = 5
"""The peak is chosen among this many of the integer map's highest local maxima: the one whose
every ring supports it best (the smallest over rings of the median step across the ring), so
that a few strong edges (a glint's, the plate's rim against its post) do not outvote a whole
plate whose rings dust has dimmed."""

DEFAULT_CANDIDATE_RATIO = 0.5
"""The choice among candidates (:data:`DEFAULT_CANDIDATES`) is made only when the integer map's
best separated runner-up scores at least this share of its highest peak: a clear peak is
taken as it is, and most detections skip the step's cost; the README gives the plates found
on the challenge sets for other ratios."""


def default_separation(template: Template) -> float:
    """Least distance of a second peak from the first, pixels: half the smallest ring's
    projected radius, at least 2 px."""
    return float(max(2.0, 0.5 * min(template.ring_radius_px.tolist())))


def resolve_window(window_px: int | None, resolution: Resolution) -> int:
    """The search window's odd width: ``window_px``, or :data:`DEFAULT_WINDOW_PX` when None.

    Raises
    ------
    ValueError
        When ``window_px`` is not an odd integer of at least 3.
    """
    if window_px is None:
        return DEFAULT_WINDOW_PX[resolution]
    if (
        isinstance(window_px, bool)
        or not isinstance(window_px, int)
        or window_px < 3
        or window_px % 2 == 0
    ):
        raise ValueError(f"window_px must be an odd integer >= 3, got {window_px!r}")
    return window_px


@dataclass(frozen=True, eq=False)
class Detection:
    """The outcome of :func:`detect_fiducial` for one fiducial in one image.

    Attributes
    ----------
    fiducial_name : str
    resolution : {"full", "half"}
    ok : bool
        False when no detection could be made or it is unusable; ``reason`` says why. The
        maps and positions are kept whenever they were computed.
    reason : str
    predicted_uv : (2,) ndarray
        The template's centre (projection of the predicted plate centre).
    detected_uv : (2,) ndarray
        ``predicted_uv + shift_px``; NaN when no search was made.
    shift_px : (2,) ndarray
        Best shift, sub-pixel.
    integer_shift_px : (2,) ndarray
        Best integer shift (the coarse peak).
    coarse_offsets_px : (W,) ndarray
        Integer shifts tried along each axis; ``coarse_scores[j, i]`` is the score of the shift
        ``(coarse_offsets_px[i], coarse_offsets_px[j])``.
    coarse_scores : (W, W) ndarray
        Normalised scores, NaN where the template would leave the image.
    fine_offsets_x_px, fine_offsets_y_px : (F,) ndarray
        Shifts of the fine map, absolute (``integer_shift_px`` plus 0.1 px steps).
    fine_scores : (F, F) ndarray
        Normalised scores, row = y.
    peak_score, peak_score_raw : float
        Score at ``shift_px`` (paraboloid value), normalised and raw.
    contrast : float
        The robust contrast used to normalise (image units).
    peak_sharpness : float
        Least curvature of the normalised score at the peak over the peak score, 1/px^2.
    second_peak_score : float
        Best local maximum of the coarse map more than ``separation_px`` from the peak
        (normalised, NaN when there is none).
    second_peak_ratio : float
        ``max(second_peak_score, 0) / peak_score``: near 0 for a clear peak, near 1 when
        another place fits about as well.
    edge_offset_px : float
    n_samples : int
    """

    fiducial_name: str
    resolution: Resolution
    ok: bool
    reason: str
    predicted_uv: FloatArray
    detected_uv: FloatArray
    shift_px: FloatArray
    integer_shift_px: FloatArray
    coarse_offsets_px: FloatArray
    coarse_scores: FloatArray
    fine_offsets_x_px: FloatArray
    fine_offsets_y_px: FloatArray
    fine_scores: FloatArray
    peak_score: float
    peak_score_raw: float
    contrast: float
    peak_sharpness: float
    second_peak_score: float
    second_peak_ratio: float
    edge_offset_px: float
    n_samples: int


_DILATE_3X3 = np.ones((3, 3), dtype=np.uint8)


@functools.lru_cache(maxsize=16)
def _steps(step_px: float, n_steps: int) -> FloatArray:
    """The fine grid's offsets, ``step_px * (-n .. n)``, read-only."""
    out = step_px * np.arange(-n_steps, n_steps + 1, dtype=np.float64)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def _squared_distances(half: int) -> IntArray:
    """(4 half + 1) x (4 half + 1) squared distances from the centre; the window's distances
    from shift index (i, j) are the slice [2h - j : 4h - j + 1, 2h - i : 4h - i + 1]."""
    r = np.arange(-2 * half, 2 * half + 1)
    out = r[:, None] ** 2 + r[None, :] ** 2
    out.flags.writeable = False
    return out


def _largest_eigenvalue(a: float, b: float, d: float) -> float:
    """Largest eigenvalue of the symmetric 2 x 2 matrix [[a, b], [b, d]]."""
    return 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)


def _paraboloid_peak(
    values: list[list[float]],
) -> tuple[float, float, float, tuple[float, float, float]]:
    """Fit z = c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2 to a 3 x 3 patch (rows y, columns x,
    both -1, 0, 1 steps) by least squares.

    Returns the stationary point (x, y), the fitted value there and the Hessian's entries
    (h_xx, h_xy, h_yy); the point is (0, 0) and the value the centre's when the fit is not a
    maximum within one step.

    Notes
    -----
    On this stencil the normal equations decouple: c1, c2 are the mean differences of the outer
    columns and rows over 6, c4 the corners' cross difference over 4, c3 (c5) the outer columns'
    (rows') sums less twice the middle one over 6, and c0 = (20 z_centre + 8 sum(edges)
    - 4 sum(corners)) / 36 (the rows of the design's pseudo-inverse).
    """
    (z00, z01, z02), (z10, z11, z12), (z20, z21, z22) = values
    left, middle, right = z00 + z10 + z20, z01 + z11 + z21, z02 + z12 + z22
    top, centre_row, bottom = z00 + z01 + z02, z10 + z11 + z12, z20 + z21 + z22
    c1, c2 = (right - left) / 6.0, (bottom - top) / 6.0
    a = (left + right - 2.0 * middle) / 3.0  # h_xx = 2 c3
    b = (z00 + z22 - z02 - z20) / 4.0  # h_xy = c4
    d = (top + bottom - 2.0 * centre_row) / 3.0  # h_yy = 2 c5
    if _largest_eigenvalue(a, b, d) < 0.0:  # both eigenvalues negative: a maximum
        det = a * d - b * b
        ox = -(d * c1 - b * c2) / det
        oy = -(a * c2 - b * c1) / det
        if abs(ox) <= 1.0 and abs(oy) <= 1.0:
            c0 = (20.0 * z11 + 8.0 * (z01 + z10 + z12 + z21) - 4.0 * (z00 + z02 + z20 + z22)) / 36.0
            value = c0 + 0.5 * (c1 * ox + c2 * oy)  # c0 + g.o + o.H.o / 2 with H o = -g
            return ox, oy, value, (a, b, d)
    return 0.0, 0.0, z11, (a, b, d)


def _local_maxima(raw: npt.NDArray[np.float32], valid: bool) -> npt.NDArray[np.uint8]:
    """Mask (255) of the 3 x 3 local maxima of the raw integer map inside its border. With
    ``valid`` False, the map holds -inf at impossible shifts, which are never maxima."""
    inner = raw[1:-1, 1:-1]
    # Only inner points are tested and their neighbourhoods lie in the map: any border will do.
    dilated = cv2.dilate(raw, _DILATE_3X3)
    mask = cv2.compare(inner, dilated[1:-1, 1:-1], cv2.CMP_EQ)
    if not valid:
        mask[np.isneginf(inner)] = 0
    return np.asarray(mask, dtype=np.uint8)


def _choose_peak(
    raw: npt.NDArray[np.float32],
    maxima: npt.NDArray[np.uint8],
    coarse: CoarseMap,
    points: SearchPoints,
    template: Template,
    n_candidates: int,
) -> tuple[int, int]:
    """Among the ``n_candidates`` highest local maxima of the integer map (positive ones), the
    one every ring supports best, as (row, column) indices: the largest smallest-over-rings
    median of the ring's steps (:func:`kvres_core.detection.score_maps.steps_at`)."""
    inner = raw[1:-1, 1:-1]
    where = np.flatnonzero(maxima.ravel())
    values = inner.ravel()[where]
    keep = values > 0.0
    where, values = where[keep], values[keep]
    if where.size > n_candidates:
        top = np.argpartition(-values, n_candidates - 1)[:n_candidates]
        where = where[top]
    rows, cols = np.divmod(where, inner.shape[1])
    if where.size == 1:
        return int(rows[0]) + 1, int(cols[0]) + 1
    shifts = np.stack([rows + 1, cols + 1], axis=1)
    steps = steps_at(coarse, points, shifts)
    # The template's points run ring by ring: each ring is a slice.
    bounds = [0, *(np.flatnonzero(np.diff(template.ring_index)) + 1).tolist(), steps.shape[1]]
    support = np.full(shifts.shape[0], np.inf)
    for a, b in itertools.pairwise(bounds):
        middle = [(a + b - 1) // 2 - a, (a + b) // 2 - a]
        part = np.partition(steps[:, a:b], middle, axis=1)
        np.minimum(support, 0.5 * (part[:, middle[0]] + part[:, middle[1]]), out=support)
    best = int(np.argmax(support))
    return int(shifts[best, 0]), int(shifts[best, 1])


def _failed(template: Template, reason: str, edge_offset_px: float) -> Detection:
    nan2 = np.full(2, np.nan)
    empty = np.zeros(0)
    return Detection(
        fiducial_name=template.fiducial_name,
        resolution=template.resolution,
        ok=False,
        reason=reason,
        predicted_uv=np.asarray(template.centre_uv, dtype=np.float64),
        detected_uv=nan2,
        shift_px=nan2,
        integer_shift_px=nan2,
        coarse_offsets_px=empty,
        coarse_scores=np.zeros((0, 0)),
        fine_offsets_x_px=empty,
        fine_offsets_y_px=empty,
        fine_scores=np.zeros((0, 0)),
        peak_score=math.nan,
        peak_score_raw=math.nan,
        contrast=math.nan,
        peak_sharpness=math.nan,
        second_peak_score=math.nan,
        second_peak_ratio=math.nan,
        edge_offset_px=edge_offset_px,
        n_samples=template.n_samples,
    )


def _second_peak(
    raw: npt.NDArray[np.float32],
    maxima: npt.NDArray[np.uint8],
    j: int,
    i: int,
    separation_px: float,
) -> float:
    """Best local maximum (:func:`_local_maxima`) of the raw integer map more than
    ``separation_px`` from index (j, i); -inf when there is none."""
    half = raw.shape[0] // 2
    far = _squared_distances(half)[2 * half - j + 1 : 4 * half - j, 2 * half - i + 1 : 4 * half - i]
    mask = cv2.bitwise_and(maxima, (far > separation_px**2).view(np.uint8))
    _, best, _, where = cv2.minMaxLoc(raw[1:-1, 1:-1], mask)
    return best if where[0] >= 0 else -math.inf


def detect_fiducial(
    image: npt.ArrayLike,
    template: Template,
    *,
    window_px: int | None = None,
    edge_offset_px: float = 1.0,
    subpixel_step_px: float = 0.1,
    subpixel_half_width_px: float = 1.0,
    separation_px: float | None = None,
    clip_quantile: float | None = DEFAULT_CLIP_QUANTILE,
    n_candidates: int = DEFAULT_CANDIDATES,
    candidate_ratio: float = DEFAULT_CANDIDATE_RATIO,
) -> Detection:
    """Find a fiducial near its predicted position (KVRes section 2, eq. 3).

    Parameters
    ----------
    image : (H, W) array_like
        8- or 16-bit (or float) grayscale, rows = lines.
    template : Template
        From :func:`kvres_core.detection.template.build_template` for this image's camera model.
    window_px : int, optional
        Odd width of the integer search window; default :data:`DEFAULT_WINDOW_PX` for the
        template's resolution.
    edge_offset_px : float
        The step e along u_k either side of each ring point.
    subpixel_step_px, subpixel_half_width_px : float
        The fine search grid about the best integer shift.
    separation_px : float, optional
        Minimum distance of the second peak from the first; default half the smallest ring's
        projected radius, at least 2 px.
    clip_quantile : float, optional
        The searched pixels are clipped at this quantile of the searched patch before scoring
        (default :data:`DEFAULT_CLIP_QUANTILE`; None scores the image as it is).
    n_candidates : int
        Local maxima of the integer map the peak is chosen from, by ring support
        (default :data:`DEFAULT_CANDIDATES`; 1 takes the highest).
    candidate_ratio : float
        The choice among candidates is made only when the best local maximum more than
        ``separation_px`` from the highest scores at least this share of it (default
        :data:`DEFAULT_CANDIDATE_RATIO`; 0 makes it always, 1 only on a tie).

    Returns
    -------
    Detection
        ``ok=False`` with a reason when the template is not usable, the window does not fit in
        the image, the image is flat there, no shift scores positive, or the best integer
        shift lies on the window's edge (the fiducial may be outside it).

    Examples
    --------
    See ``tests/detection/test_detect.py`` for rendered plates; the detected point is within a few
    hundredths of a pixel of the true centre on noise-free full-resolution images.
    """
    img = check_image(image)
    window_px = resolve_window(window_px, template.resolution)
    _check_options(
        edge_offset_px,
        subpixel_step_px,
        subpixel_half_width_px,
        clip_quantile,
        n_candidates,
        candidate_ratio,
    )
    if not template.ok:
        return _failed(template, template.reason, edge_offset_px)

    half = window_px // 2
    n = template.n_samples
    steps, points = _search_grid(template, edge_offset_px, subpixel_step_px, subpixel_half_width_px)
    coarse = coarse_map(img, points, half, clip_quantile=clip_quantile)
    y_first, y_last, x_first, x_last = coarse.box
    contrast = coarse.contrast
    if not contrast > 0.0:
        return _failed(template, "the image is flat around the prediction", edge_offset_px)
    if x_first > x_last or y_first > y_last:
        return _failed(template, "the search window does not fit in the image", edge_offset_px)
    scale = 1.0 / (n * contrast)
    raw, scores, inside = _coarse_scores(coarse, window_px, scale)
    if separation_px is None:
        separation_px = default_separation(template)
    j, i, best_raw = _integer_peak(
        raw,
        inside,
        window_px,
        coarse,
        points,
        template,
        separation_px,
        n_candidates,
        candidate_ratio,
    )
    shift_x, shift_y = float(i - half), float(j - half)

    fine = fine_map(img, points, coarse, half, (shift_x, shift_y), steps)
    fine *= scale
    offset, peak, sharpness = _subpixel_peak(fine, steps, subpixel_step_px)
    shift = np.array([shift_x + offset[0], shift_y + offset[1]])

    second = best_raw * scale if best_raw > -math.inf else math.nan
    ratio = (max(second, 0.0) if math.isfinite(second) else 0.0) / peak if peak > 0.0 else math.nan
    ok, reason = _verdict(peak, shift_x, shift_y, half)
    centre = np.asarray(template.centre_uv, dtype=np.float64)
    fine_offsets = steps + np.array([[shift_x], [shift_y]])
    return Detection(
        fiducial_name=template.fiducial_name,
        resolution=template.resolution,
        ok=ok,
        reason=reason,
        predicted_uv=centre,
        detected_uv=centre + shift,
        shift_px=shift,
        integer_shift_px=np.array([shift_x, shift_y]),
        coarse_offsets_px=np.arange(-half, half + 1, dtype=np.float64),
        coarse_scores=scores,
        fine_offsets_x_px=fine_offsets[0],
        fine_offsets_y_px=fine_offsets[1],
        fine_scores=fine,
        peak_score=peak,
        peak_score_raw=peak / scale,
        contrast=contrast,
        peak_sharpness=sharpness,
        second_peak_score=second,
        second_peak_ratio=ratio,
        edge_offset_px=edge_offset_px,
        n_samples=n,
    )


def _search_grid(
    template: Template,
    edge_offset_px: float,
    subpixel_step_px: float,
    subpixel_half_width_px: float,
) -> tuple[FloatArray, SearchPoints]:
    """The fine grid's steps about a shift and the template's score points for both maps."""
    steps = _steps(subpixel_step_px, round(subpixel_half_width_px / subpixel_step_px))
    steps_per_px = round(1.0 / subpixel_step_px)
    if not (abs(steps_per_px * subpixel_step_px - 1.0) < 1e-9 and steps_per_px <= 100):
        steps_per_px = 0  # not 1/N px: the general fine map
    n_cells = fine_cells(steps.size, steps_per_px) if steps_per_px else 0
    points = search_points(
        template, edge_offset_px=edge_offset_px, steps_per_px=steps_per_px, n_cells=n_cells
    )
    return steps, points


def _verdict(peak: float, shift_x: float, shift_y: float, half: int) -> tuple[bool, str]:
    if not peak > 0.0:
        return False, "no shift in the window matches the template (best score not positive)"
    if abs(shift_x) == half or abs(shift_y) == half:
        return False, "the best match lies on the edge of the search window"
    return True, ""


def _check_options(
    edge_offset_px: float,
    subpixel_step_px: float,
    subpixel_half_width_px: float,
    clip_quantile: float | None,
    n_candidates: int,
    candidate_ratio: float,
) -> None:
    if not edge_offset_px > 0.0:
        raise ValueError(f"edge_offset_px must be positive, got {edge_offset_px!r}")
    if not 0.0 < subpixel_step_px <= subpixel_half_width_px:
        raise ValueError(
            f"subpixel_step_px must be positive and at most subpixel_half_width_px, got "
            f"{subpixel_step_px!r} and {subpixel_half_width_px!r}"
        )
    if clip_quantile is not None and not 0.5 <= clip_quantile <= 1.0:
        raise ValueError(f"clip_quantile must be in [0.5, 1] or None, got {clip_quantile!r}")
    if isinstance(n_candidates, bool) or not isinstance(n_candidates, int) or n_candidates < 1:
        raise ValueError(f"n_candidates must be a positive integer, got {n_candidates!r}")
    if not 0.0 <= candidate_ratio <= 1.0:
        raise ValueError(f"candidate_ratio must be in [0, 1], got {candidate_ratio!r}")


def _coarse_scores(
    coarse: CoarseMap, window_px: int, scale: float
) -> tuple[npt.NDArray[np.float32], FloatArray, bool]:
    """The integer map as compared (raw, -inf off the image) and as reported (scaled, NaN off
    the image), and whether the whole window lies in the image."""
    y_first, y_last, x_first, x_last = coarse.box
    raw = coarse.raw  # float32; every comparison below holds for raw * scale alike
    inside = (y_first, y_last, x_first, x_last) == (0, window_px - 1, 0, window_px - 1)
    if not inside:
        raw = np.full_like(raw, -np.inf)
        rows, cols = np.s_[y_first : y_last + 1], np.s_[x_first : x_last + 1]
        raw[rows, cols] = coarse.raw[rows, cols]
    scores = raw.astype(np.float64)
    scores *= scale
    if not inside:
        scores[np.isneginf(raw)] = np.nan
    return raw, scores, inside


def _integer_peak(
    raw: npt.NDArray[np.float32],
    inside: bool,
    window_px: int,
    coarse: CoarseMap,
    points: SearchPoints,
    template: Template,
    separation_px: float,
    n_candidates: int,
    candidate_ratio: float,
) -> tuple[int, int, float]:
    """The chosen integer peak (row j, column i) and the raw score of the second peak."""
    j, i = divmod(int(raw.argmax()), window_px)
    maxima = _local_maxima(raw, inside)
    best_raw = _second_peak(raw, maxima, j, i, separation_px)
    top = float(raw[j, i])
    if (
        n_candidates > 1
        and 0 < j < window_px - 1
        and 0 < i < window_px - 1
        and top > 0.0
        and (candidate_ratio == 0.0 or best_raw >= candidate_ratio * top)
    ):
        chosen = _choose_peak(raw, maxima, coarse, points, template, n_candidates)
        if chosen != (j, i):
            j, i = chosen
            best_raw = _second_peak(raw, maxima, j, i, separation_px)
    return j, i, best_raw


def _subpixel_peak(
    fine: FloatArray, steps: FloatArray, subpixel_step_px: float
) -> tuple[tuple[float, float], float, float]:
    """The fine map's peak: its offset (x, y) from the integer shift, its score and its
    sharpness (curvature over score), from a paraboloid through the 3 x 3 stencil."""
    size = steps.size
    fj, fi = divmod(int(fine.argmax()), size)
    step_values = steps.tolist()
    if 0 < fi < size - 1 and 0 < fj < size - 1:
        stencil = fine[fj - 1 : fj + 2, fi - 1 : fi + 2].tolist()
        ox, oy, peak, hessian = _paraboloid_peak(stencil)
        curvature = -_largest_eigenvalue(*hessian) / subpixel_step_px**2
    else:
        ox, oy, peak, curvature = 0.0, 0.0, float(fine[fj, fi]), math.nan
    offset = (step_values[fi] + ox * subpixel_step_px, step_values[fj] + oy * subpixel_step_px)
    sharpness = curvature / peak if peak > 0.0 else math.nan
    return offset, peak, sharpness


def detect_fiducials(
    image: npt.ArrayLike, templates: list[Template], **options: object
) -> list[Detection]:
    """:func:`detect_fiducial` for each template (every fiducial of a triad), same options."""
    return [detect_fiducial(image, t, **options) for t in templates]  # type: ignore[arg-type]
