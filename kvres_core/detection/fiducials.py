"""Fiducials on the arm's tool: concentric ring targets and their geometry.

A fiducial is a set of concentric circles in the plane through ``xyz_m`` normal to
``normal``, in the tool frame (``spec/dataset-v1.md``, dataset.json). ``normal`` is the
direction its face points; it is seen only from that side. A ring's ``polarity`` is +1 when
the disc inside it is brighter than the surface just outside, -1 when darker.

>>> plate = mbcp()
>>> [ring.radius_m for ring in plate.rings]
[0.0095, 0.019]
>>> ring_points_in_tool(plate, 1, 4).round(4).tolist()[0]
[0.019, 0.0, 0.0]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.errors import DatasetError

__all__ = [
    "Fiducial",
    "Ring",
    "fiducial_from_json",
    "fiducial_to_json",
    "fiducials_from_json",
    "mbcp",
    "plane_basis",
    "ring_points_in_tool",
    "triad",
]


# MBCP ring radii: the spec's example; the real plate's rings were never published, so these
# are configuration (MER_FACTS.md, item 4), passed as keywords.
MBCP_INNER_RADIUS_M = 0.0095
MBCP_OUTER_RADIUS_M = 0.0190


@dataclass(frozen=True)
class Ring:
    """One circle of a fiducial.

    Parameters
    ----------
    radius_m : float
        Radius in metres, positive.
    polarity : int
        +1 when the disc inside the circle is brighter than the surface just outside, -1 when
        it is darker.
    """

    radius_m: float
    polarity: int

    def __post_init__(self) -> None:
        radius = float(self.radius_m)
        if not (np.isfinite(radius) and radius > 0.0):
            raise ValueError(f"radius_m must be a positive number of metres, got {self.radius_m!r}")
        if isinstance(self.polarity, bool) or self.polarity not in (1, -1):
            raise ValueError(f"polarity must be +1 or -1, got {self.polarity!r}")
        object.__setattr__(self, "radius_m", radius)
        object.__setattr__(self, "polarity", int(self.polarity))


@dataclass(frozen=True, eq=False)
class Fiducial:
    """A target of concentric rings on the tool, in the tool frame.

    Parameters
    ----------
    name : str
        Unique name within a dataset (``mbcp``, ``triad1``...).
    xyz_m : (3,) ndarray
        Centre of the rings in the tool frame, metres.
    normal : (3,) ndarray
        Direction the face points, in the tool frame; any non-zero length (use
        :attr:`unit_normal` for the unit vector).
    rings : tuple of Ring
        At least one ring, with distinct radii.
    """

    name: str
    xyz_m: FloatArray
    normal: FloatArray
    rings: tuple[Ring, ...] = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        xyz = as_float_array(self.xyz_m, (3,), name="xyz_m").copy()
        normal = as_float_array(self.normal, (3,), name="normal").copy()
        if not np.linalg.norm(normal) > 0.0:
            raise ValueError(f"normal must be a non-zero vector, got {normal.tolist()!r}")
        rings = tuple(self.rings)
        if not rings:
            raise ValueError("rings must hold at least one Ring, got none")
        if not all(isinstance(ring, Ring) for ring in rings):
            raise ValueError(f"rings must be Ring instances, got {rings!r}")
        radii = [ring.radius_m for ring in rings]
        if len(set(radii)) != len(radii):
            raise ValueError(f"rings must have distinct radii, got {radii!r}")
        xyz.setflags(write=False)
        normal.setflags(write=False)
        object.__setattr__(self, "xyz_m", xyz)
        object.__setattr__(self, "normal", normal)
        object.__setattr__(self, "rings", rings)

    @property
    def unit_normal(self) -> FloatArray:
        """The normal scaled to unit length, shape (3,)."""
        return np.asarray(self.normal / np.linalg.norm(self.normal), dtype=np.float64)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Fiducial):
            return NotImplemented
        return (
            self.name == other.name
            and np.array_equal(self.xyz_m, other.xyz_m)
            and np.array_equal(self.normal, other.normal)
            and self.rings == other.rings
        )

    __hash__ = None  # type: ignore[assignment]


def plane_basis(normal: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors spanning the plane normal to ``normal``, chosen deterministically.

    Parameters
    ----------
    normal : (..., 3) array_like
        Non-zero normals (need not be unit).

    Returns
    -------
    u, v : (..., 3) ndarray
        Unit vectors with (u, v, n) a right-handed orthonormal frame, n the unit normal.

    Notes
    -----
    u is the coordinate axis least aligned with n (the first such axis on a tie) with its
    component along n removed, then normalised; v = n x u. For n = +z this gives u = +x and
    v = +y.
    """
    n = as_float_array(normal, ("*", 3), name="normal")
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(length == 0.0):
        raise ValueError("normal must be non-zero vectors, got a zero vector")
    n = n / length
    axis = np.argmin(np.abs(n), axis=-1)
    e = np.zeros_like(n)
    np.put_along_axis(e, axis[..., None], 1.0, axis=-1)
    u = e - np.sum(e * n, axis=-1, keepdims=True) * n
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(n, u)
    return np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)


