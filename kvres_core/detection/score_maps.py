"""The directed-edge score of KVRes eq. (3) and its two maps, the integer and the 0.1 px one.

The score of a shift s of a template is

    S(s) = sum_k  polarity_k * [ I(p_k + s - e u_k) - I(p_k + s + e u_k) ]

with p_k the projected ring points, u_k the unit vectors from the projected centre, e the edge
offset (one pixel) and I the image read by bilinear interpolation. :func:`score_shifts` is the
plain definition, at any shifts; :func:`coarse_map` and :func:`fine_map` give the same numbers
on the detector's two grids, fast.

Integer shifts: the bilinear weights of a point are the same for every integer shift, so the
map is a correlation of the image with one sparse kernel (every point's four weights splatted
on the pixel grid), done by ``cv2.matchTemplate`` in float32 (exact to ~1e-7 of the map's
range; :mod:`kvres_core.detection.detector` keeps the map for display and takes only its peak from
it).

Shifts 1/N px apart (the 0.1 px grid, N = 10): write a point's position past its pixel as
(r + alpha) / N, r integer, alpha in [0, 1]. Node m of the grid lies (r + m + alpha) / N past
the pixel and no integer falls strictly between (r + m) / N and (r + m + 1) / N, so each
bilinear weight is the linear interpolation by alpha of two entries of one fixed table,
hat((r + m) / N - b) and hat((r + m + 1) / N - b) (:func:`_fine_tables`). Splatting each
point's 4 x 4 pixels, weighted by w (1 - alpha_y | alpha_y)(1 - alpha_x | alpha_x), into the
(N + 1)^2 classes (r_y + {0, 1}, r_x + {0, 1}) leaves a ((N + 1) n)^2 matrix A, and the map is
the small product ``H^T A H``, whatever the number of points: no array of points times shifts,
float64 throughout. Other steps take a general path (:func:`_general_fine_map`).

Both maps may read the image clipped at a quantile of the searched patch (``clip_quantile`` of
:func:`coarse_map`): a bound on the influence of a glint. :func:`steps_at` gives each point's
step at integer shifts, from which the detector judges how evenly the rings support a peak.

>>> import numpy as np
>>> image = np.arange(12.0).reshape(3, 4)  # value = 4 * line + sample
>>> sample_image(image, [[1.5, 0.0], [2.25, 1.5]]).tolist()
[1.5, 8.25]
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray, IntArray
from kvres_core.detection.template import Template

__all__ = [
    "CoarseMap",
    "SearchPoints",
    "check_image",
    "coarse_map",
    "edge_points",
    "fine_cells",
    "fine_map",
    "patch_quantiles",
    "sample_image",
    "score_shifts",
    "search_points",
    "steps_at",
]


def check_image(image: npt.ArrayLike) -> npt.NDArray[np.generic]:
    """``image`` as an array, which must be 2-D (rows = lines)."""
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image must have shape (H, W), got {img.shape}")
    return img


def sample_image(image: npt.ArrayLike, uv: npt.ArrayLike) -> FloatArray:
    """Bilinear interpolation of ``image`` at (sample, line) positions.

    Parameters
    ----------
    image : (H, W) array_like
    uv : (..., 2) array_like
        Integer values at pixel centres, (0, 0) the top-left pixel; outside the image the
        nearest edge pixel is used.

    Returns
    -------
    (...) ndarray
    """
    img = check_image(image)
    points = as_float_array(uv, ("*", 2), name="uv")
    coords = np.stack([points[..., 1].ravel(), points[..., 0].ravel()])
    values = ndimage.map_coordinates(img.astype(np.float64), coords, order=1, mode="nearest")
    return np.asarray(values.reshape(points.shape[:-1]), dtype=np.float64)


def edge_points(
    template: Template, *, edge_offset_px: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """The 2M points read by the score and their weights (KVRes eq. 3).

    Returns
    -------
    points : (2M, 2) ndarray
        ``p_k - e u_k`` (inside) then ``p_k + e u_k`` (outside).
    weights : (2M,) ndarray
        ``+polarity_k`` then ``-polarity_k``.
    """
    step = edge_offset_px * template.direction
    points = np.concatenate([template.uv - step, template.uv + step])
    weights = np.concatenate([template.polarity, -template.polarity])
    return points, weights


def score_shifts(
    image: npt.ArrayLike,
    template: Template,
    shifts_px: npt.ArrayLike,
    *,
    edge_offset_px: float = 1.0,
) -> FloatArray:
    """Raw score S(s) of KVRes eq. (3) at arbitrary shifts, by direct bilinear sampling.

    Parameters
    ----------
    image : (H, W) array_like
    template : Template
    shifts_px : (..., 2) array_like

    Returns
    -------
    (...) ndarray
        Raw (unnormalised) scores.
    """
    shifts = as_float_array(shifts_px, ("*", 2), name="shifts_px")
    points, weights = edge_points(template, edge_offset_px=edge_offset_px)
    values = sample_image(image, points + shifts[..., None, :])
    return np.asarray(values @ weights, dtype=np.float64)


class SearchPoints(NamedTuple):
    """The points read by the score, prepared for both maps (:func:`search_points`).

    Attributes
    ----------
    points : (2, K) ndarray
        Rows x and y of :func:`edge_points`' points (K = 2M, inside then outside).
    weights : (K,) ndarray
    floor : (2, K) ndarray
        Each point's pixel (the floor of its position), as floats.
    low, high : tuple of int
        (x, y) of the smallest and largest ``floor``.
    corners : (4 K,) ndarray
        Each point's bilinear weights on its pixels (y0x0, y0x1, y1x0, y1x1) times its weight,
        point by point.
    fine_bin : (K,) ndarray of int or None
        The splat bin of the point's class on the 1/N px grid (None off the table path).
    fine_corners : (4, K) ndarray or None
        Its class weights, as ``corners`` for the sub-step part alpha, corner by corner.
    steps_per_px : int
        N, or 0 off the table path.
    """

    points: FloatArray
    weights: FloatArray
    floor: FloatArray
    low: tuple[int, int]
    high: tuple[int, int]
    corners: FloatArray
    fine_bin: IntArray | None
    fine_corners: FloatArray | None
    steps_per_px: int


_SIGNS = np.array([[1.0], [-1.0]])
_SIGNS_TWICE = np.array([[1.0], [-1.0], [1.0], [-1.0]])


def _corner_weights(frac: FloatArray, weights: FloatArray) -> FloatArray:
    """(2, 2, K) bilinear weights of each point's four pixels (y0x0, y0x1, y1x0, y1x1, i.e.
    [row, column]) times its weight, for the fractional parts ``frac`` (3, K): rows 1 and 2
    hold x and y, row 0 is overwritten with 1 - x."""
    np.subtract(1.0, frac[1], out=frac[0])
    rows = np.empty((2, weights.size))
    np.multiply(weights, frac[2], out=rows[1])  # the lower row's weight
    np.subtract(weights, rows[1], out=rows[0])
    return np.asarray(rows[:, None, :] * frac[None, :2, :], dtype=np.float64)


def _fine_classes(psi: FloatArray, steps_per_px: int, n_cells: int, alpha: FloatArray) -> IntArray:
    """psi (2, K) in [0, 1]^2 as (r + alpha) / N: writes alpha (2, K) and returns each point's
    splat bin, that of class (r_y, r_x) in :func:`_fine_tables`' layout."""
    scaled = psi * steps_per_px
    r = np.floor(scaled)
    np.minimum(r, steps_per_px - 1, out=r)  # psi < 1, but psi N may round up to N
    np.subtract(scaled, r, out=alpha)
    bins: IntArray = np.dot(_class_strides(steps_per_px, n_cells), r).astype(np.int64)
    return bins


