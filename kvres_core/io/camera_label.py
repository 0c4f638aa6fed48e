"""A camera model from a PDS3 label's GEOMETRIC_CAMERA_MODEL group.

:func:`from_pds_label` takes the model from the group (MODEL_COMPONENT_1..9 = C, A, H, V, O,
R, E, T, P) and the image size from the label's IMAGE object.
"""

from __future__ import annotations

import contextlib
import re
from os import PathLike
from typing import Any

import numpy as np
import pvl

from kvres_core.camera import CAHV, CAHVOR, CAHVORE
from kvres_core.camera._base import FloatArray
from kvres_core.camera.cahvore import MTYPES
from kvres_core.errors import CameraModelError, KVResError
from kvres_core.io.pds import LabelSource, label_text, load_label

__all__ = ["from_pds_label"]

_GROUP = "GEOMETRIC_CAMERA_MODEL"
_COMPONENTS = {"CAHV": 4, "CAHVOR": 6, "CAHVORE": 9}


def _plain(value: Any) -> Any:
    return value.value if hasattr(value, "value") and hasattr(value, "units") else value


def _label_vector(group: Any, index: int, where: str) -> FloatArray:
    key = f"MODEL_COMPONENT_{index}"
    if key not in group:
        raise CameraModelError(f"{where}: {_GROUP} has no {key}, expected a 3-vector")
    value = group[key]
    try:
        vector = np.array([float(_plain(x)) for x in value], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CameraModelError(f"{where}: {_GROUP} {key} is {value!r}, expected 3 numbers") from exc
    if vector.shape != (3,):
        raise CameraModelError(f"{where}: {_GROUP} {key} is {value!r}, expected 3 numbers")
    return vector


def _label_number(group: Any, index: int, where: str) -> float:
    key = f"MODEL_COMPONENT_{index}"
    if key not in group:
        raise CameraModelError(f"{where}: {_GROUP} has no {key}, expected a number")
    value = group[key]
    try:
        return float(_plain(value))
    except (TypeError, ValueError) as exc:
        raise CameraModelError(f"{where}: {_GROUP} {key} is {value!r}, expected a number") from exc


def _image_size(label: Any) -> tuple[int, int]:
    image = label.get("IMAGE")
    if image is None or not hasattr(image, "get"):
        return -1, -1
    try:
        return int(image.get("LINE_SAMPLES", -1)), int(image.get("LINES", -1))
    except (TypeError, ValueError):
        return -1, -1


_BLOCKS = (
    re.compile(
        r"^[ \t]*GROUP[ \t]*=[ \t]*GEOMETRIC_CAMERA_MODEL[ \t]*\r?$.*?"
        r"^[ \t]*END_GROUP[ \t]*=[ \t]*GEOMETRIC_CAMERA_MODEL[ \t]*\r?$",
        re.MULTILINE | re.DOTALL,
    ),
    re.compile(
        r"^[ \t]*OBJECT[ \t]*=[ \t]*IMAGE[ \t]*\r?$.*?"
        r"^[ \t]*END_OBJECT[ \t]*=[ \t]*IMAGE[ \t]*\r?$",
        re.MULTILINE | re.DOTALL,
    ),
)


def _camera_part(label: LabelSource) -> Any:
    """The label, or for a path or text just its camera-model group and IMAGE object.

    pvl takes most of a second on a whole MER label; the two blocks parse in milliseconds.
    When they cannot be cut out cleanly, the whole label is parsed instead.
    """
    try:
        if isinstance(label, str | PathLike):
            text, _ = label_text(label)
            blocks = [m.group() for pattern in _BLOCKS if (m := pattern.search(text))]
            if blocks:
                # any pvl error: fall back to the full parse, which reports it properly
                with contextlib.suppress(Exception):
                    return pvl.loads("\n".join([*blocks, "END", ""]))
        return load_label(label)
    except KVResError as exc:
        raise CameraModelError(str(exc)) from exc


def from_pds_label(label: LabelSource) -> CAHV | CAHVOR | CAHVORE:
    """The camera model of a PDS3 product's GEOMETRIC_CAMERA_MODEL group.

    Parameters
    ----------
    label : path-like, str or pvl module
        A detached label, a product with an attached label, the label text, or a label
        already parsed by :func:`kvres_core.io.pds.load_label`.

    Returns
    -------
    CAHV, CAHVOR or CAHVORE
        By MODEL_TYPE, with MODEL_COMPONENT_1..9 = C, A, H, V, O, R, E, T (the type, written
        like ``3.0``) and P; xdim, ydim from the IMAGE object's LINE_SAMPLES and LINES when
        present (else -1).

    Raises
    ------
    CameraModelError
        The label has no GEOMETRIC_CAMERA_MODEL group, an unknown MODEL_TYPE, or a missing
        or malformed component; the message names the file.
    """
    if isinstance(label, str) and ("\n" in label or "=" in label):
        where = "<label text>"
    elif isinstance(label, str | PathLike):
        where = str(label)
    else:
        where = "<parsed label>"
    module = _camera_part(label)
    group = module.get(_GROUP)
    if group is None:
        raise CameraModelError(f"{where}: no {_GROUP} group in the label, expected a camera model")
    mtype_name = str(group.get("MODEL_TYPE", "")).upper()
    if mtype_name not in _COMPONENTS:
        raise CameraModelError(
            f"{where}: {_GROUP} MODEL_TYPE is {group.get('MODEL_TYPE')!r}, "
            "expected CAHV, CAHVOR or CAHVORE"
        )
    c, a, h, v = (_label_vector(group, i, where) for i in (1, 2, 3, 4))
    xdim, ydim = _image_size(module)
    try:
        if mtype_name == "CAHV":
            return CAHV(c, a, h, v, xdim=xdim, ydim=ydim)
        o, r = _label_vector(group, 5, where), _label_vector(group, 6, where)
        if mtype_name == "CAHVOR":
            return CAHVOR(c, a, h, v, o, r, xdim=xdim, ydim=ydim)
        e = _label_vector(group, 7, where)
        mtype = _label_number(group, 8, where)
        mparm = _label_number(group, 9, where)
        if not mtype.is_integer() or int(mtype) not in MTYPES:
            raise CameraModelError(
                f"{where}: {_GROUP} MODEL_COMPONENT_8 (model type T) is {mtype!r}, "
                "expected 1, 2 or 3"
            )
        return CAHVORE(c, a, h, v, o, r, e, int(mtype), mparm, xdim=xdim, ydim=ydim)
    except ValueError as exc:
        raise CameraModelError(f"{where}: {_GROUP}: {exc}") from exc