def ring_points_in_tool(fiducial: Fiducial, ring_index: int, n: int) -> FloatArray:
    """``n`` points evenly spaced on one ring, in the tool frame.

    Parameters
    ----------
    fiducial : Fiducial
    ring_index : int
        Index into ``fiducial.rings``.
    n : int
        Number of points, at least 1.

    Returns
    -------
    (n, 3) ndarray
        ``xyz_m + r (cos t u + sin t v)`` for t = 2 pi k / n, k = 0 .. n-1 (the angle runs
        from 0 towards 2 pi, which is not repeated), with (u, v) from :func:`plane_basis`.
    """
    if not 0 <= ring_index < len(fiducial.rings):
        raise ValueError(
            f"ring_index must be in 0..{len(fiducial.rings) - 1} for fiducial "
            f"{fiducial.name!r}, got {ring_index!r}"
        )
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    u, v = plane_basis(fiducial.normal)
    t = 2.0 * np.pi * np.arange(n) / n
    radius = fiducial.rings[ring_index].radius_m
    offsets = radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
    return np.asarray(fiducial.xyz_m + offsets, dtype=np.float64)


def mbcp(
    *,
    name: str = "mbcp",
    xyz_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    normal: npt.ArrayLike = (0.0, 0.0, 1.0),
    inner_radius_m: float = MBCP_INNER_RADIUS_M,
    outer_radius_m: float = MBCP_OUTER_RADIUS_M,
) -> Fiducial:
    """The Moessbauer contact plate: a bright inner disc inside a dark ring.

    The default is the spec's example: rings of 9.5 mm (polarity +1) and 19 mm (polarity -1)
    centred on the tool point, facing tool +z.
    """
    if not inner_radius_m < outer_radius_m:
        raise ValueError(
            f"inner_radius_m must be below outer_radius_m, got {inner_radius_m!r} "
            f"and {outer_radius_m!r}"
        )
    rings = (Ring(inner_radius_m, 1), Ring(outer_radius_m, -1))
    return Fiducial(name, np.asarray(xyz_m, dtype=np.float64), np.asarray(normal), rings)


def triad(
    *,
    names: Sequence[str] = ("triad1", "triad2", "triad3"),
    center_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    normal: npt.ArrayLike = (0.0, 0.0, 1.0),
    spacing_m: float = 0.06,
    ring_radii_m: Sequence[float] = (0.006, 0.012),
    polarities: Sequence[int] = (1, -1),
) -> tuple[Fiducial, Fiducial, Fiducial]:
    """Three ring fiducials at the corners of an equilateral triangle, for a lab rig.

    Parameters
    ----------
    names : three str
    center_m : (3,) array_like
        Centre of the triangle in the tool frame, metres.
    normal : (3,) array_like
        Direction all three faces point.
    spacing_m : float
        Distance between neighbouring fiducial centres (the triangle's side), metres.
    ring_radii_m, polarities : sequences of equal length
        The rings of each fiducial.

    Notes
    -----
    Fiducial k sits at ``center + (spacing / sqrt(3)) (cos(2 pi k / 3) u + sin(2 pi k / 3) v)``
    with (u, v) from :func:`plane_basis`.
    """
    if len(names) != 3 or len(set(names)) != 3:
        raise ValueError(f"names must be three distinct names, got {list(names)!r}")
    if not (np.isfinite(spacing_m) and spacing_m > 0.0):
        raise ValueError(f"spacing_m must be a positive number of metres, got {spacing_m!r}")
    if len(ring_radii_m) != len(polarities) or not ring_radii_m:
        raise ValueError(
            f"ring_radii_m and polarities must be non-empty and of equal length, got "
            f"{list(ring_radii_m)!r} and {list(polarities)!r}"
        )
    center = as_float_array(center_m, (3,), name="center_m")
    n = as_float_array(normal, (3,), name="normal")
    u, v = plane_basis(n)
    rings = tuple(Ring(r, p) for r, p in zip(ring_radii_m, polarities, strict=True))
    circumradius = spacing_m / np.sqrt(3.0)
    out = []
    for k, name in enumerate(names):
        angle = 2.0 * np.pi * k / 3.0
        xyz = center + circumradius * (np.cos(angle) * u + np.sin(angle) * v)
        out.append(Fiducial(name, xyz, n, rings))
    return out[0], out[1], out[2]


# --- dataset.json entries ----------------------------------------------------------------------


def _where(file: str, container: object, key: str | None = None) -> str:
    """``"dataset.json line 12"``: the line of ``key`` in ``container`` when it is known.

    Containers parsed by the dataset reader carry ``line`` and ``key_lines`` attributes; plain
    dicts give the file name alone.
    """
    line = None
    if key is not None:
        line = getattr(container, "key_lines", {}).get(key)
    if line is None:
        line = getattr(container, "line", None)
    return f"{file} line {line}" if line is not None else file