def search_points(
    template: Template,
    *,
    edge_offset_px: float = 1.0,
    steps_per_px: int = 0,
    n_cells: int = 0,
) -> SearchPoints:
    """The template's score points, their pixels and bilinear weights, for both maps.

    Parameters
    ----------
    template : Template
        Must be ok (at least one point).
    edge_offset_px : float
        e of KVRes eq. (3).
    steps_per_px, n_cells : int
        N and the pixels per axis the fine grid reads, when :func:`fine_map` will take the
        table path from the points' own pixels (0: no fine-grid weights).

    Notes
    -----
    Arrays are (2, K) and (4, K), one row per coordinate or corner, so that every operation
    runs along the points; the coarse kernel's weights are put back point by point, the order
    in which they are summed.
    """
    m = template.n_samples
    k = 2 * m
    # p - e u then p + e u: (-e) u is exactly -(e u), so these are edge_points' values
    signed = _edge_signs(edge_offset_px)[None, :, None] * template.direction.T[:, None, :]
    points = (template.uv.T[:, None, :] + signed).reshape(2, k)
    floor = np.floor(points)
    low_x, high_x, _, _ = cv2.minMaxLoc(floor[0])
    low_y, high_y, _, _ = cv2.minMaxLoc(floor[1])
    table = steps_per_px > 0
    frac = np.empty((3, 2 * k if table else k))
    np.subtract(points, floor, out=frac[1:, :k])
    fine_bin = None
    if table:
        fine_bin = _fine_classes(frac[1:, :k], steps_per_px, n_cells, frac[1:, k:])
        weights = (template.polarity * _SIGNS_TWICE).ravel()
    else:
        weights = (template.polarity * _SIGNS).ravel()
    corners = _corner_weights(frac, weights).reshape(4, -1)
    return SearchPoints(
        points=points,
        weights=weights[:k],
        floor=floor,
        low=(int(low_x), int(low_y)),
        high=(int(high_x), int(high_y)),
        corners=corners[:, :k].T.ravel(),
        fine_bin=fine_bin,
        fine_corners=corners[:, k:] if table else None,
        steps_per_px=steps_per_px,
    )


