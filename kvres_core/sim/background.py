"""The static part of a frame: terrain, hills, sky and the rover's own front (or a lab room).

A background is a function of per-pixel rays (origins and directions in the rover frame), so it
works with any camera model; the renderer computes it once per camera and site and caches it,
with the depth of the rover's parts and the ground's radiance in shadow (:class:`BackgroundLayers`).

Mars, as in the flight front-hazcam frames: the ground is the plane z = ``ground_z_m`` (+z
down, PIG's MER ground plane at 0.294 m), textured by a tileable height field (a 1/f² spectrum
plus scattered rocks) shaded by the sun, filtered by distance (a mip pyramid chosen per pixel by
the ray's footprint) so that the far field does not alias, hazed towards the horizon; beyond it
low hazy hills and a sky dimmer than the lit ground. The rover's dark front structure under the
deck fills the bottom third of the frame, with the front wheels in the lower corners
(:func:`mer_rover_parts`).

Lab: a tiled floor and a back wall with a few posters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.sim.scene import Box, Cylinder, Lighting, Primitive, composite

__all__ = ["BackgroundLayers", "Site", "background_layers", "mer_rover_parts", "render_background"]


_TEXTURE_SIZE = 1024
_TEXEL_M = 0.006
_LEVELS = 7
_PIXEL_RAD = 0.0022  # hazcam IFOV at the centre (MER_FACTS §2); sets the texture footprint


@dataclass(frozen=True)
class Site:
    """One place the rover stood: a terrain realisation and its light.

    Parameters
    ----------
    seed : int
        Seed of the terrain texture and horizon profile.
    style : str
        ``"mars"`` or ``"lab"``.
    ground_z_m : float
        Ground (or lab floor) plane, rover frame (+z down).
    lighting : Lighting
        Sun direction and light levels used to shade the terrain.
    rocks : float
        Rock density, about 0 (smooth sand) to 2 (rocky).
    """

    seed: int
    style: str = "mars"
    ground_z_m: float = 0.294
    lighting: Lighting = field(default_factory=Lighting)
    rocks: float = 1.0


def _spectral_noise(rng: np.random.Generator, n: int, beta: float) -> npt.NDArray[np.float32]:
    """Tileable Gaussian noise with power spectrum 1/f^beta, unit standard deviation."""
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    radius = np.hypot(f[:, None], f[None, :])
    radius[0, 0] = 1.0
    shaped = np.fft.ifft2(np.fft.fft2(white) / radius ** (beta / 2.0)).real
    shaped -= shaped.mean()
    return np.asarray(shaped / shaped.std(), dtype=np.float32)


def _wrap_blur(image: npt.NDArray[np.float32], sigma: float) -> npt.NDArray[np.float32]:
    """Gaussian blur of a tileable image, wrapping around its edges (by FFT)."""
    n = image.shape[0]
    f = np.fft.fftfreq(n)
    transfer = np.exp(-2.0 * (np.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    return np.asarray(np.fft.ifft2(np.fft.fft2(image) * transfer).real, dtype=np.float32)


def _rock_field(
    rng: np.random.Generator, n: int, density: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Heights (m) and albedo changes of scattered rocks and pebbles, tileable."""
    height = np.zeros((n, n), dtype=np.float32)
    albedo = np.zeros((n, n), dtype=np.float32)
    for count, sigma, amp in (
        (int(3000 * density), 1.0, 0.003),
        (int(400 * density), 2.5, 0.012),
        (int(40 * density), 6.0, 0.04),
    ):
        impulses = np.zeros((n, n), dtype=np.float32)
        signed = np.zeros((n, n), dtype=np.float32)
        iy = rng.integers(0, n, count)
        ix = rng.integers(0, n, count)
        impulses[iy, ix] = rng.uniform(0.6, 1.4, count).astype(np.float32)
        # each rock is darker (basalt) or brighter (dusty) than the soil around it
        signed[iy, ix] = impulses[iy, ix] * rng.choice([-0.09, -0.05, 0.06, 0.1], count)
        bumps = _wrap_blur(impulses, sigma)
        tone = _wrap_blur(signed, sigma) / np.maximum(bumps, 1e-9)
        peak = 1.0 / (2.0 * np.pi * sigma**2)
        # flat-topped, sharp-edged stones rather than Gaussian hills
        mask = np.clip((bumps / peak - 0.3) * 3.0, 0.0, 1.0)
        height += amp * np.sqrt(mask)
        albedo += mask * tone
    return height, albedo


