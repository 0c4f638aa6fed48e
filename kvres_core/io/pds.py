"""PDS3 products: labels (attached or detached) and their images.

A label is read with pvl. For an attached label (a ``.IMG`` with the label at its start) only
the label's records are parsed, not the image bytes.

>>> label = load_label("PDS_VERSION_ID = PDS3\\nPLANET_DAY_NUMBER = 12\\nEND\\n")
>>> int(label["PLANET_DAY_NUMBER"])
12
"""

from __future__ import annotations

import functools
import re
from os import PathLike
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt
import pvl

from kvres_core.errors import LabelError

__all__ = ["LabelSource", "label_text", "load_label", "read_image"]

LabelSource: TypeAlias = "str | PathLike[str] | pvl.PVLModule"

_END = re.compile(rb"^\s*END\s*$", re.MULTILINE)
_MAX_LABEL_BYTES = 1 << 20


def _looks_like_text(value: str) -> bool:
    return "\n" in value or "=" in value


def label_text(source: str | PathLike[str]) -> tuple[str, str]:
    """Return ``(text, where)``: the label text and a name for messages.

    ``source`` is a path to a label or attached-label product, or the label text itself.
    """
    if isinstance(source, str) and _looks_like_text(source):
        return source, "<label text>"
    path = Path(source)
    try:
        with path.open("rb") as handle:
            head = handle.read(_MAX_LABEL_BYTES)
    except OSError as exc:
        raise LabelError(f"{path}: cannot read the label: {exc.strerror}") from exc
    match = _END.search(head)
    if match is None:
        raise LabelError(f"{path}: no END line within the first {_MAX_LABEL_BYTES} bytes")
    return head[: match.end()].decode("latin-1"), str(path)


@functools.lru_cache(maxsize=128)
def _parse(text: str) -> pvl.PVLModule:
    # pvl spends most of a MER label's 0.7 s trying date formats; labels are read many times.
    return pvl.loads(text)


def load_label(source: LabelSource) -> pvl.PVLModule:
    """Parse a PDS3 label given as a path, as text, or already parsed.

    Parsed labels are cached by their text: treat the result as read-only.
    """
    if isinstance(source, pvl.PVLModule):
        return source
    text, where = label_text(source)
    try:
        return _parse(text)
    except Exception as exc:  # pvl raises several types; name the file for all of them
        raise LabelError(f"{where}: not a PDS3 label pvl can parse: {exc}") from exc


def _get(label: pvl.PVLModule, key: str, where: str) -> Any:
    if key not in label:
        raise LabelError(f"{where}: {key} is missing from the label")
    return label[key]


def read_image(path: str | PathLike[str]) -> npt.NDArray[np.uint16] | npt.NDArray[np.uint8]:
    """Read the IMAGE object of a PDS3 product with an attached label.

    Supports single-band ``MSB_INTEGER`` / ``LSB_INTEGER`` / ``UNSIGNED_INTEGER`` samples of 8
    or 16 bits, located by the ``^IMAGE`` pointer in records of ``RECORD_BYTES`` (1-based) or
    in bytes (``<BYTES>``). Returns a (lines, samples) array; the ``SAMPLE_BIT_MASK`` is applied.
    """
    where = str(path)
    label = load_label(path)
    image = _get(label, "IMAGE", where)
    pointer = _get(label, "^IMAGE", where)
    record_bytes = int(_get(label, "RECORD_BYTES", where))
    if isinstance(pointer, int):
        offset = (pointer - 1) * record_bytes
    elif hasattr(pointer, "units") and str(pointer.units).upper() == "BYTES":
        offset = int(pointer.value) - 1
    else:
        raise LabelError(f"{where}: ^IMAGE = {pointer!r}, expected a record number in this file")
    lines, samples = int(image["LINES"]), int(image["LINE_SAMPLES"])
    bands = int(image.get("BANDS", 1))
    bits = int(image["SAMPLE_BITS"])
    sample_type = str(image["SAMPLE_TYPE"]).upper()
    if bands != 1:
        raise LabelError(f"{where}: IMAGE has {bands} bands, expected 1")
    if bits not in (8, 16):
        raise LabelError(f"{where}: SAMPLE_BITS = {bits}, expected 8 or 16")
    dtype: np.dtype[Any]
    if bits == 8:
        dtype = np.dtype(np.uint8)
    elif sample_type.startswith("LSB") or sample_type.startswith("PC_"):
        dtype = np.dtype("<u2")
    else:
        dtype = np.dtype(">u2")
    count = lines * samples
    with Path(path).open("rb") as handle:
        handle.seek(offset)
        raw = handle.read(count * dtype.itemsize)
    if len(raw) != count * dtype.itemsize:
        raise LabelError(
            f"{where}: IMAGE at byte {offset} needs {count * dtype.itemsize} bytes, "
            f"the file has {len(raw)} there (truncated product or detached label)"
        )
    pixels = np.frombuffer(raw, dtype=dtype).reshape(lines, samples)
    if bits == 8:
        return pixels.copy()
    out = pixels.astype(np.uint16)
    mask = image.get("SAMPLE_BIT_MASK")
    if isinstance(mask, int) and mask > 0:
        out &= np.uint16(mask)
    return out