def _number(entry: Mapping[str, Any], key: str, path: str, file: str, what: str) -> float:
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise DatasetError(
            f"{_where(file, entry, key)}: {path}.{key} is {value!r}, expected {what}"
        )
    return float(value)


def _vector(entry: Mapping[str, Any], key: str, path: str, file: str, what: str) -> FloatArray:
    value = entry[key]
    ok = (
        isinstance(value, list)
        and len(value) == 3
        and all(
            not isinstance(x, bool) and isinstance(x, int | float) and np.isfinite(x) for x in value
        )
    )
    if not ok:
        raise DatasetError(
            f"{_where(file, entry, key)}: {path}.{key} is {value!r}, expected {what}"
        )
    return np.asarray(value, dtype=np.float64)


def _require(entry: object, keys: Sequence[str], path: str, file: str) -> Mapping[str, Any]:
    if not isinstance(entry, Mapping):
        raise DatasetError(f"{_where(file, entry)}: {path} is {entry!r}, expected an object")
    for key in keys:
        if key not in entry:
            raise DatasetError(f"{_where(file, entry)}: {path} has no {key!r}, expected one")
    return entry


def fiducial_from_json(
    entry: object, *, path: str = "fiducial", file: str = "dataset.json"
) -> Fiducial:
    """Parse one ``fiducials`` entry of dataset.json.

    Parameters
    ----------
    entry : mapping
        ``{"name", "xyz_m", "normal", "rings": [{"radius_m", "polarity"}, ...]}``.
    path : str
        Where the entry sits, for messages (``fiducials[1]``).
    file : str
        The file name for messages.

    Raises
    ------
    DatasetError
        Naming the file, the line when known, and the field, with what was expected.
    """
    obj = _require(entry, ("name", "xyz_m", "normal", "rings"), path, file)
    name = obj["name"]
    if not isinstance(name, str) or not name:
        raise DatasetError(
            f"{_where(file, obj, 'name')}: {path}.name is {name!r}, expected a non-empty string"
        )
    xyz = _vector(obj, "xyz_m", path, file, "three numbers in metres (tool frame)")
    normal = _vector(obj, "normal", path, file, "three numbers, a non-zero direction")
    if not np.linalg.norm(normal) > 0.0:
        raise DatasetError(
            f"{_where(file, obj, 'normal')}: {path}.normal is {obj['normal']!r}, "
            "expected a non-zero direction"
        )
    rings_value = obj["rings"]
    if not isinstance(rings_value, list) or not rings_value:
        raise DatasetError(
            f"{_where(file, obj, 'rings')}: {path}.rings is {rings_value!r}, "
            "expected a non-empty list of rings"
        )
    rings: list[Ring] = []
    for i, ring_entry in enumerate(rings_value):
        ring_path = f"{path}.rings[{i}]"
        ring = _require(ring_entry, ("radius_m", "polarity"), ring_path, file)
        radius = _number(ring, "radius_m", ring_path, file, "a positive number in metres")
        if radius <= 0.0:
            raise DatasetError(
                f"{_where(file, ring, 'radius_m')}: {ring_path}.radius_m is {ring['radius_m']!r}, "
                "expected a positive number in metres"
            )
        polarity = ring["polarity"]
        if isinstance(polarity, bool) or polarity not in (1, -1):
            raise DatasetError(
                f"{_where(file, ring, 'polarity')}: {ring_path}.polarity is {polarity!r}, "
                "expected 1 or -1"
            )
        if any(radius == other.radius_m for other in rings):
            raise DatasetError(
                f"{_where(file, ring, 'radius_m')}: {ring_path}.radius_m is {radius!r}, "
                "expected a radius different from the fiducial's other rings"
            )
        rings.append(Ring(radius, int(polarity)))
    return Fiducial(name, xyz, normal, tuple(rings))


def fiducials_from_json(value: object, *, file: str = "dataset.json") -> tuple[Fiducial, ...]:
    """Parse the ``fiducials`` list of dataset.json: at least one, with unique names."""
    if not isinstance(value, list) or not value:
        raise DatasetError(
            f"{_where(file, value)}: fiducials is {value!r}, expected a non-empty list of fiducials"
        )
    out: list[Fiducial] = []
    for i, entry in enumerate(value):
        fiducial = fiducial_from_json(entry, path=f"fiducials[{i}]", file=file)
        if any(f.name == fiducial.name for f in out):
            raise DatasetError(
                f"{_where(file, entry, 'name')}: fiducials[{i}].name is {fiducial.name!r}, "
                "expected a name no other fiducial has"
            )
        out.append(fiducial)
    return tuple(out)


def fiducial_to_json(fiducial: Fiducial) -> dict[str, Any]:
    """The dataset.json entry of a fiducial, keys in the spec's order, floats exact."""
    return {
        "name": fiducial.name,
        "xyz_m": [float(x) for x in fiducial.xyz_m],
        "normal": [float(x) for x in fiducial.normal],
        "rings": [
            {"radius_m": ring.radius_m, "polarity": ring.polarity} for ring in fiducial.rings
        ],
    }