@lru_cache(maxsize=4)  # a pure function of the site: two cameras share one texture
def _terrain_texture(site: Site) -> list[npt.NDArray[np.float32]]:
    """Mip pyramid of the sun-shaded terrain radiance (level 0 = _TEXEL_M per texel)."""
    rng = np.random.default_rng([site.seed, 101])
    n = _TEXTURE_SIZE
    rock_height, rock_albedo = _rock_field(rng, n, site.rocks)
    height = 0.01 * _spectral_noise(rng, n, 3.4) + rock_height
    albedo = 0.34 + 0.04 * _spectral_noise(rng, n, 2.2) + 0.018 * _spectral_noise(rng, n, 0.6)
    albedo += rock_albedo
    gy, gx = np.gradient(height, _TEXEL_M)
    # ground frame: x, y as in the rover frame, "up" is -z; normal = (-dh/dx, -dh/dy, -1)
    norm = np.sqrt(gx**2 + gy**2 + 1.0)
    sun = site.lighting.sun_vector()
    cos_sun = (-gx * sun[0] - gy * sun[1] - sun[2]) / norm
    radiance = albedo * (site.lighting.ambient + site.lighting.direct * np.clip(cos_sun, 0, None))
    levels = [np.asarray(radiance, dtype=np.float32)]
    for _ in range(_LEVELS - 1):
        down = cv2.pyrDown(levels[-1], borderType=cv2.BORDER_REFLECT)
        levels.append(np.asarray(down, dtype=np.float32))
    return levels


def _sample_pyramid(
    levels: list[npt.NDArray[np.float32]], x_m: FloatArray, y_m: FloatArray, level: FloatArray
) -> FloatArray:
    """Trilinear lookup: bilinear in each level, linear between levels (wrapping tiles)."""
    out = np.zeros(x_m.shape)
    lo = np.floor(level).astype(int)
    frac = level - lo
    for k, tex in enumerate(levels):
        weight = np.where(lo == k, 1.0 - frac, 0.0) + np.where(lo + 1 == k, frac, 0.0)
        sel = np.flatnonzero(weight > 0.0)
        if sel.size == 0:
            continue
        scale = _TEXEL_M * 2**k
        size = tex.shape[0]
        pad = (-sel.size) % 1024  # cv2.remap maps are limited to 32767 per side
        mx = np.mod(np.pad(x_m[sel], (0, pad)) / scale, size).astype(np.float32)
        my = np.mod(np.pad(y_m[sel], (0, pad)) / scale, size).astype(np.float32)
        vals = cv2.remap(
            tex,
            mx.reshape(-1, 1024),
            my.reshape(-1, 1024),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_WRAP,
        ).ravel()
        out[sel] += weight[sel] * vals[: sel.size]
    return out


def _horizon_profile(seed: int, azimuth: FloatArray) -> FloatArray:
    """Elevation (rad) of the distant hills against the sky, a smooth function of azimuth."""
    rng = np.random.default_rng([seed, 202])
    k = np.arange(1, 13)
    amp = rng.uniform(0.0, 1.0, k.size) / k**1.3
    phase = rng.uniform(0.0, 2.0 * np.pi, k.size)
    table_az = np.linspace(-np.pi, np.pi, 2049)
    prof = np.sum(amp[:, None] * np.cos(k[:, None] * table_az[None, :] + phase[:, None]), axis=0)
    return np.asarray(np.interp(azimuth, table_az, 0.025 + 0.02 * prof), dtype=np.float64)


