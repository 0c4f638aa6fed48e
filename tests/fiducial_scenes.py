"""Drawn test scenes for the detector: ring plates rendered through a camera model.

Not a simulator (that is ``kvres_core.sim``): just enough to test detection. A plate is drawn
anti-aliased by supersampling: sub-pixel rays from ``camera.unproject`` are intersected with the
plate's plane and shaded by their distance from the centre, ring by ring with the polarity
convention of ``spec/dataset-v1.md`` (polarity +1: the disc inside is brighter than just
outside). Only a patch around the plate is drawn; the rest of the image is flat. Everything
random takes a ``numpy.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from kvres_core.camera import CAHV
from kvres_core.detection.fiducials import Fiducial, plane_basis
from kvres_core.transforms import apply_transform, make_transform, matrix_from_rotvec

HS_PX = 455.0  # MER front hazcam focal length in pixels at full resolution (MER_FACTS.md)


def hazcam(
    *,
    c: Sequence[float] = (0.0, 0.0, 0.0),
    pitch_deg: float = 45.0,
    yaw_deg: float = 0.0,
    size: int = 1024,
    focal_px: float = HS_PX,
) -> CAHV:
    """A hazcam-like CAHV model: looking forward (+x) and down (+z) by ``pitch_deg``."""
    p, y = np.radians(pitch_deg), np.radians(yaw_deg)
    axis = np.array([np.cos(p) * np.cos(y), np.cos(p) * np.sin(y), np.sin(p)])
    right = np.array([-np.sin(y), np.cos(y), 0.0])
    down = np.cross(axis, right)
    centre = (size - 1) / 2.0
    h = focal_px * right + centre * axis
    v = focal_px * down + centre * axis
    return CAHV(np.asarray(c, float), axis, h, v, xdim=size, ydim=size)


def half_model(camera: CAHV) -> CAHV:
    """The model of 2x2-averaged images: full-resolution x maps to (x - 0.5) / 2."""
    h = (camera.h - 0.5 * camera.a) / 2.0
    v = (camera.v - 0.5 * camera.a) / 2.0
    return CAHV(camera.c, camera.a, h, v, xdim=camera.xdim // 2, ydim=camera.ydim // 2)


def downsample(image: np.ndarray) -> np.ndarray:
    """2x2 average of a float image (the spec's half resolution)."""
    h, w = image.shape[0] // 2 * 2, image.shape[1] // 2 * 2
    x = image[:h, :w].astype(np.float64)
    return 0.25 * (x[0::2, 0::2] + x[1::2, 0::2] + x[0::2, 1::2] + x[1::2, 1::2])


def plate_pose(
    camera: CAHV,
    *,
    uv: Sequence[float],
    distance_m: float,
    view_angle_deg: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """T_rover_from_tool for a plate (face = tool +z) whose centre images at ``uv``.

    The face normal is turned ``view_angle_deg`` away from the camera about a random axis,
    and the plate is spun about its normal at random.
    """
    origin, direction = camera.unproject(np.asarray(uv, float))
    centre = origin + distance_m * direction
    to_camera = -direction / np.linalg.norm(direction)
    helper = np.cross(to_camera, rng.normal(size=3))
    helper /= np.linalg.norm(helper)
    normal = matrix_from_rotvec(np.radians(view_angle_deg) * helper) @ to_camera
    # A rotation taking tool z to the normal, then a random spin about it.
    x = np.cross(rng.normal(size=3), normal)
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(normal, x), normal], axis=1)
    return make_transform(rotation, centre)


