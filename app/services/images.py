"""Images for the browser: a pose's camera image stretched to 8 bits, score maps as heat maps.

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

from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core.dataset import read_image as read_png
from kvres_core.pds import read_image as read_pds
from kvres_core.pds4 import read_pds4_image

__all__ = ["display_png", "heatmap_png", "read_camera_image", "stretch_to_8bit"]

_NAN_BGR = (48, 48, 48)


def read_camera_image(path: str | Path) -> npt.NDArray[Any]:
    """A pose image as a (lines, samples) array: a PNG, a PDS3 product (.IMG / .LBL), or the
    image of a PDS4 label (.xml)."""
    text = str(path)
    if text.lower().endswith(".xml"):
        return np.asarray(read_pds4_image(text))
    if text.lower().endswith((".img", ".lbl")):
        return np.asarray(read_pds(text))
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


@lru_cache(maxsize=64)
def _display_png_cached(path: str, mtime_ns: int, low_pct: float, high_pct: float) -> bytes:
    return _encode(stretch_to_8bit(read_camera_image(path), low_pct=low_pct, high_pct=high_pct))


def display_png(path: str | Path, *, low_pct: float = 0.5, high_pct: float = 99.5) -> bytes:
    """The 8-bit PNG of the image at ``path`` (cached by path and modification time).

    Raises :class:`kvres_core.errors.DatasetError` (or LabelError) when it cannot be read.
    """
    p = Path(path)
    mtime = p.stat().st_mtime_ns if p.is_file() else 0
    return _display_png_cached(str(p), mtime, float(low_pct), float(high_pct))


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
