"""The plate windows: one ray per pixel, and ``supersample``² rays where an edge crosses.

Around each fiducial plate the renderer casts a ray through every pixel centre, marks the
pixels whose centre sees another primitive, ring zone or shadow side than a neighbour's, and
averages ``supersample`` x ``supersample`` samples in those: inside the plate from its local
affine map (:func:`_plate_edges`, no rays cast), elsewhere by rays interpolated from the
cached per-pixel rays (:func:`_subpixel_rays`). Ring edges are so anti-aliased and lie where
the camera model projects them.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._types import BoolArray, FloatArray
from kvres_core.camera import CameraModel
from kvres_core.sim.scene import Lighting, Plate, Primitive, composite
from kvres_core.sim.windows import PixelBox

__all__ = ["render_plate_window"]


def render_plate_window(
    model: CameraModel,
    rays: tuple[FloatArray, FloatArray],
    image: npt.NDArray[np.float32],
    background: npt.NDArray[np.float32],
    depth: npt.NDArray[np.float32],
    box: PixelBox,
    primitives: Sequence[Primitive],
    windows: Sequence[PixelBox | None],
    light: Lighting,
    *,
    supersample: int,
) -> None:
    """Render a plate's window with one ray per pixel, and ``supersample``² at edges.

    Parameters
    ----------
    model : CameraModel
    rays : tuple of (H*W, 3) ndarray
        The model's per-pixel ray origins and unit directions (row-major pixels).
    image : (H, W) float32 ndarray
        Radiance so far (background and arm); the window ``box`` is overwritten.
    background : (y1 - y0, x1 - x0) float32 ndarray
        What lies behind the arm in the window (y0:y1, x0:x1 of ``box``).
    depth : (H, W) float32 ndarray
        Distance along each pixel's ray to the background (rays stop there).
    box : (x0, y0, x1, y1)
        The plate's window.
    primitives : sequence of Primitive
        The scene.
    windows : sequence of (x0, y0, x1, y1) or None
        Each primitive's pixel box (None: not in view); only those meeting ``box`` are cast.
    light : Lighting
    supersample : int
        Samples per pixel side at the edge pixels.

    Notes
    -----
    A pixel is an edge pixel when its centre ray sees another primitive, ring zone or
    shadow side than one of its 8 neighbours' (and the pixels next to those): any edge
    that crosses a pixel separates its centre from a neighbour's, so the pixels left with
    one ray are whole and their centre value is their mean.
    """
    x0, y0, x1, y1 = box
    # only the primitives whose own window meets the plate's can show in it
    near = [
        k
        for k, w in enumerate(windows)
        if w is not None and w[0] < x1 and w[2] > x0 and w[1] < y1 and w[3] > y0
    ]
    prims = [primitives[k] for k in near]
    ny, nx = y1 - y0, x1 - x0
    pix = ((np.arange(y0, y1)[:, None]) * model.xdim + np.arange(x0, x1)[None, :]).ravel()
    ray_o, ray_d = rays
    o, d = ray_o[pix], ray_d[pix]
    limit = depth.ravel()[pix].astype(np.float64)
    behind = background.ravel()
    radiance, hit, index, t = composite(
        prims, o, d, light, common_origin=(model.c, 0.02), unit=True, limit=limit
    )
    zone = index.copy()
    for k, prim in enumerate(prims):
        if isinstance(prim, Plate):
            on = index == k
            zone[on] = 1000 * (k + 1) + prim.zones(o[on] + t[on, None] * d[on])
    z = zone.reshape(ny, nx)
    edge = np.zeros((ny, nx), dtype=bool)
    for dy, dx in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = z[dy:, max(dx, 0) : nx + min(dx, 0)]
        b = z[: ny - dy, max(-dx, 0) : nx + min(-dx, 0)]
        differ = a != b
        edge[dy:, max(dx, 0) : nx + min(dx, 0)] |= differ
        edge[: ny - dy, max(-dx, 0) : nx + min(-dx, 0)] |= differ
    edge = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    values = np.where(hit, radiance, behind)
    s = supersample
    offsets = (np.arange(s) + 0.5) / s - 0.5
    oy, ox = np.meshgrid(offsets, offsets, indexing="ij")
    points = o + np.where(hit, t, 0.0)[:, None] * d
    for k, prim in enumerate(prims):
        if isinstance(prim, Plate):
            done = _plate_edges(prim, index == k, edge, points, d, ox, oy, light, values)
            edge &= ~done
    fine = np.flatnonzero(edge.ravel())
    if fine.size:
        cx = (x0 + fine % nx).astype(np.float64)
        cy = (y0 + fine // nx).astype(np.float64)
        so, sd = _subpixel_rays(model, rays, cx, cy, ox.ravel(), oy.ravel())
        rep = np.repeat(fine, s * s)
        rad, shit, _, _ = composite(
            prims, so, sd, light, common_origin=(model.c, 0.02), unit=True, limit=limit[rep]
        )
        sub = np.where(shit, rad, behind[rep]).reshape(fine.size, s * s)
        values[fine] = sub.mean(axis=1)
    image[y0:y1, x0:x1] = values.reshape(ny, nx).astype(np.float32)


def _subpixel_rays(
    model: CameraModel,
    rays: tuple[FloatArray, FloatArray],
    cx: FloatArray,
    cy: FloatArray,
    ox: FloatArray,
    oy: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Rays (len(cx) * len(ox), 3) at pixel (cx, cy) + (ox, oy), from the cached rays.

    First order about the pixel's own ray, with central differences of its neighbours'
    (one-sided at the image border): the second-order term of the hazcam model over
    half a pixel is some 1e-5 pixel.
    """
    origins, dirs = rays
    w, h = model.xdim, model.ydim
    c = cx.astype(np.intp)
    r = cy.astype(np.intp)
    cl, cr = np.maximum(c - 1, 0), np.minimum(c + 1, w - 1)
    ru, rd = np.maximum(r - 1, 0), np.minimum(r + 1, h - 1)
    out = []
    for field in (origins, dirs):
        centre = field[r * w + c]
        d_col = (field[r * w + cr] - field[r * w + cl]) / (cr - cl)[:, None]
        d_row = (field[rd * w + c] - field[ru * w + c]) / (rd - ru)[:, None]
        sub = (
            centre[:, None, :]
            + ox[None, :, None] * d_col[:, None, :]
            + oy[None, :, None] * d_row[:, None, :]
        )
        out.append(sub.reshape(-1, 3))
    sub_o, sub_d = out
    return sub_o, sub_d / np.linalg.norm(sub_d, axis=1, keepdims=True)


