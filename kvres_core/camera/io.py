"""Camera-model files (``.cahv`` / ``.cahvor`` / ``.cahvore``): read, format, write.

:func:`read_model` parses a file the way JPL's ``cmod_read`` does and :func:`write_model`
writes exactly what ``cmod_write`` emits (format in ``../shared/reference/README.md``):

- the class is decided by the keys present, in order: ``C =``, ``A =``, ``H =``, ``V =``,
  then ``O =`` and ``R =`` (CAHVOR), then ``E =`` (CAHVORE); the ``Model =`` line does not
  decide it, but CAHVORE needs ``Model = CAHVORE<T>[,<P>]`` and ``Dimensions =``;
- each key is found by scanning forward, character by character, for the exact string with
  its spacing; values are C floats (``fscanf("%lf")``);
- the writer prints vectors with ``%16.9f``, a zero covariance ``S`` of 12, 18 or 21 rows,
  the internal parameters recomputed from the vectors, and a zero ``S internal``.

A PDS3 label's camera model is read by :func:`kvres_core.io.camera_label.from_pds_label`.
"""

from __future__ import annotations

import math
import re
from os import PathLike
from pathlib import Path

import numpy as np

from kvres_core._types import FloatArray
from kvres_core.camera._base import ModelBase
from kvres_core.camera.cahv import CAHV
from kvres_core.camera.cahvor import CAHVOR
from kvres_core.camera.cahvore import CAHVORE, MTYPES
from kvres_core.errors import CameraModelError

__all__ = ["format_model", "parse_model", "read_model", "write_model"]

_VECTOR_KEYS = {"C": "C =", "A": "A =", "H": "H =", "V": "V =", "O": "O =", "R": "R =", "E": "E ="}
_INTERNAL_KEYS = ("Hs    =", "Hc    =", "Vs    =", "Vc    =", "Theta =")
_KEY_STRINGS = (
    *_VECTOR_KEYS.values(),
    "Model =",
    "Dimensions =",
    "S =",
    *_INTERNAL_KEYS,
    "S internal =",
    "C  =",
)
# strtod's decimal syntax (fscanf "%lf"), including inf and nan
_FLOAT = re.compile(
    r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan)", re.IGNORECASE
)
_INT = re.compile(r"[+-]?\d+")
_WHITESPACE = re.compile(r"\s*")
_COVARIANCE_SIZE = {CAHV: 12, CAHVOR: 18, CAHVORE: 21}


class _Scanner:
    """cmod's reading primitives over a file's text, with line numbers for messages."""

    def __init__(self, text: str, where: str) -> None:
        self.text = text
        self.where = where
        self.pos = 0

    def line(self, pos: int | None = None) -> int:
        return self.text.count("\n", 0, self.pos if pos is None else pos) + 1

    def seek(self, key: str) -> bool:
        """Scan forward for ``key`` as cmod_read_scanstr does (restarting on a mismatch)."""
        text, matched = self.text, 0
        for i in range(self.pos, len(text)):
            if text[i] == key[matched]:
                matched += 1
                if matched == len(key):
                    self.pos = i + 1
                    return True
            else:
                matched = 0
        self.pos = len(text)
        return False

    def require(self, key: str, what: str) -> None:
        if not self.seek(key):
            raise CameraModelError(
                f"{self.where}: no {key.strip()!r} line found (searched to the end of the file "
                f"for the exact text {key!r}), expected {what}"
            )

    def skip_space(self) -> None:
        match = _WHITESPACE.match(self.text, self.pos)
        self.pos = match.end() if match else self.pos

    def next_token(self) -> str:
        token = self.text[self.pos :].split(maxsplit=1)
        return repr(token[0]) if token else "the end of the file"

    def number(self, field: str) -> float:
        self.skip_space()
        match = _FLOAT.match(self.text, self.pos)
        if match is None:
            raise CameraModelError(
                f"{self.where} line {self.line()}: {field} is {self.next_token()}, "
                "expected a number"
            )
        self.pos = match.end()
        return float(match.group())

    def integer(self, field: str) -> int:
        self.skip_space()
        match = _INT.match(self.text, self.pos)
        if match is None:
            raise CameraModelError(
                f"{self.where} line {self.line()}: {field} is {self.next_token()}, "
                "expected an integer"
            )
        self.pos = match.end()
        return int(match.group())

    def vector(self, name: str) -> FloatArray:
        self.require(_VECTOR_KEYS[name], f"the {name} vector of the model")
        values = [self.number(f"{name}[{i}]") for i in range(3)]
        return np.array(values, dtype=np.float64)

    def literal(self, text: str) -> bool:
        if self.text.startswith(text, self.pos):
            self.pos += len(text)
            return True
        return False