def mer_rover_parts(rig_side: float = 0.6) -> list[Primitive]:
    """The front of a MER-sized rover as its front hazcams see it, rover frame.

    - the body's front and the equipment under the solar deck: a dark box whose upper front
      edge (x = 0.78 m, z = 0.02 m) the cameras look over some 56 degrees below the horizon,
      so that it fills the bottom third of the frame as in the flight images; it lies under
      the deck and gets no direct sunlight;
    - a cross tube near the bottom of the frame (the body's lower front edge);
    - the front wheels (radius 0.125 m, width 0.16 m, at x = 0.75 m, y = ±``rig_side``, on
      the 0.294 m ground plane) with cleats, and their rocker legs, in the lower corners.
    """
    parts: list[Primitive] = [
        Box(
            np.array([0.59, 0.0, 0.07]), np.array([0.19, 0.44, 0.05]), albedo=0.2, direct_scale=0.0
        ),
        Cylinder(
            np.array([0.5, -0.42, 0.0]),
            np.array([0.5, 0.42, 0.0]),
            0.02,
            albedo=0.45,
            direct_scale=0.5,
        ),
    ]
    for side in (-1.0, 1.0):
        y = side * rig_side
        hub = np.array([0.75, y, 0.294 - 0.125])
        axis = np.array([0.0, side * 0.08, 0.0])
        parts.append(
            Cylinder(
                hub - axis,
                hub + axis,
                0.125,
                albedo=0.3,
                stripes=14,
                cap_albedo=0.22,
                direct_scale=0.6,
            )
        )
        # the front rocker leg, from the hub up and back towards the body
        leg_top = np.array([0.45, side * (rig_side - 0.05), -0.02])
        inner = hub - side * np.array([0.0, 0.1, 0.0])
        parts.append(Cylinder(inner, leg_top, 0.022, albedo=0.3, direct_scale=0.5))
    return parts


# Sky and far-field levels relative to a white surface in full sun. In the flight hazcam frames
# the sky is dimmer than the lit ground (some 0.3 of it near the horizon, darker above) and
# the far hills are hazy, lower in contrast than the near field.
_SKY_HORIZON = 0.13
_SKY_ZENITH = 0.07
_HAZE = 0.2
_HILLS = 0.24


@dataclass(frozen=True)
class BackgroundLayers:
    """A camera's static view at a site, per pixel ray (all (M,)).

    ``radiance`` is the view; ``depth`` the distance to the rover's parts (inf elsewhere),
    so that the arm can pass behind them; ``shadowed`` the radiance the ground would have in
    the arm's shadow (equal to ``radiance`` where there is no ground).
    """

    radiance: npt.NDArray[np.floating[Any]]
    depth: npt.NDArray[np.floating[Any]]
    shadowed: npt.NDArray[np.floating[Any]]