@functools.lru_cache(maxsize=16)
def _edge_signs(edge_offset_px: float) -> FloatArray:
    """(-e, e), read-only."""
    out = np.array([-edge_offset_px, edge_offset_px])
    out.flags.writeable = False
    return out


class CoarseMap(NamedTuple):
    """The raw scores at integer shifts and what the fine map reuses (:func:`coarse_map`).

    Attributes
    ----------
    raw : (2 half + 1, 2 half + 1) ndarray of float32
        Rows = y shift, columns = x shift, each from -half to half.
    box : (first row, last row, first column, last column)
        The valid shifts (every 2 x 2 neighbourhood read inside the image; empty when
        first > last).
    patch : ndarray
        The searched pixels in the image's type (a view when inside the image).
    values : ndarray
        The patch as a contiguous float array, exact (float32 for 8/16-bit images).
    first_pixel : (K,) ndarray of int
        Index of each point's pixel at shift (-half, -half) in ``values.ravel()``.
    contrast : float
        The patch's robust contrast, its 95th minus 5th percentile (numpy's linear
        interpolation), before clipping.
    clip : float
        The level ``values`` (and every pixel the maps read) are clipped at; +inf for none.
    """

    raw: npt.NDArray[np.float32]
    box: tuple[int, int, int, int]
    patch: npt.NDArray[np.generic]
    values: npt.NDArray[np.floating[Any]]
    first_pixel: IntArray
    contrast: float
    clip: float = math.inf


_EXACT_IN_FLOAT32 = (
    np.dtype(np.uint8),
    np.dtype(np.int8),
    np.dtype(np.uint16),
    np.dtype(np.int16),
    np.dtype(np.float32),
)


def _crop(
    image: npt.NDArray[np.generic], x0: int, y0: int, width: int, height: int
) -> npt.NDArray[np.generic]:
    """image[y0:y0+height, x0:x0+width] (a view when it lies inside the image), edge pixels
    repeated beyond the image, in the image's own type."""
    if x0 >= 0 and y0 >= 0 and x0 + width <= image.shape[1] and y0 + height <= image.shape[0]:
        return image[y0 : y0 + height, x0 : x0 + width]
    rows = np.clip(np.arange(y0, y0 + height), 0, image.shape[0] - 1)
    cols = np.clip(np.arange(x0, x0 + width), 0, image.shape[1] - 1)
    return image[np.ix_(rows, cols)]


