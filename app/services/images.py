"""Images for the browser: a pose's camera image stretched to 8 bits, score maps as heat maps.

Serving is bounded in memory: a PNG over ``max_pixels`` is refused from its header (never
decoded), at most :data:`DECODE_SLOTS` images are decoded at once, an image wider or taller
than ``max_side_px`` is shrunk (area average) before it is stretched, and each preview is kept
as a file in a cache folder, so an image is decoded once, not once per request.

Camera images are 8- or 16-bit; a 16-bit hazcam frame uses a few hundred of its 65536 levels,
so it is stretched linearly between two percentiles of its own histogram (0.5 % and 99.5 % by
default) to 0-255 before it is sent as a PNG. Score maps (KVRes Fig. 3 c, d) are coloured with
the viridis colour map between their own finite minimum and maximum; cells where the template
would leave the image (NaN) are dark grey.

>>> import numpy as np
>>> stretch_to_8bit(np.array([[100, 200], [300, 400]], dtype=np.uint16), low_pct=0, high_pct=100)
array([[  0,  85],
       [170, 255]], dtype=uint8)
"""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core.io.dataset import png_size
from kvres_core.io.dataset import read_image as read_png
from kvres_core.io.pds import load_label
from kvres_core.io.pds import read_image as read_pds
from kvres_core.io.pds4 import read_pds4_image

__all__ = [
    "DECODE_SLOTS",
    "ImageTooLargeError",
    "crop_png",
    "display_png",
    "heatmap_png",
    "read_camera_image",
    "stretch_to_8bit",
]

#: Camera images decoded at once by the web server.
DECODE_SLOTS = 2
_decode_slots = threading.BoundedSemaphore(DECODE_SLOTS)


class ImageTooLargeError(ValueError):
    """The image has more pixels than allowed; ``pixels`` and ``limit`` say how many."""

    def __init__(self, pixels: int, limit: int) -> None:
        super().__init__(f"{pixels} pixels, over the limit of {limit}")
        self.pixels = pixels
        self.limit = limit


_NAN_BGR = (48, 48, 48)


def read_camera_image(path: str | Path, *, max_pixels: int | None = None) -> npt.NDArray[Any]:
    """A pose image as a (lines, samples) array: a PNG, a PDS3 product (.IMG / .LBL), or the
    image of a PDS4 label (.xml).

    With ``max_pixels``, a PNG or PDS3 image with more pixels raises
    :class:`ImageTooLargeError` from its header (a PNG's IHDR, a PDS label's LINES x
    LINE_SAMPLES), before anything is decoded.
    """
    text = str(path)
    if text.lower().endswith(".xml"):
        return np.asarray(read_pds4_image(text))
    if text.lower().endswith((".img", ".lbl")):
        if max_pixels is not None:
            image = load_label(text).get("IMAGE") or {}
            pixels = int(image.get("LINES", 0)) * int(image.get("LINE_SAMPLES", 0))
            if pixels > max_pixels:
                raise ImageTooLargeError(pixels, max_pixels)
        return np.asarray(read_pds(text))
    if max_pixels is not None and text.lower().endswith(".png") and Path(text).is_file():
        width, height = png_size(text)
        if width * height > max_pixels:
            raise ImageTooLargeError(width * height, max_pixels)
    return np.asarray(read_png(text))


def stretch_to_8bit(
    image: npt.ArrayLike, *, low_pct: float = 0.5, high_pct: float = 99.5
) -> npt.NDArray[np.uint8]:
    """Linear stretch of ``image`` between its ``low_pct`` and ``high_pct`` percentiles."""
    if not 0.0 <= low_pct < high_pct <= 100.0:
        raise ValueError(
            f"low_pct and high_pct must satisfy 0 <= low < high <= 100, got {low_pct}, {high_pct}"
        )
    values = np.asarray(image, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"image must have shape (lines, samples), got {values.shape}")
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return np.zeros(values.shape, dtype=np.uint8)
    low, high = np.percentile(finite, [low_pct, high_pct])
    if high <= low:
        high = low + 1.0
    scaled = (np.nan_to_num(values, nan=low) - low) * (255.0 / (high - low))
    out: npt.NDArray[np.uint8] = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
    return out


