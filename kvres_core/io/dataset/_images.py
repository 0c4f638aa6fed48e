"""Image I/O for datasets: 8- and 16-bit grayscale PNG through OpenCV."""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import cast

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core.errors import DatasetError

__all__ = ["decode_image", "png_size", "read_image", "write_image"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: str | PathLike[str]) -> tuple[int, int]:
    """(samples, lines) of a PNG, read from its IHDR chunk only (the first 24 bytes).

    Raises
    ------
    DatasetError
        When the file cannot be read or does not start like a PNG.
    """
    p = Path(path)
    try:
        with p.open("rb") as f:
            head = f.read(24)
    except OSError as exc:
        raise DatasetError(f"{p}: cannot be read: {exc.strerror}") from exc
    # PNG: 8-byte signature, then the IHDR chunk: length (4), b"IHDR", width (4), height (4).
    if len(head) < 24 or not head.startswith(_PNG_SIGNATURE) or head[12:16] != b"IHDR":
        raise DatasetError(f"{p}: not a PNG (no IHDR header), expected a PNG image")
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def read_image(
    path: str | PathLike[str], *, max_pixels: int | None = None
) -> npt.NDArray[np.uint8] | npt.NDArray[np.uint16]:
    """Read an 8- or 16-bit grayscale PNG as a (lines, samples) array.

    With ``max_pixels``, a PNG with more pixels is refused from its header, before decoding.

    Raises
    ------
    DatasetError
        When the file is missing, unreadable, too large, or not single-channel 8/16-bit.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: image not found, expected an 8- or 16-bit grayscale PNG")
    if max_pixels is not None and p.suffix.lower() == ".png":
        width, height = png_size(p)
        if width * height > max_pixels:
            raise DatasetError(
                f"{p}: image is {width} x {height} pixels, over the limit of {max_pixels}"
            )
    return decode_image(p.read_bytes(), name=str(p))


def decode_image(data: bytes, *, name: str) -> npt.NDArray[np.uint8] | npt.NDArray[np.uint16]:
    """Decode the bytes of an 8- or 16-bit grayscale PNG; ``name`` is used in errors."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(
            f"{name}: cannot decode the image, expected an 8- or 16-bit grayscale PNG"
        )
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise DatasetError(
            f"{name}: image has shape {image.shape} and type {image.dtype}, "
            "expected an 8- or 16-bit grayscale image"
        )
    return cast("npt.NDArray[np.uint8] | npt.NDArray[np.uint16]", image)


def write_image(path: str | PathLike[str], array: npt.ArrayLike, *, compression: int = 6) -> Path:
    """Write a (lines, samples) uint8 or uint16 array as a PNG; returns the path.

    Parent folders are created. The bytes depend only on the pixels (fixed compression level,
    no timestamp). ``compression`` is the zlib level 0-9 (1 is about five times faster than
    6 on noisy images, for a few percent more bytes).
    """
    image = np.asarray(array)
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ValueError(
            f"array must be a 2-D uint8 or uint16 image, got shape {image.shape} "
            f"and type {image.dtype}"
        )
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"path must end in .png, got {str(p)!r}")
    p.parent.mkdir(parents=True, exist_ok=True)
    ok, encoded = cv2.imencode(
        ".png", np.ascontiguousarray(image), [cv2.IMWRITE_PNG_COMPRESSION, int(compression)]
    )
    if not ok:
        raise DatasetError(f"{p}: cannot encode the image as PNG")
    p.write_bytes(encoded.tobytes())
    return p