def _model_class(text: str, where: str) -> type[ModelBase]:
    """cmod_read_class: the class from the keys present, in order."""
    scan = _Scanner(text, where)
    if all(scan.seek(key) for key in ("C  =", "Ax =", "Ay =", "Nx =", "Ny =", "sx =", "sy =")):
        raise CameraModelError(f"{where}: a PSPH camera model, expected CAHV, CAHVOR or CAHVORE")
    scan = _Scanner(text, where)
    for key in ("C =", "A =", "H =", "V ="):
        scan.require(key, "the C, A, H and V vectors of a CAHV, CAHVOR or CAHVORE model")
    if not scan.seek("O ="):
        return CAHV
    scan.require("R =", "an R vector after O (CAHVOR or CAHVORE)")
    if not scan.seek("E ="):
        return CAHVOR
    return CAHVORE


def _read_internal(scan: _Scanner) -> None:
    """Read (and check, but do not keep) the optional Hs ... Theta lines, as cmod does."""
    if not scan.seek(_INTERNAL_KEYS[0]):
        return
    scan.number("Hs")
    for key in _INTERNAL_KEYS[1:]:
        scan.require(key, f"{key.split()[0]} after Hs")
        scan.number(key.split()[0])


def parse_model(text: str, *, where: str = "<camera model text>") -> CAHV | CAHVOR | CAHVORE:
    """Parse the text of a camera-model file (see :func:`read_model`)."""
    cls = _model_class(text, where)
    scan = _Scanner(text, where)
    model: CAHV | CAHVOR | CAHVORE
    try:
        if cls is CAHVORE:
            scan.require("Model =", "'Model = CAHVORE<type>[,<linearity>]' for a CAHVORE model")
            scan.skip_space()
            at = scan.line()
            if not scan.literal("CAHVORE"):
                raise CameraModelError(
                    f"{where} line {at}: Model is {scan.next_token()}, expected "
                    "CAHVORE1, CAHVORE2 or CAHVORE3,<P> for a model with an E vector"
                )
            mtype = scan.integer("the CAHVORE model type")
            if mtype not in MTYPES:
                raise CameraModelError(
                    f"{where} line {at}: model type CAHVORE{mtype}, expected CAHVORE1, "
                    "CAHVORE2 or CAHVORE3"
                )
            scan.skip_space()
            mparm = scan.number("the CAHVORE linearity P") if scan.literal(",") else 0.0
            scan.require("Dimensions =", "'Dimensions = <columns> <rows>' for a CAHVORE model")
            xdim = scan.integer("Dimensions columns")
            ydim = scan.integer("Dimensions rows")
            c, a, h, v, o, r, e = (scan.vector(n) for n in "CAHVORE")
            model = CAHVORE(c, a, h, v, o, r, e, mtype, mparm, xdim=xdim, ydim=ydim)
        else:
            xdim = ydim = -1
            if scan.seek("Dimensions ="):
                xdim = scan.integer("Dimensions columns")
                ydim = scan.integer("Dimensions rows")
            else:
                scan.pos = 0
            c, a, h, v = (scan.vector(n) for n in "CAHV")
            if cls is CAHVOR:
                o, r = scan.vector("O"), scan.vector("R")
                model = CAHVOR(c, a, h, v, o, r, xdim=xdim, ydim=ydim)
            else:
                model = CAHV(c, a, h, v, xdim=xdim, ydim=ydim)
        _read_internal(scan)
    except ValueError as exc:  # a field the model constructor refuses (e.g. Dimensions -5)
        raise CameraModelError(f"{where}: {exc}") from exc
    return model


