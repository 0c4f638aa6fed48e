"""Where on the image each part of a scene can show: pixel windows and sample grids.

The renderer ray-casts only inside windows: the pixel box around each primitive's projection
(:func:`primitive_windows`, from spheres that cover it), around its shadow on the ground
(:func:`shadow_windows`) and around a plate's rim (:func:`plate_window`). A
:class:`SampleGrid` is every ``step``-th pixel of the union of such windows, with, for each
primitive, the grid points its window covers, so that each ray is tested only against the
primitives it may hit.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._types import BoolArray, FloatArray
from kvres_core.camera import CameraModel
from kvres_core.sim.scene import Cylinder, Plate, Primitive

__all__ = ["PixelBox", "SampleGrid", "plate_window", "primitive_windows", "shadow_windows"]


PixelBox = tuple[int, int, int, int]  # (x0, y0, x1, y1): columns x0:x1, rows y0:y1


class SampleGrid:
    """Every ``step``-th pixel of a window, and for each primitive the grid cells it may hit."""

    def __init__(self, boxes: Sequence[PixelBox | None], step: int, w: int, h: int) -> None:
        ok = [b for b in boxes if b is not None]
        self.x0 = min(b[0] for b in ok)
        self.y0 = min(b[1] for b in ok)
        self.x1 = max(b[2] for b in ok)
        self.y1 = max(b[3] for b in ok)
        self.width = w
        ys = np.unique(np.arange(self.y0, self.y1 + step, step).clip(max=h - 1))
        xs = np.unique(np.arange(self.x0, self.x1 + step, step).clip(max=w - 1))
        self.ys, self.xs = ys, xs
        self.shape = (len(ys), len(xs))
        # each primitive's rows r0:r1 and columns c0:c1 of the grid (one more on each side)
        self.cells: list[tuple[int, int, int, int] | None] = []
        for b in boxes:
            if b is None:
                self.cells.append(None)
                continue
            r0, r1 = int(np.searchsorted(ys, b[1])), int(np.searchsorted(ys, b[3]))
            c0, c1 = int(np.searchsorted(xs, b[0])), int(np.searchsorted(xs, b[2]))
            self.cells.append((max(r0 - 1, 0), r1 + 1, max(c0 - 1, 0), c1 + 1))

    @property
    def index(self) -> npt.NDArray[np.intp]:
        """Pixel index (row * width + column) of every grid point, row-major."""
        return np.asarray((self.ys[:, None] * self.width + self.xs[None, :]).ravel())

    @property
    def pools(self) -> list[npt.NDArray[np.intp]]:
        """For each primitive, the (row-major) grid points inside its cells."""
        n_c = self.shape[1]
        out = []
        for cell in self.cells:
            if cell is None:
                out.append(np.zeros(0, dtype=np.intp))
                continue
            r0, r1, c0, c1 = cell
            r1, c1 = min(r1, self.shape[0]), min(c1, n_c)
            out.append((np.arange(r0, r1)[:, None] * n_c + np.arange(c0, c1)[None, :]).ravel())
        return out

    def pools_of(
        self, rows: npt.NDArray[np.intp], cols: npt.NDArray[np.intp]
    ) -> list[npt.NDArray[np.intp]]:
        """For each primitive, which of the grid points (rows, cols) lie inside its cells."""
        out = []
        for cell in self.cells:
            if cell is None:
                out.append(np.zeros(0, dtype=np.intp))
                continue
            r0, r1, c0, c1 = cell
            inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
            out.append(np.flatnonzero(inside))
        return out

    def crop(self, keep: BoolArray) -> tuple[slice, slice]:
        """Shrink the grid to the points where ``keep`` (shape) holds, plus one around.

        Returns the row and column slices of the grid that remain (empty when none does).
        """
        rows = np.flatnonzero(keep.any(axis=1))
        cols = np.flatnonzero(keep.any(axis=0))
        if rows.size == 0:
            r = c = slice(0, 0)
        else:
            r = slice(max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, self.shape[0]))
            c = slice(max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, self.shape[1]))
        self.ys, self.xs = self.ys[r], self.xs[c]
        self.shape = (len(self.ys), len(self.xs))
        if self.ys.size and self.xs.size:
            self.y0, self.y1 = int(self.ys[0]), int(self.ys[-1]) + 1
            self.x0, self.x1 = int(self.xs[0]), int(self.xs[-1]) + 1
        else:
            self.y0 = self.y1 = self.x0 = self.x1 = 0
        return r, c

    def upsample(self, values: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Bilinear interpolation of grid values (shape) onto the window's pixels."""
        mx = np.interp(np.arange(self.x0, self.x1), self.xs, np.arange(len(self.xs)))
        my = np.interp(np.arange(self.y0, self.y1), self.ys, np.arange(len(self.ys)))
        gx, gy = np.meshgrid(mx.astype(np.float32), my.astype(np.float32))
        return np.asarray(
            cv2.remap(values, gx, gy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
            dtype=np.float32,
        )


def _fibonacci_sphere(n: int) -> FloatArray:
    """``n`` nearly evenly spread unit vectors (a Fibonacci lattice), (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + np.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


_SPHERE_POINTS = _fibonacci_sphere(64)


def _footprint(prim: Primitive) -> list[tuple[FloatArray, float]]:
    """Spheres (centre, radius) that together cover a primitive: a chain along a cylinder."""
    if isinstance(prim, Cylinder):
        n = max(2, int(np.ceil(prim.length_m / max(prim.radius_m, 0.02))) + 1)
        pts = prim.start + np.linspace(0.0, 1.0, n)[:, None] * (prim.end - prim.start)
        reach = 0.5 * prim.length_m / (n - 1) + prim.radius_m
        return [(p, reach) for p in pts]
    return [(prim.bounding_centre, prim.bounding_radius)]


def primitive_windows(model: CameraModel, primitives: Sequence[Primitive]) -> list[PixelBox | None]:
    """Pixel box around each primitive's projection (its covering spheres), or None."""
    spheres = [_footprint(p) for p in primitives]
    centres = np.array([c for group in spheres for c, _ in group])
    radii = np.array([r for group in spheres for _, r in group])
    owner = np.repeat(np.arange(len(primitives)), [len(g) for g in spheres])
    return _sphere_boxes(model, centres, radii, owner, len(primitives), whole_if_near=True)


def _sphere_boxes(
    model: CameraModel,
    centres: FloatArray,
    radii: FloatArray,
    owner: npt.NDArray[np.intp],
    n: int,
    *,
    whole_if_near: bool,
) -> list[PixelBox | None]:
    """Pixel boxes of groups of spheres (``owner`` says whose), clipped to the image."""
    rel = centres - model.c
    dist = np.linalg.norm(rel, axis=1)
    ahead = rel @ model.a
    behind = ahead < -radii  # wholly behind the camera
    # about the camera, or beside it: test the ray of every pixel
    whole = ~behind & ((dist <= 1.5 * radii) | (ahead < 0.1 * dist))
    sel = ~behind & ~whole
    uv = np.full((len(centres), 2), np.nan)
    if np.any(sel):
        uv[sel], _ = model.project(centres[sel])
    whole |= sel & ~np.all(np.isfinite(uv), axis=1)
    r_px = 1.6 * 460.0 * radii / np.maximum(dist, 1e-9) + 3.0
    # a sphere beside the camera (not around it): the box of its surface's projection
    beside = np.flatnonzero(whole & (dist > 1.5 * radii))
    surface: dict[int, FloatArray] = {}
    if beside.size:
        # all their surface points in one projection; the part behind the camera is unseen
        pts = centres[beside, None, :] + 1.15 * radii[beside, None, None] * _SPHERE_POINTS
        rel_s = pts - model.c
        front = rel_s @ model.a > -0.1 * np.linalg.norm(rel_s, axis=2)
        uv_all = np.full((*front.shape, 2), np.nan)
        uv_all[front], _ = model.project(pts[front])
        for n_i, i in enumerate(beside):
            if not np.any(front[n_i]):
                whole[i] = False  # all behind: nothing to see
                continue
            uv_s = uv_all[n_i][front[n_i]]
            if np.all(np.isfinite(uv_s)):
                surface[int(i)] = uv_s
    boxes: list[PixelBox | None] = []
    for k in range(n):
        mine = owner == k
        mine_whole = np.flatnonzero(whole & mine)
        if whole_if_near and any(int(i) not in surface for i in mine_whole):
            boxes.append((0, 0, model.xdim, model.ydim))
            continue
        use = mine & sel & np.all(np.isfinite(uv), axis=1)
        extra = [surface[int(i)] for i in mine_whole] if whole_if_near else []
        if not np.any(use) and not extra:
            boxes.append(None)
            continue
        u = np.concatenate([uv[use, 0], *(e[:, 0] for e in extra)])
        v = np.concatenate([uv[use, 1], *(e[:, 1] for e in extra)])
        r = np.concatenate([r_px[use], *(np.full(len(e), 6.0) for e in extra)])
        x0, y0 = max(int(np.floor((u - r).min())), 0), max(int(np.floor((v - r).min())), 0)
        x1 = min(int(np.ceil((u + r).max())) + 1, model.xdim)
        y1 = min(int(np.ceil((v + r).max())) + 1, model.ydim)
        boxes.append((x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None)
    return boxes


def shadow_windows(
    model: CameraModel,
    primitives: Sequence[Primitive],
    sun: FloatArray,
    ground_z_m: float,
) -> list[PixelBox | None]:
    """Pixel box around each primitive's shadow on the ground plane, or None."""
    spheres = [_footprint(p) for p in primitives]
    centres = np.array([c for group in spheres for c, _ in group])
    radii = np.array([r for group in spheres for _, r in group])
    owner = np.repeat(np.arange(len(primitives)), [len(g) for g in spheres])
    mu = (centres[:, 2] - ground_z_m) / sun[2]  # centre - mu sun lies on the ground
    spots = centres - mu[:, None] * sun
    return _sphere_boxes(
        model, spots, radii / abs(sun[2]), owner, len(primitives), whole_if_near=False
    )


def plate_window(model: CameraModel, plate: Plate) -> PixelBox | None:
    """Pixel box around the projected rim of a plate (plus 2 pixels), or None."""
    if float(plate.normal @ (model.c - plate.centre)) <= 0.0:
        return None  # seen from behind: the plate's face is not visible
    u, v = plate.axis_u, np.cross(plate.normal, plate.axis_u)
    t = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    rim = plate.centre + 1.05 * plate.radius_m * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
    if np.any((rim - model.c) @ model.a <= 0.0):
        return None
    uv, _ = model.project(rim)
    if not np.all(np.isfinite(uv)):
        return None
    x0 = max(int(np.floor(uv[:, 0].min())) - 2, 0)
    y0 = max(int(np.floor(uv[:, 1].min())) - 2, 0)
    x1 = min(int(np.ceil(uv[:, 0].max())) + 3, model.xdim)
    y1 = min(int(np.ceil(uv[:, 1].max())) + 3, model.ydim)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1