def _encode(image: npt.NDArray[np.uint8]) -> bytes:
    ok, buffer = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:  # pragma: no cover - cv2 encodes any uint8 array
        raise RuntimeError("PNG encoding failed")
    return bytes(buffer.tobytes())


def _cached(cache_dir: Path, key: str, make: Any) -> bytes:
    """The bytes cached under ``key`` in ``cache_dir``, made (and kept) on a miss."""
    path = cache_dir / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.png"
    if path.is_file():
        return path.read_bytes()
    content: bytes = make()
    cache_dir.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.part")
    partial.write_bytes(content)
    partial.replace(path)  # atomic: a reader never sees half a file
    return content


def _decoded(path: Path, max_pixels: int) -> npt.NDArray[Any]:
    with _decode_slots:
        return read_camera_image(path, max_pixels=max_pixels)


def display_png(
    path: str | Path,
    *,
    cache_dir: Path,
    max_pixels: int,
    max_side_px: int = 2048,
    low_pct: float = 0.5,
    high_pct: float = 99.5,
) -> bytes:
    """The 8-bit PNG of the image at ``path``, at most ``max_side_px`` on a side (cached).

    Raises :class:`ImageTooLargeError` over ``max_pixels``, and
    :class:`kvres_core.errors.DatasetError` (or LabelError) when it cannot be read.
    """
    p = Path(path)
    mtime = p.stat().st_mtime_ns if p.is_file() else 0
    key = f"display|{p}|{mtime}|{max_side_px}|{low_pct}|{high_pct}"

    def make() -> bytes:
        image = _decoded(p, max_pixels)
        scale = max_side_px / max(image.shape)
        if scale < 1.0:
            size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        return _encode(stretch_to_8bit(image, low_pct=low_pct, high_pct=high_pct))

    return _cached(cache_dir, key, make)


def crop_png(
    path: str | Path,
    *,
    cache_dir: Path,
    max_pixels: int,
    sample: float,
    line: float,
    half_px: int = 64,
) -> bytes:
    """A full-resolution crop of ``2 * half_px + 1`` pixels around (sample, line), stretched
    on its own pixels, as a PNG (cached). The crop is cut at the image's edges."""
    p = Path(path)
    mtime = p.stat().st_mtime_ns if p.is_file() else 0
    col, row = round(sample), round(line)
    key = f"crop|{p}|{mtime}|{col}|{row}|{half_px}"

    def make() -> bytes:
        image = _decoded(p, max_pixels)
        rows = slice(max(0, row - half_px), max(0, min(image.shape[0], row + half_px + 1)))
        cols = slice(max(0, col - half_px), max(0, min(image.shape[1], col + half_px + 1)))
        window = image[rows, cols]
        if window.size == 0:
            window = np.zeros((1, 1), dtype=image.dtype)
        return _encode(stretch_to_8bit(window))

    return _cached(cache_dir, key, make)


def heatmap_png(values: npt.ArrayLike) -> bytes:
    """A viridis PNG of a (rows, columns) score map, one pixel per cell, NaN dark grey."""
    scores = np.asarray(values, dtype=np.float64)
    if scores.ndim != 2 or scores.size == 0:
        raise ValueError(f"values must have shape (rows, columns), got {scores.shape}")
    finite = np.isfinite(scores)
    grey: npt.NDArray[np.uint8] = np.zeros(scores.shape, dtype=np.uint8)
    if finite.any():
        low, high = float(scores[finite].min()), float(scores[finite].max())
        span = high - low if high > low else 1.0
        scaled = np.clip(np.rint((np.where(finite, scores, low) - low) * 255.0 / span), 0, 255)
        grey = scaled.astype(np.uint8)
    colour = np.asarray(cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS), dtype=np.uint8)
    colour[~finite] = _NAN_BGR
    return _encode(colour)