def _plate_edges(
    plate: Plate,
    on: BoolArray,
    edge: BoolArray,
    points: FloatArray,
    directions: FloatArray,
    ox: FloatArray,
    oy: FloatArray,
    light: Lighting,
    values: FloatArray,
) -> BoolArray:
    """Supersample the edge pixels inside a plate without casting rays.

    Where a pixel and its 8 neighbours all see the plate, the plate coordinates of its
    sub-pixel samples follow from the centre's by the local affine map (central
    differences of the neighbours' coordinates; the map's curvature moves them by some
    1e-4 pixel). Fills ``values`` (flat) there and returns those pixels (window shape).
    """
    mask = on.reshape(edge.shape)
    inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = False
    inner &= edge
    rows, cols = np.nonzero(inner)
    if rows.size == 0:
        return inner
    u, v = plate.axis_u, np.cross(plate.normal, plate.axis_u)
    rel = points.reshape(*edge.shape, 3) - plate.centre
    x, y = rel @ u, rel @ v
    dx_c = 0.5 * (x[rows, cols + 1] - x[rows, cols - 1])  # per pixel along a line
    dx_r = 0.5 * (x[rows + 1, cols] - x[rows - 1, cols])
    dy_c = 0.5 * (y[rows, cols + 1] - y[rows, cols - 1])
    dy_r = 0.5 * (y[rows + 1, cols] - y[rows - 1, cols])
    sx = x[rows, cols][:, None] + dx_c[:, None] * ox.ravel() + dx_r[:, None] * oy.ravel()
    sy = y[rows, cols][:, None] + dy_c[:, None] * ox.ravel() + dy_r[:, None] * oy.ravel()
    sub = plate.centre + sx.reshape(-1, 1) * u + sy.reshape(-1, 1) * v
    flat = rows * edge.shape[1] + cols
    looks = np.repeat(directions[flat], ox.size, axis=0)
    radiance = plate.shade(sub, looks, light).reshape(rows.size, ox.size)
    values[flat] = radiance.mean(axis=1)
    return inner