def _valid_range(low: int, high: int, size: int, half: int) -> tuple[int, int]:
    """Indices (first, last) into -half..half of the shifts o with low + o >= 0 and
    high + 1 + o <= size - 1: every 2 x 2 neighbourhood inside the image."""
    return max(0, half - low), min(2 * half, half + size - 2 - high)


def patch_quantiles(
    patch: npt.NDArray[np.generic],
    quantiles: tuple[float, ...],
    *,
    lower: tuple[float, ...] = (),
) -> list[float]:
    """Quantiles of a patch's values from its order statistics, in one pass.

    Parameters
    ----------
    patch : ndarray
    quantiles : tuple of float
        Each in [0, 1], by numpy's linear interpolation.
    lower : tuple of float
        Each in [0, 1], as the lower order statistic (numpy's ``method="lower"``): a value of
        the patch itself.

    Returns
    -------
    list of float
        ``quantiles``' values, then ``lower``'s.

    Notes
    -----
    For 8-bit images, and 16-bit ones of at least 4096 pixels, the order statistics come from
    a histogram (exact for integers, and cheaper than a partial sort there); otherwise from one
    partial sort.
    """
    values = patch.ravel()
    last = values.size - 1
    ranks = [q * last for q in quantiles]
    below = [math.floor(r) for r in ranks]
    kth = [k for b in below for k in (b, min(b + 1, last))]
    kth += [math.floor(q * last) for q in lower]
    if values.dtype == np.uint8 or (values.dtype == np.uint16 and values.size >= 4096):
        # the k-th smallest value is the first whose cumulative count exceeds k
        cumulative = np.bincount(values).cumsum()
        order = [float(v) for v in cumulative.searchsorted(kth, side="right").tolist()]
    else:
        part = np.partition(values, sorted(set(kth)))
        order = [float(part[k]) for k in kth]
    out = [
        order[2 * n] + (order[2 * n + 1] - order[2 * n]) * (r - b)
        for n, (r, b) in enumerate(zip(ranks, below, strict=True))
    ]
    return out + order[2 * len(quantiles) :]


def coarse_map(
    image: npt.NDArray[np.generic],
    points: SearchPoints,
    half: int,
    *,
    clip_quantile: float | None = None,
) -> CoarseMap:
    """Raw scores at the integer shifts -half..half about the template (rows = y).

    Parameters
    ----------
    image : (H, W) ndarray
    points : SearchPoints
    half : int
    clip_quantile : float, optional
        Clip the searched pixels at this quantile of the searched patch (its lower order
        statistic, a pixel's value) before scoring: a bound on what a glint, brighter than
        anything else around the plate, can add to the score. None for the plain image.

    Notes
    -----
    The points' weights are splatted on a kernel grid (the patch's row stride, cut to the
    kernel's width) that ``cv2.matchTemplate`` (``TM_CCORR``) correlates with the searched
    patch: one index serves the kernel and the fine map's pixels.
    """
    ox, oy = points.low
    tx, ty = points.high
    width_k, height_k = tx - ox + 2, ty - oy + 2
    stride = width_k + 2 * half
    patch = _crop(image, ox - half, oy - half, stride, height_k + 2 * half)
    flat = np.dot(_row_major(stride), points.floor).astype(np.int64) - (oy * stride + ox)
    index = flat[:, None] + _corner_offsets(stride)
    kernel = np.bincount(index.ravel(), points.corners, minlength=height_k * stride)
    kernel32 = kernel.reshape(height_k, stride)[:, :width_k].astype(np.float32)
    values: npt.NDArray[np.floating[Any]]
    if patch.dtype in _EXACT_IN_FLOAT32:
        values = patch.astype(np.float32)
        values32 = values
    else:
        values = patch.astype(np.float64)
        values32 = values.astype(np.float32)
    clip = math.inf
    if clip_quantile is None:
        low, high = patch_quantiles(patch, (0.05, 0.95))
    else:
        low, high, clip = patch_quantiles(patch, (0.05, 0.95), lower=(clip_quantile,))
        np.minimum(values, clip, out=values)
        if values32 is not values:
            np.minimum(values32, np.float32(clip), out=values32)
    raw = np.asarray(cv2.matchTemplate(values32, kernel32, cv2.TM_CCORR), dtype=np.float32)
    x_first, x_last = _valid_range(ox, tx, image.shape[1], half)
    y_first, y_last = _valid_range(oy, ty, image.shape[0], half)
    return CoarseMap(raw, (y_first, y_last, x_first, x_last), patch, values, flat, high - low, clip)