def perturb_pose(
    T: np.ndarray, rng: np.random.Generator, *, translation_m: float, rotation_rad: float
) -> np.ndarray:
    """T with a random translation of the given size and rotation about its own origin."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    step = rng.normal(size=3)
    step *= translation_m / np.linalg.norm(step)
    out = T.copy()
    out[:3, :3] = matrix_from_rotvec(rotation_rad * axis) @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + step
    return out


@dataclass(frozen=True)
class Shading:
    """Image levels in DN (12-bit camera)."""

    plate_dn: float = 2200.0  # the plate face outside its rings
    ring_step_dn: float = 1400.0  # the change across each ring
    background_dn: float = 1300.0
    texture_dn: float = 250.0  # amplitude of the background's smooth texture
    plate_radius_factor: float = 1.5  # plate face radius over the outermost ring's


def true_centre_uv(camera: CAHV, fiducial: Fiducial, T: np.ndarray) -> np.ndarray:
    uv, _ = camera.project(apply_transform(T, fiducial.xyz_m))
    return np.asarray(uv)


def render(
    camera: CAHV,
    fiducials: Sequence[Fiducial],
    T: np.ndarray,
    *,
    rng: np.random.Generator,
    shading: Shading = Shading(),
    supersample: int = 4,
    blur_sigma_px: float = 0.5,
    margin_px: int = 30,
    occluded: Sequence[bool] | None = None,
) -> np.ndarray:
    """A float64 image (ydim, xdim) of the plates, noise-free; occluded plates are not drawn.

    The background is a smooth random texture (sum of sinusoids) in a patch around the
    plates, flat elsewhere.
    """
    image = np.full((camera.ydim, camera.xdim), shading.background_dn)
    boxes = []
    t = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    for fid in fiducials:
        radius = max(r.radius_m for r in fid.rings) * shading.plate_radius_factor
        u, v = plane_basis(fid.normal)
        rim = fid.xyz_m + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        uv, _ = camera.project(apply_transform(T, np.vstack([rim, fid.xyz_m])))
        boxes.append(uv)
    uv_all = np.vstack(boxes)
    x0 = int(max(0, np.floor(uv_all[:, 0].min()) - margin_px))
    y0 = int(max(0, np.floor(uv_all[:, 1].min()) - margin_px))
    x1 = int(min(camera.xdim, np.ceil(uv_all[:, 0].max()) + margin_px + 1))
    y1 = int(min(camera.ydim, np.ceil(uv_all[:, 1].max()) + margin_px + 1))

    s = supersample
    sub = (np.arange(s) + 0.5) / s - 0.5
    ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float64)
    sx = (xs[:, :, None, None] + sub[None, None, None, :]).repeat(s, axis=2)
    sy = (ys[:, :, None, None] + sub[None, None, :, None]).repeat(s, axis=3)
    uv = np.stack([sx, sy], axis=-1).reshape(-1, 2)

    k = rng.uniform(0.02, 0.15, size=(4, 2)) * rng.choice([-1, 1], size=(4, 2))
    phase = rng.uniform(0, 2 * np.pi, size=4)
    values = shading.background_dn + shading.texture_dn * np.mean(np.sin(uv @ k.T + phase), axis=-1)
    origin, direction = camera.unproject(uv)
    for index, fid in enumerate(fiducials):
        if occluded is not None and occluded[index]:
            continue
        centre = apply_transform(T, fid.xyz_m)
        normal = T[:3, :3] @ fid.unit_normal
        denom = direction @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((centre - origin) @ normal) / denom
        hit = origin + t[:, None] * direction
        r = np.linalg.norm(hit - centre, axis=-1)
        facing = (denom < 0) & (t > 0)
        outer = max(ring.radius_m for ring in fid.rings)
        on_plate = facing & (r < outer * shading.plate_radius_factor)
        level = np.full(r.shape, shading.plate_dn)
        for ring in fid.rings:
            level += ring.polarity * shading.ring_step_dn * (r < ring.radius_m)
        values = np.where(on_plate, level, values)
    patch = values.reshape(y1 - y0, x1 - x0, s, s).mean(axis=(2, 3))
    if blur_sigma_px > 0:
        patch = ndimage.gaussian_filter(patch, blur_sigma_px, mode="nearest")
    image[y0:y1, x0:x1] = patch
    return image


def add_noise(
    image: np.ndarray,
    rng: np.random.Generator,
    *,
    read_noise_dn: float = 4.0,
    gain_e_per_dn: float = 8.0,
    bits: int = 12,
    dtype: type = np.uint16,
) -> np.ndarray:
    """Shot and read noise, quantised to integers and clipped to ``bits``.

    For speed only the drawn patch (the box of pixels differing from the top-left one) gets
    noise; the flat rest is quantised alone.
    """
    top = 2**bits - 1
    out = np.full(image.shape, np.clip(np.round(image[0, 0]), 0, top), dtype=dtype)
    rows = np.flatnonzero(np.any(image != image[0, 0], axis=1))
    cols = np.flatnonzero(np.any(image != image[0, 0], axis=0))
    if rows.size:
        box = np.s_[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
        patch = np.clip(image[box], 0, None)
        electrons = rng.poisson(patch * gain_e_per_dn) / gain_e_per_dn
        noisy = electrons + rng.normal(0.0, read_noise_dn, size=patch.shape)
        out[box] = np.clip(np.round(noisy), 0, top).astype(dtype)
    return out