def read_model(path: str | PathLike[str]) -> CAHV | CAHVOR | CAHVORE:
    """Read a ``.cahv`` / ``.cahvor`` / ``.cahvore`` camera-model file as cmod_read does.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    CAHV, CAHVOR or CAHVORE
        The class is decided by the keys present (see the module notes); xdim and ydim are
        -1 when a CAHV or CAHVOR file has no ``Dimensions`` line.

    Raises
    ------
    CameraModelError
        The file cannot be read, a required key is missing, or a value is not a number;
        the message names the file, the line and what was expected.
    """
    where = str(path)
    try:
        text = Path(path).read_bytes().decode("latin-1")
    except OSError as exc:
        raise CameraModelError(f"{where}: cannot read the camera model: {exc.strerror}") from exc
    return parse_model(text, where=where)


def _check_comment(comment: str) -> None:
    if "\n" in comment or "\r" in comment:
        raise ValueError(f"comment must be a single line, got {comment!r}")
    for key in _KEY_STRINGS:
        if key in comment:
            raise ValueError(
                f"comment must not contain {key!r}, which a reader would take for a key; "
                f"got {comment!r}"
            )


def _fmt_vector(name: str, vector: FloatArray) -> str:
    return f"{name} = " + " ".join(f"{float(x):16.9f}" for x in vector)


def format_model(model: CAHV | CAHVOR | CAHVORE, *, comment: str = "") -> str:
    """The text :func:`write_model` writes (cmod_write's layout, byte for byte)."""
    _check_comment(comment)
    lines = [f"# {comment}", ""]
    if isinstance(model, CAHVORE):
        if model.mtype == 1:
            lines.append("Model = CAHVORE1 = perspective, distortion, pupil")
        elif model.mtype == 2:
            lines.append("Model = CAHVORE2 = fish-eye")
        else:
            lines.append(f"Model = CAHVORE3,{model.mparm:g} = general")
        lines += ["", f"Dimensions = {model.xdim} {model.ydim}"]
    else:
        if isinstance(model, CAHVOR):
            lines.append("Model = CAHVOR = perspective, distortion")
        else:
            lines.append("Model = CAHV = perspective, linear")
        if model.xdim >= 0 and model.ydim >= 0:
            lines += ["", f"Dimensions = {model.xdim} {model.ydim}"]
    lines.append("")
    lines += [_fmt_vector(n.upper(), getattr(model, n)) for n in model.vector_fields]
    size = _COVARIANCE_SIZE[type(model)]
    zero_row = "".join(f" {0.0:16.9e}" for _ in range(size))
    lines += ["", "S =", *([zero_row] * size)]
    hs, hc, vs, vc, theta = model.internal()
    lines += [
        "",
        f"Hs    = {hs:16.9f}",
        f"Hc    = {hc:16.9f}",
        f"Vs    = {vs:16.9f}",
        f"Vc    = {vc:16.9f}",
        f"Theta = {theta:16.9f} ({theta * 180 / math.pi:f} deg)",
    ]
    zero_row = "".join(f" {0.0:16.9e}" for _ in range(5))
    lines += ["", "S internal =", *([zero_row] * 5), ""]
    return "\n".join(lines) + "\n"


def write_model(
    model: CAHV | CAHVOR | CAHVORE,
    path: str | PathLike[str],
    *,
    comment: str = "",
) -> None:
    """Write a camera-model file exactly as cmod_write does.

    Parameters
    ----------
    model : CAHV, CAHVOR or CAHVORE
    path : path-like
        The file to create or overwrite.
    comment : str
        The one-line comment of the first line. It must not contain a key string such as
        ``V =``, because readers search the whole file for them.

    Notes
    -----
    Vectors are written with 9 decimals and P with ``%g`` (6 significant digits), so a
    round trip is exact only for values that fit; Hs ... Theta are recomputed from the
    vectors, and the covariances are written as zeros.
    """
    text = format_model(model, comment=comment)
    Path(path).write_bytes(text.encode("latin-1"))


# --- PDS3 labels --------------------------------------------------------------------------