def steps_at(coarse: CoarseMap, points: SearchPoints, shifts: IntArray) -> FloatArray:
    """Each template point's step, polarity x [I(p - e u) - I(p + e u)], at integer shifts.

    Parameters
    ----------
    coarse : CoarseMap
        Its (clipped) pixels are read.
    points : SearchPoints
    shifts : (C, 2) ndarray of int
        (row, column) indices into ``coarse.raw``.

    Returns
    -------
    (C, M) ndarray
        Raw image units; the row sums are ``coarse.raw`` at those indices (in float64).
    """
    stride = coarse.values.shape[1]
    offset = shifts[:, 0] * stride + shifts[:, 1]
    index = (coarse.first_pixel[:, None] + _corner_offsets(stride)).ravel()
    pixels = coarse.values.reshape(-1)[index[None, :] + offset[:, None]]  # (C, 4K)
    corners = points.corners.reshape(-1, 4)
    terms = np.einsum("ckf,kf->ck", pixels.reshape(shifts.shape[0], -1, 4), corners)  # (C, K)
    m = terms.shape[1] // 2
    return np.asarray(terms[:, :m] + terms[:, m:], dtype=np.float64)


@functools.lru_cache(maxsize=64)
def _row_major(stride: int) -> FloatArray:
    """(2,): it @ (x, y) is the flat index of pixel (x, y) in rows ``stride`` long."""
    out = np.array([1.0, stride])
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def _corner_offsets(stride: int) -> IntArray:
    """Flat offsets of a pixel's 2 x 2 neighbourhood (y0x0, y0x1, y1x0, y1x1)."""
    out = np.array([0, 1, stride, stride + 1])
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def _cell_offsets(stride: int, n_cells: int) -> IntArray:
    """(n^2, 1) flat offsets of an n x n block of pixels in rows ``stride`` apart, row by row."""
    offsets = (np.arange(n_cells)[:, None] * stride + np.arange(n_cells)).reshape(-1, 1)
    offsets.flags.writeable = False
    return offsets


@functools.lru_cache(maxsize=16)
def _class_strides(steps_per_px: int, n_cells: int) -> FloatArray:
    """(2,): it @ (r_x, r_y) is the splat bin of class (r_y, r_x) and cell (0, 0)."""
    out = np.array([n_cells, n_cells * (steps_per_px + 1) * n_cells], dtype=np.float64)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def _fine_tables(steps_per_px: int, n_steps: int, n_cells: int) -> tuple[FloatArray, IntArray]:
    """The constant parts of the table fine map for N = ``steps_per_px``.

    Returns
    -------
    hat : ((N + 1) n_cells, n_steps) ndarray
        Row (i, b), column m: ``hat(i/N + m/N - b)``, ``hat(u) = max(0, 1 - |u|)``.
    bins : (n_cells^2, 4, 1) ndarray of int
        Offsets of the splat bins of a point's n x n cells (a, b) and four classes
        (r_y + {0, 1}, r_x + {0, 1}) from its first bin. Bin (j, a, i, b), for class (j, i) and cell
        (a, b), is at ((j n + a) (N + 1) + i) n + b: the splat is A as it stands, rows (j, a)
        and columns (i, b).
    """
    j = np.arange(steps_per_px + n_steps)[:, None]
    hat = np.maximum(0.0, 1.0 - np.abs(j / steps_per_px - np.arange(n_cells)))  # (J, n)
    table = np.stack([hat[i : i + n_steps] for i in range(steps_per_px + 1)])  # (N+1, F, n)
    hat_table = np.ascontiguousarray(table.transpose(0, 2, 1).reshape(-1, n_steps))
    row = (steps_per_px + 1) * n_cells  # one row (j, a) of A
    classes = np.array([0, n_cells, n_cells * row, n_cells * row + n_cells])
    cells = (np.arange(n_cells)[:, None] * row + np.arange(n_cells)).ravel()
    bins = (cells[:, None] + classes)[:, :, None]
    hat_table.flags.writeable = False
    bins.flags.writeable = False
    return hat_table, bins


