"""Reading a dataset folder in format v1: required items raise, bad items become problems."""

from __future__ import annotations

import csv
import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any, cast

import numpy as np

from kvres_core import _json_lines
from kvres_core._checks import finite_or_none
from kvres_core.arm.kinematics import ArmModel, arm_from_dict
from kvres_core.camera import CameraModel, parse_model
from kvres_core.detection.fiducials import Fiducial, fiducials_from_json
from kvres_core.errors import DatasetError, KVResError
from kvres_core.io.dataset._images import png_size
from kvres_core.io.dataset._types import (
    DEFAULT_ORIENTATION_SPEC_DEG,
    FLOAT_WHAT,
    FORMAT_NAME,
    FORMAT_VERSION,
    KNOWN_TOP_FILES,
    MEASUREMENT_COLUMNS,
    MODEL_SUFFIXES,
    OPTIONAL_FLOAT_COLUMNS,
    OPTIONAL_POSE_COLUMNS,
    OPTIONAL_TEXT_COLUMNS,
    Camera,
    Dataset,
    DatasetMeta,
    Measurement,
    ModelSet,
    Pose,
    Problem,
    Resolution,
    joint_count,
)

__all__ = ["read_dataset"]


def _fail(file: str, line: int | None, field_name: str | None, message: str) -> DatasetError:
    return DatasetError(str(Problem(file, line, field_name, message)))


#: Longest line of a CSV file; a longer one fails its row (the csv module's own limit is 128 KiB).
MAX_CSV_LINE_BYTES = 64 * 1024


def _outside(root: Path, path: Path) -> Path | None:
    """Where ``path`` leads when a link takes it out of ``root`` (None when it stays inside)."""
    target = path.resolve()
    return None if target.is_relative_to(root.resolve()) else target


def _link_problem(path: Path, file: str) -> Problem | None:
    """A problem when ``path`` (``file`` in the dataset folder) links out of the folder."""
    target = _outside(path.parents[len(Path(file).parts) - 1], path)
    if target is None:
        return None
    message = f"is a link to {str(target)!r} outside the dataset folder, expected a file in it"
    return Problem(file, None, None, message)


def _read_bytes(path: Path, file: str) -> bytes:
    problem = _link_problem(path, file)
    if problem is not None:
        raise DatasetError(str(problem))
    try:
        return path.read_bytes()
    except OSError as exc:
        raise _fail(file, None, None, f"cannot be read: {exc.strerror}") from exc


def _read_text(path: Path, file: str) -> str:
    data = _read_bytes(path, file)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        message = f"is not UTF-8 text: byte {data[exc.start]:#04x} at column {column}"
        raise _fail(file, line, None, message) from exc


def _key_line(obj: object, key: str) -> int | None:
    lines: dict[str, int] = getattr(obj, "key_lines", {})
    return lines.get(key, getattr(obj, "line", None))


def _read_json(root: Path, file: str, expected: str) -> Any:
    """The JSON document ``root / file`` (with its line numbers), or a DatasetError."""
    path = root / file
    if not path.is_file():
        raise _fail(file, None, None, f"not found in {root}, expected {expected}")
    try:
        return _json_lines.loads(_read_text(path, file))
    except json.JSONDecodeError as exc:
        message = f"is not valid JSON: {exc.msg} (column {exc.colno})"
        raise _fail(file, exc.lineno, None, message) from exc


