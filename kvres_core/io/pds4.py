"""Mars 2020 PDS4 products: the XML label beside its image.

A Mars 2020 (Perseverance) EDR label (``Product_Observational``) holds what KVRes needs of an
image: the camera model (``geom:Camera_Model_Parameters``, CAHVORE, with the frame it is given
in), the robotic arm's joint angles (``geom:Articulation_Device_Parameters`` of device ``ARM``),
the temperatures, the gravity vector (device ``CHASSIS``), the sol and the local mean solar
time. :func:`read_pds4_label` returns them as a :class:`Pds4Label`; :func:`read_pds4_image`
reads the image the label describes.

Labels are read with the standard library's ``xml.etree.ElementTree``: a PDS4 label is plain
namespaced XML and these classes are looked up by name, which is all ``pds4_tools`` would do for
us here (it reads the label through the same parser) at the cost of a dependency.

Choices, and why:

- **Joint angles**: each ARM joint is reported twice, ``JOINT n ...-HALL SENSOR`` and
  ``JOINT n ...-RESOLVER`` (in the reference label they differ by up to 2.05 mrad, joint 3).
  ``joint_angles_rad`` are the Hall-sensor angles, the motor controllers' own count, by analogy
  with MER and MSL: there the kinematics use the motor-side encoders, and so do KVRes's arm
  model and its gravity-deflection term (the deflection is added to that angle). The label does
  not say which reading the flight software's kinematics use, so the resolver angles are kept in
  ``resolver_angles_rad`` and ``sensor="resolver"`` uses them instead; a diagnosis of the two
  (``joint_offset`` findings) tells which agrees with the cameras.
- **Temperature**: ``temperature_c`` is the camera's own temperature, the one its label camera
  model was interpolated to (``geom:Interpolation`` with variable ``Temperature``; else the
  camera's ``*_CAL`` entry of ``img:Device_Temperatures``), because a camera-model effect that
  follows temperature follows that one. The five arm-joint temperatures are in
  ``joint_temperatures_c``.
- **Attitude**: (roll, pitch) from the CHASSIS ``Vector_Device_Gravity``, as for MER labels.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from kvres_core._types import Vector3
from kvres_core.arm.kinematics import attitude_from_gravity
from kvres_core.camera import CAHV, CAHVOR, CAHVORE, CameraModel
from kvres_core.errors import LabelError

__all__ = [
    "NS",
    "Pds4Label",
    "Sensor",
    "is_pds4_label",
    "read_pds4_image",
    "read_pds4_label",
]

NS = {
    "pds": "http://pds.nasa.gov/pds4/pds/v1",
    "geom": "http://pds.nasa.gov/pds4/geom/v1",
    "img": "http://pds.nasa.gov/pds4/img/v1",
    "img_surface": "http://pds.nasa.gov/pds4/img_surface/v1",
    "msn": "http://pds.nasa.gov/pds4/msn/v1",
    "mars2020": "http://pds.nasa.gov/pds4/mission/mars2020/v1",
}
"""The namespaces of the classes read, by their usual prefix."""

Sensor = Literal["hall", "resolver"]
_JOINT = re.compile(r"^JOINT\s+(\d+)\b.*-(HALL SENSOR|RESOLVER)\s*$")
_TIME = re.compile(r"(\d{1,2}):(\d{2}):(\d{2}(?:\.\d*)?)\s*$")
_DTYPES = {
    "UnsignedByte": "u1",
    "SignedByte": "i1",
    "UnsignedMSB2": ">u2",
    "UnsignedLSB2": "<u2",
    "SignedMSB2": ">i2",
    "SignedLSB2": "<i2",
}


@dataclass(frozen=True)
class Pds4Label:
    """What a Mars 2020 image label says about its image (module docs for the choices).

    Attributes
    ----------
    source : str
        The label file.
    product_id : str
        The VICAR product id (``Alias`` of ``alternate_id``), else the file name's stem.
    host : str
        The mission's host name (``Mars 2020``).
    instrument_id : str or None
        ``img_surface:ops_instrument_key`` (``NAVCAM_LEFT``, ``FRONT_HAZCAM_LEFT_A``).
    eye : {"left", "right"} or None
        From ``img:Frame/frame_id`` (``Left``/``Right``), else the instrument key.
    sol : int or None
    lmst_h, ltst_h : float or None
        Local mean and local true solar time, hours.
    camera_model : CameraModel or None
        The label's model, its size the image's; None when the label has none.
    model_frame : str or None
        The frame the model is given in, with its indices (``ROVER_NAV_FRAME(30,1344,4)``).
    model_interpolation : (str, float) or None
        The interpolation variable and value of the model (``("Temperature", -19.6)``).
    joint_angles_rad : tuple of float
        Joint 1 first: Hall-sensor angles, or resolver angles with ``sensor="resolver"``.
    hall_angles_rad, resolver_angles_rad : tuple of float
        Both readings, joint 1 first (empty when the label has none).
    sensor : {"hall", "resolver"}
        Which reading ``joint_angles_rad`` is.
    selected_instrument : str or None
        The arm's ``selected_instrument_id`` (``DOCKING POST``, ...).
    joint_temperatures_c : tuple of (str, float)
        The ARM device temperatures by name (``AZIMUTH JOINT``, ...).
    camera_temperature_c : float or None
        ``temperature_c``: the camera's temperature (module docs).
    gravity_unit : (3,) tuple or None
        CHASSIS gravity direction in the rover frame (+z down).
    image_file : str or None
        The image file named by the label (``File_Area_Observational/File/file_name``).
    image_size : (int, int) or None
        (samples, lines) of the image.
    """

    source: str
    product_id: str
    host: str
    instrument_id: str | None
    eye: Literal["left", "right"] | None
    sol: int | None
    lmst_h: float | None
    ltst_h: float | None
    camera_model: CameraModel | None
    model_frame: str | None
    model_interpolation: tuple[str, float] | None
    joint_angles_rad: tuple[float, ...]
    hall_angles_rad: tuple[float, ...] = ()
    resolver_angles_rad: tuple[float, ...] = ()
    sensor: Sensor = "hall"
    selected_instrument: str | None = None
    joint_temperatures_c: tuple[tuple[str, float], ...] = field(default=())
    camera_temperature_c: float | None = None
    gravity_unit: Vector3 | None = None
    image_file: str | None = None
    image_size: tuple[int, int] | None = None

    @property
    def attitude_rad(self) -> tuple[float, float] | None:
        """Rover (roll, pitch) implied by ``gravity_unit``."""
        if self.gravity_unit is None:
            return None
        roll, pitch = attitude_from_gravity(self.gravity_unit)
        return float(roll), float(pitch)


def is_pds4_label(path: str | PathLike[str]) -> bool:
    """True for an ``.xml`` file whose root element is in the PDS4 namespace."""
    p = Path(path)
    if p.suffix.lower() != ".xml" or not p.is_file():
        return False
    with p.open("rb") as handle:
        head = handle.read(16384)
    return b"http://pds.nasa.gov/pds4/pds/v1" in head


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except OSError as exc:
        raise LabelError(f"{path}: cannot read the label: {exc.strerror}") from exc
    except ET.ParseError as exc:
        line, column = exc.position
        raise LabelError(f"{path} line {line}: not well-formed XML (column {column})") from exc


def _text(element: ET.Element | None) -> str | None:
    if element is None or element.text is None:
        return None
    return element.text.strip()


def _number(element: ET.Element | None, where: str, field_name: str) -> float:
    text = _text(element)
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise LabelError(f"{where}: {field_name} is {text!r}, expected a number") from None


def _hours(text: str | None, where: str, field_name: str) -> float | None:
    if text is None:
        return None
    match = _TIME.search(text)
    if match is None:
        raise LabelError(f"{where}: {field_name} is {text!r}, expected hh:mm:ss")
    return int(match[1]) + int(match[2]) / 60 + float(match[3]) / 3600


def _vector(parent: ET.Element, tag: str, keys: tuple[str, ...], where: str) -> list[float]:
    element = parent.find(f"geom:{tag}", NS)
    if element is None:
        raise LabelError(f"{where}: geom:{tag} is missing from the camera model")
    return [_number(element.find(f"geom:{k}", NS), where, f"geom:{tag}/geom:{k}") for k in keys]


def _terms(parent: ET.Element, tag: str, where: str) -> list[float]:
    return _vector(parent, tag, ("c0", "c1", "c2"), where)


def _frame(params: ET.Element) -> str | None:
    space = params.find("geom:Coordinate_Space_Reference/geom:Coordinate_Space_Indexed", NS)
    if space is None:
        return None
    name = _text(space.find("geom:coordinate_space_frame_type", NS)) or "?"
    indices = [
        _text(i.find("geom:index_value_number", NS)) or "?"
        for i in space.findall("geom:Coordinate_Space_Index", NS)
    ]
    return f"{name}({','.join(indices)})" if indices else name


def _camera_model(
    root: ET.Element, where: str, size: tuple[int, int] | None
) -> tuple[CameraModel | None, str | None, tuple[str, float] | None]:
    params = root.find(".//geom:Camera_Model_Parameters", NS)
    if params is None:
        return None, None, None
    xdim, ydim = size if size is not None else (-1, -1)
    xyz_m, xyz_unit, xyz_px = (
        ("x_position", "y_position", "z_position"),
        ("x_unit", "y_unit", "z_unit"),
        ("x_pixel", "y_pixel", "z_pixel"),
    )
    kind = _text(params.find("geom:model_type", NS)) or "?"
    model_el = next(iter(params.findall(f"geom:{kind}_Model", NS)), None)
    if model_el is None or kind not in ("CAHV", "CAHVOR", "CAHVORE"):
        raise LabelError(f"{where}: geom:model_type is {kind!r}, expected CAHV, CAHVOR or CAHVORE")
    c = _vector(model_el, "Vector_Center", xyz_m, where)
    a = _vector(model_el, "Vector_Axis", xyz_unit, where)
    h = _vector(model_el, "Vector_Horizontal", xyz_px, where)
    v = _vector(model_el, "Vector_Vertical", xyz_px, where)
    model: CameraModel
    try:
        if kind == "CAHV":
            model = CAHV(c, a, h, v, xdim=xdim, ydim=ydim)
        else:
            o = _vector(model_el, "Vector_Optical", xyz_unit, where)
            r = _terms(model_el, "Radial_Terms", where)
            if kind == "CAHVOR":
                model = CAHVOR(c, a, h, v, o, r, xdim=xdim, ydim=ydim)
            else:
                e = _terms(model_el, "Entrance_Terms", where)
                mtype = _number(
                    model_el.find("geom:cahvore_model_type", NS), where, "cahvore_model_type"
                )
                mparm_el = model_el.find("geom:cahvore_model_parameter", NS)
                mparm = 0.0 if mparm_el is None else _number(mparm_el, where, "cahvore_parameter")
                model = CAHVORE(c, a, h, v, o, r, e, int(mtype), mparm, xdim=xdim, ydim=ydim)
    except ValueError as exc:
        raise LabelError(f"{where}: geom:{kind}_Model: {exc}") from exc
    interp = params.find("geom:Interpolation", NS)
    interpolation = None
    if interp is not None:
        variable = _text(interp.find("geom:interpolation_variable", NS)) or "?"
        value = interp.find("geom:interpolation_value", NS)
        if value is not None:
            interpolation = (variable, _number(value, where, "geom:interpolation_value"))
    return model, _frame(params), interpolation


def _device(root: ET.Element, device_id: str) -> ET.Element | None:
    for device in root.iterfind(".//geom:Articulation_Device_Parameters", NS):
        if _text(device.find("geom:device_id", NS)) == device_id:
            return device
    return None


def _arm_angles(arm: ET.Element, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    found: dict[str, dict[int, float]] = {"HALL SENSOR": {}, "RESOLVER": {}}
    for index in arm.iterfind("geom:Device_Angle/geom:Device_Angle_Index", NS):
        name = _text(index.find("geom:index_id", NS)) or ""
        match = _JOINT.match(name)
        if match is None:
            continue
        value = index.find("geom:index_value_angle", NS)
        unit = None if value is None else value.get("unit")
        if unit not in (None, "rad"):
            raise LabelError(f"{where}: ARM {name!r} is in {unit!r}, expected rad")
        found[match[2]][int(match[1])] = _number(value, where, f"ARM {name!r}")

    def ordered(values: dict[int, float], kind: str) -> tuple[float, ...]:
        if values and sorted(values) != list(range(1, len(values) + 1)):
            raise LabelError(
                f"{where}: ARM {kind} angles of joints {sorted(values)}, expected 1..{len(values)}"
            )
        return tuple(values[j] for j in sorted(values))

    return ordered(found["HALL SENSOR"], "HALL SENSOR"), ordered(found["RESOLVER"], "RESOLVER")


def _temperatures(device: ET.Element, where: str) -> tuple[tuple[str, float], ...]:
    out = []
    for index in device.iterfind("geom:Device_Temperature/geom:Device_Temperature_Index", NS):
        name = _text(index.find("geom:index_id", NS)) or "?"
        value = index.find("geom:index_value_temperature", NS)
        out.append((name, _number(value, where, f"temperature {name!r}")))
    return tuple(out)


def _camera_temperature(
    root: ET.Element,
    instrument: str | None,
    interpolation: tuple[str, float] | None,
    where: str,
) -> float | None:
    if interpolation is not None and interpolation[0].lower() == "temperature":
        return interpolation[1]
    if instrument is None:
        return None
    # FRONT_HAZCAM_LEFT_A -> FRONT_HAZ_LEFT_CAL, NAVCAM_LEFT -> NAVCAM_LEFT_CAL
    key = re.sub(r"_[AB]$", "", instrument).replace("HAZCAM", "HAZ") + "_CAL"
    for device in root.iterfind(".//img:Instrument_State/img:Device_Temperatures/*", NS):
        if _text(device.find("img:device_name", NS)) == key:
            value = device.find("img:temperature_value", NS)
            return _number(value, where, f"img:Device_Temperature {key}")
    return None


def _gravity(root: ET.Element, where: str) -> Vector3 | None:
    chassis = _device(root, "CHASSIS")
    g = None if chassis is None else chassis.find("geom:Vector_Device_Gravity", NS)
    if g is None:
        return None
    x, y, z = (
        _number(g.find(f"geom:{k}", NS), where, f"gravity {k}")
        for k in ("x_unit", "y_unit", "z_unit")
    )
    return x, y, z


def _image_size(root: ET.Element) -> tuple[int, int] | None:
    array = root.find("pds:File_Area_Observational/*[pds:Axis_Array]", NS)
    if array is None:
        return None
    axes = {
        _text(a.find("pds:axis_name", NS)): int(_text(a.find("pds:elements", NS)) or 0)
        for a in array.findall("pds:Axis_Array", NS)
    }
    if "Line" not in axes or "Sample" not in axes:
        return None
    return axes["Sample"], axes["Line"]


def _first_text(root: ET.Element, paths: tuple[str, ...]) -> str | None:
    for path in paths:
        text = _text(root.find(path, NS))
        if text:
            return text
    return None


def _eye(root: ET.Element, instrument: str | None) -> Literal["left", "right"] | None:
    frame = (_text(root.find(".//img:Frame/img:frame_id", NS)) or "").lower()
    if frame in ("left", "right"):
        return "left" if frame == "left" else "right"
    key = (instrument or "").upper()
    if "LEFT" in key:
        return "left"
    if "RIGHT" in key:
        return "right"
    return None


def read_pds4_label(path: str | PathLike[str], *, sensor: Sensor = "hall") -> Pds4Label:
    """Read a Mars 2020 image label (module docs for what is read and the choices made).

    Raises
    ------
    LabelError
        Not well-formed XML, not a PDS4 product, or a malformed field; the message names the
        file (and the line, for XML errors) and the field.
    """
    if sensor not in ("hall", "resolver"):
        raise ValueError(f"sensor must be 'hall' or 'resolver', got {sensor!r}")
    source = Path(path)
    where = str(source)
    root = _parse(source)
    if not root.tag.startswith("{" + NS["pds"] + "}"):
        raise LabelError(f"{where}: root element is {root.tag!r}, expected a PDS4 product")
    size = _image_size(root)
    model, frame, interpolation = _camera_model(root, where, size)
    instrument = _first_text(
        root, (".//img_surface:Instrument_Information/img_surface:ops_instrument_key",)
    )
    arm = _device(root, "ARM")
    hall: tuple[float, ...] = ()
    resolver: tuple[float, ...] = ()
    joint_temps: tuple[tuple[str, float], ...] = ()
    selected = None
    if arm is not None:
        hall, resolver = _arm_angles(arm, where)
        joint_temps = tuple(t for t in _temperatures(arm, where) if t[0].endswith(" JOINT"))
        selected = _text(arm.find("geom:selected_instrument_id", NS))
    sol_text = _first_text(
        root,
        (
            ".//msn:Surface_Mission/msn:start_sol_number",
            ".//mars2020:Observation_Information/mars2020:sol_number",
        ),
    )
    sol = None
    if sol_text is not None:
        if not sol_text.isdigit():
            raise LabelError(f"{where}: the sol number is {sol_text!r}, expected an integer")
        sol = int(sol_text)
    return Pds4Label(
        source=where,
        product_id=_first_text(
            root, ("pds:Identification_Area/pds:Alias_List/pds:Alias/pds:alternate_id",)
        )
        or source.stem,
        host=_first_text(root, (".//pds:Investigation_Area/pds:name",)) or "?",
        instrument_id=instrument,
        eye=_eye(root, instrument),
        sol=sol,
        lmst_h=_hours(
            _first_text(root, (".//pds:Time_Coordinates/pds:local_mean_solar_time",)),
            where,
            "local_mean_solar_time",
        ),
        ltst_h=_hours(
            _first_text(root, (".//pds:Time_Coordinates/pds:local_true_solar_time",)),
            where,
            "local_true_solar_time",
        ),
        camera_model=model,
        model_frame=frame,
        model_interpolation=interpolation,
        joint_angles_rad=resolver if sensor == "resolver" else hall,
        hall_angles_rad=hall,
        resolver_angles_rad=resolver,
        sensor=sensor,
        selected_instrument=selected,
        joint_temperatures_c=joint_temps,
        camera_temperature_c=_camera_temperature(root, instrument, interpolation, where),
        gravity_unit=_gravity(root, where),
        image_file=_first_text(root, ("pds:File_Area_Observational/pds:File/pds:file_name",)),
        image_size=size,
    )


def _array(root: ET.Element, where: str) -> tuple[int, np.dtype[Any], dict[str, int], list[str]]:
    array = root.find("pds:File_Area_Observational/*[pds:Axis_Array]", NS)
    if array is None:
        raise LabelError(f"{where}: no image array in File_Area_Observational")
    offset = int(_number(array.find("pds:offset", NS), where, "offset"))
    kind = _text(array.find("pds:Element_Array/pds:data_type", NS)) or "?"
    if kind not in _DTYPES:
        raise LabelError(
            f"{where}: Element_Array data_type is {kind!r}, expected one of {sorted(_DTYPES)}"
        )
    axes = sorted(
        array.findall("pds:Axis_Array", NS),
        key=lambda a: int(_text(a.find("pds:sequence_number", NS)) or 0),
    )
    names = [_text(a.find("pds:axis_name", NS)) or "?" for a in axes]
    sizes = {
        n: int(_text(a.find("pds:elements", NS)) or 0) for n, a in zip(names, axes, strict=True)
    }
    return offset, np.dtype(_DTYPES[kind]), sizes, names


def read_pds4_image(label_path: str | PathLike[str]) -> npt.NDArray[Any]:
    """The image of a PDS4 label, (lines, samples); a 3-band image is averaged to gray.

    The array is read where the label puts it (``offset`` in the file of
    ``File_Area_Observational``, beside the label), axes in the label's order (last fastest).
    """
    source = Path(label_path)
    where = str(source)
    root = _parse(source)
    name = _text(root.find("pds:File_Area_Observational/pds:File/pds:file_name", NS))
    if name is None:
        raise LabelError(f"{where}: File_Area_Observational/File/file_name is missing")
    offset, dtype, sizes, names = _array(root, where)
    count = int(np.prod([sizes[n] for n in names]))
    image_path = source.with_name(name)
    try:
        with image_path.open("rb") as handle:
            handle.seek(offset)
            raw = handle.read(count * dtype.itemsize)
    except OSError as exc:
        raise LabelError(f"{image_path}: cannot read the image: {exc.strerror}") from exc
    if len(raw) != count * dtype.itemsize:
        raise LabelError(
            f"{image_path}: the image at byte {offset} needs {count * dtype.itemsize} bytes, "
            f"the file has {len(raw)} there (truncated product)"
        )
    pixels = np.frombuffer(raw, dtype=dtype).reshape([sizes[n] for n in names])
    order = [names.index(n) for n in ("Band", "Line", "Sample") if n in names]
    pixels = np.transpose(pixels, order)
    if "Band" in names:
        gray: npt.NDArray[Any] = np.rint(pixels.mean(axis=0)).astype(
            np.uint16 if dtype.itemsize > 1 else np.uint8
        )
        return gray
    out: npt.NDArray[Any] = pixels.astype(dtype.newbyteorder("="), copy=True)
    return out
