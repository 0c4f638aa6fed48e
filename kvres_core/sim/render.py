"""Render one camera's view of a rig at a pose: cached background, arm, turret and plate.

Speed comes from levels of detail:

1. the background (terrain, sky, the rover's deck and wheels) is computed once per camera
   model and site from the model's per-pixel rays (unprojected every 8 pixels, cubic splines
   in between), and cached with the depth of the rover's parts (the arm may pass behind them)
   and the ground's radiance in shadow;
2. the arm's shadow on the ground is ray-cast towards the sun from every 6th pixel of each
   part's shadow window, and blended in with a soft edge;
3. the arm's links and the turret are ray-cast on every 4th pixel of their windows, then on
   every 2nd pixel only in the cells whose corners see different parts, and blended in
   (premultiplied, bilinear);
4. each fiducial's plate window is ray-cast once per pixel, and with ``supersample`` x
   ``supersample`` samples per pixel where a ring, shadow or part edge crosses (inside the
   plate from its affine map, elsewhere by rays), so that ring edges are anti-aliased and
   lie where the camera model projects them.

The result is noise-free radiance; :mod:`~kvres_core.sim.imaging` adds the sensor. The
scene comes from :func:`~kvres_core.sim.pose_scene.build_scene` (re-exported here, with
:func:`~kvres_core.sim.pose_scene.fiducial_truth`), the windows and sample grids from
:mod:`~kvres_core.sim.windows`, and level 4 is :mod:`~kvres_core.sim.supersample`.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline

from kvres_core._types import FloatArray
from kvres_core.camera import CameraModel
from kvres_core.sim.background import (
    BackgroundLayers,
    Site,
    background_layers,
    mer_rover_parts,
)
from kvres_core.sim.pose_scene import FiducialTruth, PlateLook, build_scene, fiducial_truth
from kvres_core.sim.scene import Lighting, Plate, Primitive, composite
from kvres_core.sim.supersample import render_plate_window
from kvres_core.sim.windows import (
    PixelBox,
    SampleGrid,
    plate_window,
    primitive_windows,
    shadow_windows,
)
from kvres_core.sim.world import Rig

__all__ = [
    "FiducialTruth",
    "PlateLook",
    "Renderer",
    "build_scene",
    "fiducial_truth",
]


def _model_key(model: CameraModel) -> tuple[float, ...]:
    return tuple(np.concatenate([np.ravel(getattr(model, f)) for f in model.vector_fields]))


def _interpolated_rays(model: CameraModel, step: int) -> tuple[FloatArray, FloatArray]:
    """Per-pixel rays (H*W, 3) unprojected on a grid of ``step`` pixels, cubic in between.

    The model's rays are smooth: over 8 pixels the interpolated rays of the MER hazcam's
    CAHVORE model reproject within a few thousandths of a pixel of the exact ones.
    """
    nx = -(-(model.xdim - 1) // step) + 1
    ny = -(-(model.ydim - 1) // step) + 1
    gx = np.linspace(0.0, model.xdim - 1.0, nx)
    gy = np.linspace(0.0, model.ydim - 1.0, ny)
    jj, ii = np.meshgrid(gx, gy)
    origins, dirs = model.unproject(np.stack([jj.ravel(), ii.ravel()], axis=1))
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    out = []
    for grid in (origins, dirs):
        # separable cubic splines: along the lines, then along the samples
        by_line = CubicSpline(gy, grid.reshape(ny, nx, 3), axis=0)(np.arange(model.ydim))
        full = CubicSpline(gx, by_line, axis=1)(np.arange(model.xdim))
        out.append(np.asarray(full, dtype=np.float64).reshape(-1, 3))
    origins_px, dirs_px = out
    dirs_px /= np.linalg.norm(dirs_px, axis=1, keepdims=True)
    return origins_px, dirs_px


class Renderer:
    """Renders noise-free radiance images of a rig, caching rays and backgrounds per camera.

    Parameters
    ----------
    rig : Rig
    supersample : int
        Rays per pixel side in the plate windows (4 gives 16 rays per pixel).
    coarse_step : int
        Pixel step of the ray-cast of the arm and turret at their edges (twice that inside).
    shadow_step : int
        Pixel step of the ray-cast of the arm's shadow on the ground.
    max_cached : int
        Number of (camera, site) backgrounds kept.
    vignetting : float
        Fall-off of the lens towards the corners: the gain is
        ``1 - vignetting * sin^2(angle from the axis)``, about 0.5 in the corners of the
        hazcam frame for the default.
    """

    def __init__(
        self,
        rig: Rig,
        *,
        supersample: int = 4,
        coarse_step: int = 2,
        shadow_step: int = 6,
        max_cached: int = 8,
        vignetting: float = 0.45,
    ) -> None:
        if supersample < 1 or coarse_step < 1 or shadow_step < 1:
            raise ValueError(
                "supersample, coarse_step and shadow_step must be >= 1, got "
                f"{supersample}, {coarse_step}, {shadow_step}"
            )
        if not 0.0 <= vignetting < 1.0:
            raise ValueError(f"vignetting must be in [0, 1), got {vignetting!r}")
        self.rig = rig
        self.supersample = supersample
        self.coarse_step = coarse_step
        self.shadow_step = shadow_step
        self.max_cached = max_cached
        self.vignetting = vignetting
        self._rays: dict[tuple[float, ...], tuple[FloatArray, FloatArray]] = {}
        self._spread: dict[tuple[float, ...], float] = {}
        self._gain: dict[tuple[float, ...], npt.NDArray[np.float32]] = {}
        self._backgrounds: dict[tuple[tuple[float, ...], Site], BackgroundLayers] = {}
        self._parts = mer_rover_parts() if rig.style == "mars" else []

    # -- caches ------------------------------------------------------------------------------

    def _nearest_cached(self, model: CameraModel) -> tuple[float, ...] | None:
        """A cached model whose rays differ from ``model``'s by under 0.3 pixel."""
        key = _model_key(model)
        if key in self._rays:
            return key
        probe = np.array([[0.5, 0.3], [0.5, 0.9], [0.1, 0.7], [0.9, 0.7]]) * model.xdim
        for other in self._rays:
            origins, dirs = self._rays[other]
            idx = probe[:, 1].astype(int) * model.xdim + probe[:, 0].astype(int)
            pts = origins[idx] + dirs[idx] * 2.0
            uv, _ = model.project(pts)
            if np.all(np.abs(uv - np.floor(probe)) < 0.3):
                return other
        return None

    def _key(self, model: CameraModel) -> tuple[float, ...]:
        key = self._nearest_cached(model)
        if key is not None:
            return key
        key = _model_key(model)
        origins, dirs = _interpolated_rays(model, 8)
        if len(self._rays) >= self.max_cached:
            oldest = next(iter(self._rays))
            for cache in (self._rays, self._spread, self._gain):
                cache.pop(oldest)
        self._rays[key] = (origins, dirs)
        # how far CAHVORE's moving pupil takes the ray origins from C (a few mm)
        self._spread[key] = float(np.max(np.linalg.norm(origins - model.c, axis=1))) + 1e-4
        sin2 = 1.0 - np.clip(dirs @ model.a, -1.0, 1.0) ** 2
        gain = 1.0 - self.vignetting * sin2
        self._gain[key] = gain.reshape(model.ydim, model.xdim).astype(np.float32)
        return key

    @property
    def rover_parts(self) -> list[Primitive]:
        """The rover's own parts in the background (deck, wheels), rover frame."""
        return list(self._parts)

    def rays(self, model: CameraModel) -> tuple[FloatArray, FloatArray]:
        """Per-pixel ray origins and unit directions (H*W, 3) of ``model`` (cached)."""
        return self._rays[self._key(model)]

    def layers(self, model: CameraModel, site: Site) -> BackgroundLayers:
        """Background layers (each (H, W) float32) of ``model`` at ``site`` (cached)."""
        key = self._key(model)
        cache_key = (key, site)
        if cache_key not in self._backgrounds:
            origins, dirs = self._rays[key]
            flat = background_layers(site, origins, dirs, rover_parts=self._parts)
            shape = (model.ydim, model.xdim)
            if len(self._backgrounds) >= self.max_cached:
                self._backgrounds.pop(next(iter(self._backgrounds)))
            self._backgrounds[cache_key] = BackgroundLayers(
                *(np.asarray(v, dtype=np.float32).reshape(shape) for v in flat.__dict__.values())
            )
        return self._backgrounds[cache_key]

    def background(self, model: CameraModel, site: Site) -> npt.NDArray[np.float32]:
        """Radiance (H, W) of the terrain, sky and rover parts for ``model`` at ``site``."""
        return np.asarray(self.layers(model, site).radiance, dtype=np.float32)

    # -- rendering ---------------------------------------------------------------------------

    def _cast_shadows(
        self,
        model: CameraModel,
        site: Site,
        base: npt.NDArray[np.float32],
        layers: BackgroundLayers,
        primitives: Sequence[Primitive],
        light: Lighting,
    ) -> None:
        """Darken the ground in the shadow of ``primitives`` (in place on ``base``)."""
        sun = light.sun_vector()
        if sun[2] > -0.08:  # the sun within 5 degrees of the horizon: no shadow drawn
            return
        boxes = shadow_windows(model, primitives, sun, site.ground_z_m)
        if all(b is None for b in boxes):
            return
        grid = SampleGrid(boxes, self.shadow_step, model.xdim, model.ydim)
        origins, dirs = self.rays(model)
        o, d = origins[grid.index], dirs[grid.index]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d[:, 2] > 1e-6, (site.ground_z_m - o[:, 2]) / d[:, 2], np.inf)
        on_ground = np.isfinite(t) & (t < layers.depth.ravel()[grid.index])
        ground = o + np.where(on_ground, t, 0.0)[:, None] * d
        shade = np.zeros(grid.index.size, dtype=bool)
        for prim, pool in zip(primitives, grid.pools, strict=True):
            pool = pool[on_ground[pool] & ~shade[pool]]
            if pool.size:
                toward = np.broadcast_to(sun, (pool.size, 3))
                shade[pool] |= np.isfinite(prim.hit(ground[pool], toward))
        if not np.any(shade):
            return
        alpha = grid.upsample(shade.reshape(grid.shape).astype(np.float32))
        # a soft edge, as the penumbra of the sun's half-degree disc is at a metre or two
        alpha = np.asarray(
            cv2.GaussianBlur(alpha, (0, 0), sigmaX=0.5 * self.shadow_step), dtype=np.float32
        )
        window = (slice(grid.y0, grid.y1), slice(grid.x0, grid.x1))
        base[window] += alpha * (layers.shadowed[window] - base[window])

    def _coarse(
        self,
        model: CameraModel,
        key: tuple[float, ...],
        layers: BackgroundLayers,
        primitives: Sequence[Primitive],
        boxes: Sequence[PixelBox | None],
        light: Lighting,
    ) -> tuple[SampleGrid, npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """Coverage and premultiplied radiance of the arm on the ``coarse_step`` grid.

        Rays are cast on every second point of that grid first; only the cells whose corners
        do not all see the same primitive (and their neighbours) are refined, the others are
        interpolated: a link's inside is smooth, its edges get the full grid.
        """
        grid = SampleGrid(boxes, self.coarse_step, model.xdim, model.ydim)
        origins, dirs = self._rays[key]
        depth = layers.depth.ravel()
        n_r, n_c = grid.shape

        def cast(
            rows: npt.NDArray[np.intp],
            cols: npt.NDArray[np.intp],
            pools: list[npt.NDArray[np.intp]],
        ) -> tuple[FloatArray, npt.NDArray[np.intp]]:
            pix = grid.ys[rows] * model.xdim + grid.xs[cols]
            radiance, hit, index, _ = composite(
                primitives,
                origins[pix],
                dirs[pix],
                light,
                candidates=pools,
                common_origin=(model.c, self._spread[key]),
                unit=True,
                limit=depth[pix].astype(np.float64),
            )
            return np.where(hit, radiance, 0.0), index

        cover = np.zeros(grid.shape, dtype=np.float32)
        premult = np.zeros(grid.shape, dtype=np.float32)
        rows = np.unique(np.r_[np.arange(0, n_r, 2), n_r - 1])
        cols = np.unique(np.r_[np.arange(0, n_c, 2), n_c - 1])
        if len(rows) < 3 or len(cols) < 3:
            rr, cc = (a.ravel() for a in np.meshgrid(np.arange(n_r), np.arange(n_c), indexing="ij"))
            rad, index = cast(rr, cc, grid.pools)
            cover.ravel()[:] = index >= 0
            premult.ravel()[:] = rad
            return grid, cover, premult
        # first pass on the lattice (rows x cols); pools from each primitive's cells
        pools = []
        for cell in grid.cells:
            if cell is None:
                pools.append(np.zeros(0, dtype=np.intp))
                continue
            i0 = max(int(np.searchsorted(rows, cell[0])) - 1, 0)
            j0 = max(int(np.searchsorted(cols, cell[2])) - 1, 0)
            i1, j1 = int(np.searchsorted(rows, cell[1])), int(np.searchsorted(cols, cell[3]))
            pools.append((np.arange(i0, i1)[:, None] * len(cols) + np.arange(j0, j1)).ravel())
        rr, cc = (a.ravel() for a in np.meshgrid(rows, cols, indexing="ij"))
        rad, index = cast(rr, cc, pools)
        idx4 = index.reshape(len(rows), len(cols))
        cells = idx4[:-1, :-1]
        mixed = (cells != idx4[1:, :-1]) | (cells != idx4[:-1, 1:]) | (cells != idx4[1:, 1:])
        grown = cv2.dilate(mixed.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        # interpolate everything from the first pass, then overwrite what is cast again
        c4 = (index >= 0).reshape(len(rows), len(cols)).astype(np.float32)
        p4 = rad.reshape(len(rows), len(cols)).astype(np.float32)
        my = np.interp(np.arange(n_r), rows, np.arange(len(rows))).astype(np.float32)
        mx = np.interp(np.arange(n_c), cols, np.arange(len(cols))).astype(np.float32)
        gx, gy = np.meshgrid(mx, my)
        both = cv2.remap(np.stack([c4, p4], axis=-1), gx, gy, cv2.INTER_LINEAR)
        cover[:], premult[:] = both[..., 0], both[..., 1]
        cell_r = np.minimum(np.searchsorted(rows, np.arange(n_r), side="right") - 1, len(rows) - 2)
        cell_c = np.minimum(np.searchsorted(cols, np.arange(n_c), side="right") - 1, len(cols) - 2)
        again = grown[cell_r][:, cell_c]
        again[np.ix_(rows, cols)] = False
        r2, c2 = np.nonzero(again)
        if r2.size:
            rad, index = cast(r2, c2, grid.pools_of(r2, c2))
            cover[r2, c2] = index >= 0
            premult[r2, c2] = rad
        return grid, cover, premult

    def render(
        self,
        model: CameraModel,
        site: Site,
        primitives: Sequence[Primitive],
        plates: Sequence[Plate],
        light: Lighting,
    ) -> npt.NDArray[np.float32]:
        """Noise-free radiance (H, W) float32 of the scene seen through ``model``."""
        key = self._key(model)
        layers = self.layers(model, site)
        base = np.array(layers.radiance, dtype=np.float32)
        if site.style == "mars":
            self._cast_shadows(model, site, base, layers, primitives, light)
        image = base  # the arm goes on top; the plate windows keep what lies behind it
        plate_boxes = [plate_window(model, plate) for plate in plates]
        behind = [None if b is None else base[b[1] : b[3], b[0] : b[2]].copy() for b in plate_boxes]
        boxes = primitive_windows(model, primitives)
        if any(b is not None for b in boxes):
            grid, cover, premult = self._coarse(model, key, layers, primitives, boxes, light)
            r, c = grid.crop(cover > 0.0)
            if grid.ys.size:
                window = (slice(grid.y0, grid.y1), slice(grid.x0, grid.x1))
                both = grid.upsample(np.stack([cover[r, c], premult[r, c]], axis=-1))
                image[window] = image[window] * (1.0 - both[..., 0]) + both[..., 1]
        for box, under in zip(plate_boxes, behind, strict=True):
            if box is not None and under is not None:
                render_plate_window(
                    model,
                    self._rays[key],
                    image,
                    under,
                    layers.depth,
                    box,
                    primitives,
                    boxes,
                    light,
                    supersample=self.supersample,
                )
        image *= self._gain[key]
        return image