def fine_cells(n_steps: int, steps_per_px: int) -> int:
    """Pixels per axis that a grid of ``n_steps`` nodes 1/N px apart reads from each point."""
    return math.ceil((n_steps - 1) / steps_per_px) + 2


def _table_fine_map(
    values: npt.NDArray[np.floating[Any]],
    first_cell: IntArray,
    fine_bin: IntArray,
    fine_corners: FloatArray,
    n_steps: int,
    steps_per_px: int,
) -> FloatArray:
    """Raw scores on a grid of ``n_steps`` x ``n_steps`` shifts 1/N px apart, exact bilinear.

    Point k sits at its pixel ``first_cell[k]`` (a flat index into the contiguous 2-D
    ``values``, which holds every pixel the grid reads) plus psi_k (in [0, 1]^2) at the grid's
    first node; node m adds m/N along each axis. Rows = y. ``fine_bin`` and ``fine_corners``
    are psi's class and weights (:func:`_fine_classes`, :func:`_corner_weights`).
    """
    n_cells = fine_cells(n_steps, steps_per_px)
    hat, bins = _fine_tables(steps_per_px, n_steps, n_cells)
    cells = values.reshape(-1)[_cell_offsets(values.shape[1], n_cells) + first_cell]  # (n^2, K)
    index = bins + fine_bin  # (n^2, 4, K)
    products = cells[:, None, :] * fine_corners  # float64
    size = hat.shape[0]
    splat = np.zeros(size * size)
    np.add.at(splat, index.ravel(), products.ravel())  # numpy's fast path beats bincount here
    return np.asarray(hat.T @ splat.reshape(size, size) @ hat, dtype=np.float64)


def _general_fine_map(
    image: npt.NDArray[np.generic],
    points: FloatArray,
    weights: FloatArray,
    centre_shift: FloatArray,
    steps: FloatArray,
    clip: float = math.inf,
) -> FloatArray:
    """Raw scores at shifts centre_shift + (steps[i], steps[j]), rows = y, exact bilinear.

    The general grid (any step, ``points`` (K, 2)); :func:`_table_fine_map` is the fast path
    for steps of 1/N px. Per point k the term is ``w_k wy_k^T C_k wx_k``: C_k the n x n image
    cells the point visits over the grid, wx_k and wy_k (n, F) its bilinear weights.
    """
    n_points, n_steps = points.shape[0], steps.size
    n_cells = math.ceil(steps[-1] - steps[0]) + 2
    first = points + centre_shift + steps[0]
    start = np.floor(first).astype(np.int64)  # (K, 2)
    pos = (first - start)[:, None, :] + (steps - steps[0])[None, :, None]  # (K, F, 2) local
    cell = np.minimum(np.floor(pos).astype(np.int64), n_cells - 2)
    frac = pos - cell
    x0, y0 = start.min(axis=0)
    x1, y1 = start.max(axis=0) + n_cells
    patch = np.asarray(_crop(image, int(x0), int(y0), int(x1 - x0), int(y1 - y0)), np.float64)
    if clip < math.inf:
        patch = np.minimum(patch, clip)
    rows = (start[:, 1] - y0)[:, None] + np.arange(n_cells)  # (K, n)
    cols = (start[:, 0] - x0)[:, None] + np.arange(n_cells)
    cells = patch[rows[:, :, None], cols[:, None, :]]  # (K, n_y, n_x)
    k_idx = np.arange(n_points)[:, None]
    f_idx = np.arange(n_steps)[None, :]
    wx = np.zeros((n_points, n_steps, n_cells))
    wy = np.zeros_like(wx)
    wx[k_idx, f_idx, cell[..., 0]] = 1.0 - frac[..., 0]
    wx[k_idx, f_idx, cell[..., 0] + 1] = frac[..., 0]
    wy[k_idx, f_idx, cell[..., 1]] = (1.0 - frac[..., 1]) * weights[:, None]
    wy[k_idx, f_idx, cell[..., 1] + 1] = frac[..., 1] * weights[:, None]
    along_x = np.einsum("kab,kfb->kaf", cells, wx)  # (K, n_y, F_x)
    return np.asarray(np.einsum("kga,kaf->gf", wy, along_x), dtype=np.float64)