def _read_meta(root: Path) -> tuple[DatasetMeta, tuple[Fiducial, ...]]:
    file = "dataset.json"
    data = _read_json(root, file, "the dataset's metadata")
    if not isinstance(data, dict):
        raise _fail(file, 1, None, f"holds {type(data).__name__}, expected a JSON object")

    def get(key: str, check: Any, what: str, default: Any = ...) -> Any:
        if key not in data:
            if default is ...:
                raise _fail(file, getattr(data, "line", 1), key, f"has no {key!r}, expected {what}")
            return default
        value = data[key]
        if not check(value):
            raise _fail(file, _key_line(data, key), key, f"{key} is {value!r}, expected {what}")
        return value

    def is_number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))

    get("format", lambda v: v == FORMAT_NAME, repr(FORMAT_NAME))
    get(
        "version",
        lambda v: v == FORMAT_VERSION and not isinstance(v, bool),
        f"{FORMAT_VERSION} (this reader reads format v{FORMAT_VERSION})",
    )
    name = get("name", lambda v: isinstance(v, str) and bool(v), "a non-empty string")
    rig = get("rig", lambda v: isinstance(v, str), "a string", "")
    description = get("description", lambda v: isinstance(v, str), "a string", "")
    spec_mm = get("spec_mm", lambda v: is_number(v) and v > 0, "a positive number of mm", 10.0)
    # v1.1, optional; checked here, kept with the unknown keys so that it is written back as is
    get(
        "orientation_spec_deg",
        lambda v: is_number(v) and v > 0,
        "a positive number of degrees",
        DEFAULT_ORIENTATION_SPEC_DEG,
    )
    size = get(
        "image_size",
        lambda v: (
            isinstance(v, list)
            and len(v) == 2
            and all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in v)
        ),
        "[samples, lines], two positive integers",
    )
    if "fiducials" not in data:
        raise _fail(
            file, getattr(data, "line", 1), "fiducials", "has no 'fiducials', expected a list"
        )
    fiducials = fiducials_from_json(data["fiducials"], file=file)
    known = (
        "format",
        "version",
        "name",
        "rig",
        "description",
        "spec_mm",
        "image_size",
        "fiducials",
    )
    extra = {k: v for k, v in data.items() if k not in known}
    meta = DatasetMeta(name, rig, description, float(spec_mm), (size[0], size[1]), extra)
    return meta, fiducials


def _line_of_field(tree: object, field_path: str) -> int | None:
    """The line of ``joints[2].a_m`` in a tree from :mod:`._json_lines`, when it is there."""
    node, line = tree, getattr(tree, "line", None)
    for name, index in re.findall(r"(\w+)|\[(\d+)\]", field_path):
        if name and isinstance(node, dict) and name in node:
            line = _key_line(node, name)
            node = node[name]
        elif index and isinstance(node, list) and int(index) < len(node):
            node = node[int(index)]
            line = getattr(node, "line", line)
        else:
            return line
    return line


def _read_arm(root: Path) -> ArmModel:
    file = "arm.json"
    data = _read_json(root, file, "the nominal arm model")
    try:
        return arm_from_dict(data, where=file)
    except KVResError as exc:
        # The arm parser names the field ("arm.json: joints[2].a_m is ..."); add its line.
        message = str(exc)
        match = re.match(r"arm\.json: ([\w.\[\]]+) ", message)
        line = _line_of_field(data, match.group(1)) if match else None
        if line is not None:
            message = message.replace(f"{file}:", f"{file} line {line}:", 1)
        raise DatasetError(message) from exc


def _find_model(folder: Path, side: str) -> tuple[Path | None, str | None]:
    found = [folder / f"{side}{s}" for s in MODEL_SUFFIXES if (folder / f"{side}{s}").is_file()]
    if not found:
        return None, f"has no {side}.cahv, {side}.cahvor or {side}.cahvore"
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        return None, f"has several {side} models ({names}), expected one"
    return found[0], None


def _read_model_file(path: Path, file: str) -> tuple[CameraModel | None, Problem | None]:
    problem = _link_problem(path, file)
    if problem is not None:
        return None, problem
    try:
        text = path.read_bytes().decode("latin-1")
    except OSError as exc:
        return None, Problem(file, None, None, f"cannot be read: {exc.strerror}")
    try:
        return parse_model(text, where=file), None
    except KVResError as exc:
        # The camera reader says "<where> line N: <field> is ..., expected ..."
        match = re.match(rf"{re.escape(file)}(?: line (\d+))?: (.*)", str(exc), re.DOTALL)
        line = int(match.group(1)) if match and match.group(1) else None
        message = match.group(2) if match else str(exc)
        return None, Problem(file, line, None, message)