def _mars(site: Site, origins: FloatArray, directions: FloatArray) -> tuple[FloatArray, FloatArray]:
    dz = directions[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dz > 1e-6, (site.ground_z_m - origins[:, 2]) / dz, np.inf)
    horizontal = np.hypot(directions[:, 0], directions[:, 1])
    elevation = np.arctan2(-dz, horizontal)
    azimuth = np.arctan2(directions[:, 1], directions[:, 0])
    hills = _horizon_profile(site.seed, azimuth)
    rise = np.clip(elevation / 0.6, 0.0, 1.0)
    out = _SKY_HORIZON + (_SKY_ZENITH - _SKY_HORIZON) * rise
    shadowed = out.copy()
    near = np.isfinite(t) & (t < 400.0)
    if np.any(near):
        levels = _terrain_texture(site)
        tn = t[near]
        pts = origins[near] + tn[:, None] * directions[near]
        footprint = _PIXEL_RAD * tn / np.maximum(dz[near], 0.02)
        level = np.clip(np.log2(np.maximum(footprint / _TEXEL_M, 1e-9)), 0.0, _LEVELS - 1.0001)
        ground = _sample_pyramid(levels, pts[:, 0], pts[:, 1], level)
        fog = np.exp(-tn / 60.0)
        out[near] = ground * fog + _HAZE * (1.0 - fog)
        # in a shadow only the sky light is left (flat-ground ratio of ambient to total)
        light = site.lighting
        lit = light.ambient + light.direct * max(0.0, -float(light.sun_vector()[2]))
        shadowed[near] = ground * (light.ambient / lit) * fog + _HAZE * (1.0 - fog)
    distant = (~near) & (elevation < hills)
    wave = np.sin(azimuth[distant] * 37.0 + elevation[distant] * 90.0)
    out[distant] = _HILLS + 0.025 * wave - 0.4 * (elevation[distant] - 0.02)
    shadowed[distant] = out[distant]
    return out, shadowed


def _lab(site: Site, origins: FloatArray, directions: FloatArray) -> FloatArray:
    dz = directions[:, 2]
    out = np.full(len(directions), 0.35)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dz > 1e-6, (site.ground_z_m - origins[:, 2]) / dz, np.inf)
        wall_x = 2.5
        t_wall = np.where(
            directions[:, 0] > 1e-6, (wall_x - origins[:, 0]) / directions[:, 0], np.inf
        )
    floor = t_floor < t_wall
    p = origins + np.where(floor, t_floor, t_wall)[:, None] * directions
    tiles = (np.floor(p[:, 0] / 0.3) + np.floor(p[:, 1] / 0.3)) % 2
    out = np.where(floor, 0.30 + 0.08 * tiles, out)
    rng = np.random.default_rng([site.seed, 303])
    for _ in range(5):
        cy, cz = rng.uniform(-1.5, 1.5), rng.uniform(-1.2, 0.0)
        w, h = rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.5)
        inside = (~floor) & (np.abs(p[:, 1] - cy) < w) & (np.abs(p[:, 2] - cz) < h)
        out = np.where(inside, rng.uniform(0.2, 0.7), out)
    return out


def background_layers(
    site: Site,
    origins: FloatArray,
    directions: FloatArray,
    *,
    rover_parts: list[Primitive] | None = None,
) -> BackgroundLayers:
    """Radiance, depth of the rover's parts and shadowed ground along each ray.

    Parameters
    ----------
    site : Site
    origins, directions : (M, 3) ndarray
        Rays in the rover frame (directions need not be exactly unit).
    rover_parts : list of Primitive, optional
        Parts of the rover in front of the terrain (see :func:`mer_rover_parts`).

    Returns
    -------
    BackgroundLayers
        Radiance in units where 1 = a white Lambertian surface in full sun.
    """
    if site.style not in ("mars", "lab"):
        raise ValueError(f"site.style must be 'mars' or 'lab', got {site.style!r}")
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    if site.style == "mars":
        out, shadowed = _mars(site, origins, d)
    else:
        out = _lab(site, origins, d)
        shadowed = out.copy()
    depth = np.full(len(d), np.inf)
    if rover_parts:
        radiance, hit, _, t = composite(rover_parts, origins, d, site.lighting, unit=True)
        out = np.where(hit, radiance, out)
        shadowed = np.where(hit, radiance, shadowed)
        depth = np.where(hit, t, depth)
    return BackgroundLayers(out, depth, shadowed)


def render_background(
    site: Site,
    origins: FloatArray,
    directions: FloatArray,
    *,
    rover_parts: list[Primitive] | None = None,
) -> FloatArray:
    """Radiance (M,) of the static scene along each ray (see :func:`background_layers`)."""
    layers = background_layers(site, origins, directions, rover_parts=rover_parts)
    return np.asarray(layers.radiance, dtype=np.float64)