def fine_map(
    image: npt.NDArray[np.generic],
    points: SearchPoints,
    coarse: CoarseMap,
    half: int,
    integer_shift: tuple[float, float],
    steps: FloatArray,
) -> FloatArray:
    """Raw scores at shifts ``integer_shift + (steps[i], steps[j])`` (rows = y), exact bilinear.

    Parameters
    ----------
    image : (H, W) ndarray
    points : SearchPoints
        With fine-grid weights when ``steps`` are 1/N px apart (the table path).
    coarse : CoarseMap
        Its patch serves the fine grid's pixels when they lie in it; pixels read from the
        image are clipped at its ``clip`` alike.
    half : int
        The integer window's half width.
    integer_shift : (x, y) floats
    steps : (F,) ndarray
        Offsets of the grid, symmetric about 0.
    """
    shift_x, shift_y = integer_shift
    if not points.steps_per_px:
        centre_shift = np.array([shift_x, shift_y])
        return _general_fine_map(
            image, points.points.T, points.weights, centre_shift, steps, coarse.clip
        )
    step_values = steps.tolist()
    n_steps = len(step_values)
    n_cells = fine_cells(n_steps, points.steps_per_px)
    # the grid's first node, relative to the points
    first_x, first_y = step_values[0] + shift_x, step_values[0] + shift_y
    dx, dy = int(first_x), int(first_y)
    if (
        points.fine_bin is not None
        and points.fine_corners is not None
        and first_x.is_integer()
        and first_y.is_integer()
        and -half <= min(dx, dy)
        and max(dx, dy) <= half + 2 - n_cells
    ):  # the points' own sub-pixel parts, and every pixel in the searched patch
        stride = coarse.values.shape[1]
        first_cell = coarse.first_pixel + ((half + dy) * stride + half + dx)
        return _table_fine_map(
            coarse.values,
            first_cell,
            points.fine_bin,
            points.fine_corners,
            n_steps,
            points.steps_per_px,
        )
    first = np.array([[first_x], [first_y]])
    shifted = points.points + first
    start = np.floor(shifted)
    low, high = start.min(axis=1).tolist(), start.max(axis=1).tolist()
    x0, y0 = int(low[0]), int(low[1])
    width, height = int(high[0]) + n_cells - x0, int(high[1]) + n_cells - y0
    cells = np.asarray(_crop(image, x0, y0, width, height), dtype=np.float64)
    if coarse.clip < math.inf:
        cells = np.minimum(cells, coarse.clip)
    first_cell = np.dot(_row_major(width), start).astype(np.int64) - (y0 * width + x0)
    psi = np.empty((3, points.weights.size))
    np.subtract(shifted, start, out=psi[1:])
    fine_bin = _fine_classes(psi[1:], points.steps_per_px, n_cells, psi[1:])
    corners = _corner_weights(psi, points.weights).reshape(4, -1)
    return _table_fine_map(cells, first_cell, fine_bin, corners, n_steps, points.steps_per_px)