def _read_model_set(folder: Path, meta: DatasetMeta) -> tuple[ModelSet | None, list[Problem]]:
    """One camera set; any problem leaves the whole set out."""
    rel = f"cameras/{folder.name}"
    models: dict[str, CameraModel] = {}
    problems: list[Problem] = []
    parts = [("left", folder, rel, 1), ("right", folder, rel, 1)]
    if (folder / "half").is_dir():
        parts += [("half_left", folder / "half", f"{rel}/half", 2)]
        parts += [("half_right", folder / "half", f"{rel}/half", 2)]
    for key, where, where_rel, divisor in parts:
        path, error = _find_model(where, key.removeprefix("half_"))
        if path is None:
            problems.append(Problem(where_rel, None, None, f"{error}; model set left out"))
            continue
        file = f"{where_rel}/{path.name}"
        model, problem = _read_model_file(path, file)
        if model is None:
            if problem is not None:
                message = f"{problem.message}; model set left out"
                problems.append(Problem(file, problem.line, problem.field, message))
            continue
        expected = (meta.image_size[0] // divisor, meta.image_size[1] // divisor)
        dims = (model.xdim, model.ydim)
        if dims[0] > 0 and dims[1] > 0 and dims != expected:
            message = (
                f"Dimensions are {dims[0]} {dims[1]}, expected {expected[0]} {expected[1]} "
                "(from image_size in dataset.json); model set left out"
            )
            problems.append(Problem(file, None, "Dimensions", message))
            continue
        models[key] = model
    if problems:
        return None, problems
    model_set = ModelSet(
        folder.name,
        models["left"],
        models["right"],
        models.get("half_left"),
        models.get("half_right"),
    )
    return model_set, []


def _read_model_sets(root: Path, meta: DatasetMeta) -> tuple[dict[str, ModelSet], list[Problem]]:
    cameras = root / "cameras"
    folders = sorted(p for p in cameras.iterdir() if p.is_dir()) if cameras.is_dir() else []
    sets: dict[str, ModelSet] = {}
    problems: list[Problem] = []
    for folder in folders:
        model_set, found = _read_model_set(folder, meta)
        problems += found
        if model_set is not None:
            sets[model_set.name] = model_set
    if not sets:
        why = "; ".join(str(p) for p in problems) or "no set folders"
        raise _fail(
            "cameras",
            None,
            None,
            f"no valid camera model set, expected at least one folder cameras/SET with left and "
            f"right models ({why})",
        )
    return sets, problems


def _csv_lines(data: bytes, file: str) -> tuple[list[str], list[Problem]]:
    """The decoded lines of a CSV file; a line that is not UTF-8 text, holds a NUL or is over
    :data:`MAX_CSV_LINE_BYTES` is a problem and left blank (its row fails, no other)."""
    lines: list[str] = []
    problems: list[Problem] = []
    for number, raw in enumerate(data.splitlines(keepends=True), start=1):
        body = raw.rstrip(b"\r\n")
        message = None
        if len(body) > MAX_CSV_LINE_BYTES:
            message = f"has {len(body)} bytes, expected at most {MAX_CSV_LINE_BYTES} per line"
        elif b"\x00" in body:
            message = f"holds a NUL byte at column {body.index(0) + 1}, expected text"
        else:
            try:
                text = body.decode("utf-8-sig" if number == 1 else "utf-8")
            except UnicodeDecodeError as exc:
                message = (
                    f"is not UTF-8 text: byte {body[exc.start]:#04x} at column {exc.start + 1}"
                )
        if message is not None:
            if number == 1:
                raise _fail(file, 1, None, f"header {message}")
            problems.append(Problem(file, number, None, message))
            text = ""
        lines.append(text + "\n")
    return lines, problems


def _csv_rows(
    path: Path, file: str
) -> tuple[list[str], list[tuple[int, list[str]]], list[Problem]]:
    """Header, (line, fields) of each non-blank row (line: where the row ends), and the lines
    left out. A row the csv module cannot parse is left out too; the header must parse."""
    lines, problems = _csv_lines(_read_bytes(path, file), file)
    reader = csv.reader(lines)
    try:
        header = next(reader, None)
    except csv.Error as exc:
        raise _fail(file, reader.line_num, None, f"is not valid CSV: {exc}") from exc
    if header is None:
        raise _fail(file, 1, None, "is empty, expected a header row")
    rows: list[tuple[int, list[str]]] = []
    while True:
        try:
            row = next(reader, None)
        except csv.Error as exc:
            problems.append(Problem(file, reader.line_num, None, f"is not valid CSV: {exc}"))
            continue
        if row is None:
            break
        if any(cell.strip() for cell in row):
            rows.append((reader.line_num, row))
    header = [h.strip() for h in header]
    for i, name in enumerate(header):
        if name in header[:i]:
            raise _fail(file, 1, name, f"column {name!r} appears twice, expected unique columns")
    return header, rows, problems


def _check_header(file: str, header: Sequence[str], required: Sequence[str]) -> None:
    for name in required:
        if name not in header:
            raise _fail(
                file,
                1,
                name,
                f"header lacks {name!r}, expected the columns {', '.join(required)}",
            )


def _parse_float(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return finite_or_none(value)


def _read_measurements(
    root: Path, fiducial_names: set[str]
) -> tuple[list[tuple[int, Measurement]], list[Problem]]:
    file = "measurements.csv"
    path = root / file
    if not path.is_file():
        return [], []
    try:
        header, rows, problems = _csv_rows(path, file)
        _check_header(file, header, MEASUREMENT_COLUMNS)
    except DatasetError as exc:
        return [], [Problem(file, None, None, f"left out: {exc}")]
    known = (*MEASUREMENT_COLUMNS, "score")
    out: list[tuple[int, Measurement]] = []
    seen: dict[tuple[str, str, str], int] = {}
    for line, row in rows:
        if len(row) != len(header):
            problems.append(
                Problem(file, line, None, f"has {len(row)} fields, expected {len(header)}")
            )
            continue
        cells = dict(zip(header, (c.strip() for c in row), strict=True))
        bad: list[Problem] = []
        if not cells["pose_id"]:
            bad.append(Problem(file, line, "pose_id", "pose_id is empty, expected a pose id"))
        if cells["camera"] not in ("left", "right"):
            bad.append(
                Problem(
                    file,
                    line,
                    "camera",
                    f"camera is {cells['camera']!r}, expected 'left' or 'right'",
                )
            )
        if cells["fiducial"] not in fiducial_names:
            names = ", ".join(sorted(fiducial_names))
            bad.append(
                Problem(
                    file,
                    line,
                    "fiducial",
                    f"fiducial is {cells['fiducial']!r}, expected one of dataset.json's ({names})",
                )
            )
        values: dict[str, float | None] = {}
        for column in ("sample", "line", "score"):
            text = cells.get(column, "")
            values[column] = _parse_float(text) if text else None
            if values[column] is None and (text or column != "score"):
                bad.append(Problem(file, line, column, f"{column} is {text!r}, expected a number"))
        key = (cells["pose_id"], cells["camera"], cells["fiducial"])
        if not bad and key in seen:
            bad.append(
                Problem(
                    file,
                    line,
                    None,
                    f"repeats pose {key[0]!r}, {key[1]}, {key[2]!r} of line {seen[key]}",
                )
            )
        sample, row_line = values["sample"], values["line"]
        if bad or sample is None or row_line is None:
            problems += bad
            continue
        seen[key] = line
        extra = {k: v for k, v in cells.items() if k not in known}
        camera = cast(Camera, key[1])
        out.append(
            (line, Measurement(key[0], camera, key[2], sample, row_line, values["score"], extra))
        )
    return out, problems


@dataclass(frozen=True)
class _ImageLimits:
    """The largest image a pose may have: (samples, lines) at its resolution, and pixels."""

    full_size: tuple[int, int]
    max_pixels: int

    def problem(self, path: Path, resolution: str) -> str | None:
        """What is wrong with the image at ``path`` (read from its header only), or None."""
        try:
            width, height = png_size(path)
        except DatasetError:
            return None  # not a PNG this reader can size: the detector reports it
        w, h = self.full_size
        if resolution == "half":
            w, h = (w + 1) // 2, (h + 1) // 2
        if width * height > self.max_pixels:
            return f"has {width} x {height} pixels, over the limit of {self.max_pixels} pixels"
        if width > w or height > h:
            return f"is {width} x {height} pixels, expected at most {w} x {h} ({resolution})"
        return None


def _image_path(
    root: Path, file: str, line: int, column: str, text: str, measured: bool
) -> tuple[Path | None, Problem | None, bool]:
    """(absolute path or None, problem or None, whether the pose survives)."""
    side = column.removesuffix("_image")
    if not text:
        if measured:
            return None, None, True
        message = f"{column} is empty and measurements.csv has no {side} position for this pose"
        return None, Problem(file, line, column, f"{message}, expected an image path"), False
    rel = Path(text)
    if rel.is_absolute() or ".." in rel.parts:
        message = f"{column} is {text!r}, expected a path relative to the dataset folder"
        return None, Problem(file, line, column, message), False
    path = root / rel
    target = _outside(root, path)
    if target is not None:
        message = (
            f"{column} is {text!r}, a link to {str(target)!r} outside the dataset folder, "
            "expected a file in it"
        )
        return None, Problem(file, line, column, message), False
    if path.is_file():
        return path, None, True
    note = f"; measurements.csv covers the {side} camera" if measured else ""
    message = f"{column} is {text!r}, which does not exist{note}"
    return None, Problem(file, line, column, message), measured


def _read_poses(
    root: Path, n_joints: int, measured: set[tuple[str, Camera]], limits: _ImageLimits
) -> tuple[list[Pose], set[str], list[Problem]]:
    """Poses that could be read, every pose_id seen in the file, and the problems."""
    file = "poses.csv"
    path = root / file
    if not path.is_file():
        raise _fail(file, None, None, f"not found in {root}, expected one row per pose")
    header, rows, problems = _csv_rows(path, file)
    joints = [f"joint{i}" for i in range(1, n_joints + 1)]
    required = ["pose_id", "sol", "resolution", *joints, "left_image", "right_image"]
    _check_header(file, header, required)
    known = {*required, *OPTIONAL_POSE_COLUMNS}
    poses: list[Pose] = []
    seen: dict[str, int] = {}
    mentioned: set[str] = set()  # every pose_id of the file, also of rows left out
    id_column = header.index("pose_id")
    for line, row in rows:
        if id_column < len(row):
            mentioned.add(row[id_column].strip())
        if len(row) != len(header):
            message = f"has {len(row)} fields, expected {len(header)} (one per header column)"
            problems.append(Problem(file, line, None, message))
            continue
        cells = dict(zip(header, row, strict=True))
        pose_id = cells["pose_id"].strip()
        bad: list[Problem] = []
        if not pose_id:
            bad.append(Problem(file, line, "pose_id", "pose_id is empty, expected a unique id"))
        elif pose_id in seen:
            message = f"pose_id is {pose_id!r}, expected a unique id (line {seen[pose_id]} has it)"
            bad.append(Problem(file, line, "pose_id", message))
        else:
            seen[pose_id] = line
        sol, resolution, angles, optional = _pose_fields(file, line, cells, joints, bad)
        images: dict[str, Path | None] = {}
        survives = True
        for column in ("left_image", "right_image"):
            side = column.removesuffix("_image")
            image, problem, ok = _image_path(
                root, file, line, column, cells[column].strip(), (pose_id, side) in measured
            )
            if image is not None and (size := limits.problem(image, resolution)) is not None:
                problem, ok, image = Problem(file, line, column, f"{column} {size}"), False, None
            images[column] = image
            survives = survives and ok
            if problem is not None:
                (bad if not ok else problems).append(problem)
        if bad or not survives or sol is None:
            problems += bad
            continue
        extra = {k: v for k, v in cells.items() if k not in known}
        poses.append(
            Pose(
                pose_id,
                sol,
                cast(Resolution, resolution),
                np.array(angles, dtype=np.float64),
                images["left_image"],
                images["right_image"],
                extra=extra,
                **optional,
            )
        )
    return poses, mentioned, problems


def _pose_fields(
    file: str, line: int, cells: Mapping[str, str], joints: Sequence[str], bad: list[Problem]
) -> tuple[int | None, str, list[float | None], dict[str, Any]]:
    """A row's sol, resolution, joint angles and optional columns; their problems to ``bad``."""
    sol_text = cells["sol"].strip()
    sol = int(sol_text) if sol_text.isascii() and sol_text.isdigit() else None
    if sol is None:
        message = f"sol is {cells['sol']!r}, expected a non-negative integer"
        bad.append(Problem(file, line, "sol", message))
    resolution = cells["resolution"].strip()
    if resolution not in ("full", "half"):
        message = f"resolution is {cells['resolution']!r}, expected 'full' or 'half'"
        bad.append(Problem(file, line, "resolution", message))
    angles = [_parse_float(cells[j]) for j in joints]
    for j, value in zip(joints, angles, strict=True):
        if value is None:
            message = f"{j} is {cells[j]!r}, expected a number in radians"
            bad.append(Problem(file, line, j, message))
    optional: dict[str, Any] = {}
    for column in OPTIONAL_FLOAT_COLUMNS:
        text = cells.get(column, "").strip()
        optional[column] = _parse_float(text) if text else None
        if text and optional[column] is None:
            message = f"{column} is {cells[column]!r}, expected {FLOAT_WHAT[column]}"
            bad.append(Problem(file, line, column, message))
    for column in OPTIONAL_TEXT_COLUMNS:
        optional[column] = cells.get(column, "").strip() or None
    return sol, resolution, angles, optional


def _unknown_files(root: Path, model_sets: Iterable[str]) -> list[Path]:
    """Files outside the format, relative to ``root``; images/ is not searched."""
    out: list[Path] = []
    for folder, dirs, files in os.walk(root):
        here = Path(folder).relative_to(root)
        if here == Path("."):
            dirs[:] = [d for d in dirs if d != "images"]
        for name in files:
            rel = here / name
            parts = rel.parts
            if len(parts) == 1 and name in KNOWN_TOP_FILES:
                continue
            if (
                parts[0] == "cameras"
                and (len(parts) == 3 or (len(parts) == 4 and parts[2] == "half"))
                and parts[1] in model_sets
                and Path(name).stem in ("left", "right")
                and Path(name).suffix in MODEL_SUFFIXES
            ):
                continue
            out.append(rel)
    return sorted(out)


def read_dataset(path: str | PathLike[str], *, max_image_pixels: int = 40_000_000) -> Dataset:
    """Read a dataset folder in format v1.

    Parameters
    ----------
    path : path-like
        The dataset folder.
    max_image_pixels : int
        A pose whose image has more pixels (or more samples or lines than ``image_size`` at
        its resolution) is left out; only the image's header is read.

    Returns
    -------
    Dataset
        With the items that could be read; ``problems`` lists the ones left out.

    Raises
    ------
    DatasetError
        When a required item is missing or malformed: the folder, dataset.json, arm.json, every
        camera set, poses.csv or a required column of its header. The message names the file,
        the line and the field, and what was expected.
    """
    root = Path(path).absolute()
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder, expected a dataset folder (format v1)")
    meta, fiducials = _read_meta(root)
    arm = _read_arm(root)
    model_sets, problems = _read_model_sets(root, meta)
    measured_rows, measurement_problems = _read_measurements(root, {f.name for f in fiducials})
    measured = {(m.pose_id, m.camera) for _, m in measured_rows}
    limits = _ImageLimits(meta.image_size, max_image_pixels)
    poses, pose_ids, pose_problems = _read_poses(root, joint_count(arm), measured, limits)
    problems += pose_problems + measurement_problems
    kept = {p.pose_id for p in poses}
    measurements: list[Measurement] = []
    for line, m in measured_rows:
        if m.pose_id in kept:
            measurements.append(m)
        elif m.pose_id not in pose_ids:
            message = f"pose_id is {m.pose_id!r}, expected a pose_id of poses.csv"
            problems.append(Problem("measurements.csv", line, "pose_id", message))
    truth = root / "truth.json"
    return Dataset(
        path=root,
        meta=meta,
        fiducials=fiducials,
        arm=arm,
        model_sets=model_sets,
        poses=poses,
        measurements=measurements,
        problems=problems,
        truth_path=truth if truth.is_file() else None,
        unknown_files=_unknown_files(root, model_sets),
    )
