from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import kvres_core.io.dataset as dataset_module
from kvres_core.arm.kinematics import mer_arm
from kvres_core.camera import CAHV, CAHVORE, half_resolution
from kvres_core.detection.fiducials import mbcp, triad
from kvres_core.errors import DatasetError
from kvres_core.io.dataset import (
    Dataset,
    DatasetMeta,
    Measurement,
    ModelSet,
    Pose,
    Problem,
    copy_unknown_files,
    read_dataset,
    read_image,
    write_dataset,
    write_image,
)

# The MER-1 front hazcam left flight model (reference/README.md); every value fits the
# 9-decimal camera-model file, so models read back identical.
HAZCAM = {
    "c": [0.609331, -0.041064, -0.233849],
    "a": [0.703447, -0.005161, 0.710729],
    "h": [351.362, 452.204, 353.494],
    "v": [35.8065, -1.75143, 682.705],
    "o": [0.704402, -0.006062, 0.709775],
    "r": [3e-06, -0.012015, -0.007525],
    "e": [0.001442, 0.001522, 0.000483],
}
JOINTS = ["joint1", "joint2", "joint3", "joint4", "joint5"]


def _hazcam(c: list[float]) -> CAHVORE:
    v = HAZCAM
    return CAHVORE(c, v["a"], v["h"], v["v"], v["o"], v["r"], v["e"], 3, 0.37, xdim=1024, ydim=1024)


def _model_sets() -> list[ModelSet]:
    left = _hazcam(HAZCAM["c"])
    right = _hazcam([0.609331, 0.058936, -0.233849])
    linear = CAHV(
        [0.609331, -0.041064, -0.233849],
        HAZCAM["a"],
        [1.5, 295.25, 0.75],
        [-0.5, 0.25, 295.125],
        xdim=1024,
        ydim=1024,
    )
    shifted = linear.replace(c=np.array([0.609331, 0.058936, -0.233849]))
    # Explicit half-resolution models (values that fit the file's 9 decimals).
    half_changes = {"h": np.array([0.5, 147.5, 0.25]), "v": np.array([-0.25, 0.125, 147.5])}
    half_left = linear.replace(xdim=512, ydim=512, **half_changes)
    half_right = shifted.replace(xdim=512, ydim=512, **half_changes)
    half = ModelSet("hips", linear, shifted, half_left, half_right)
    return [ModelSet("atlo", left, right), half]


def _poses(root: Path) -> list[Pose]:
    rng = np.random.default_rng(0)
    poses = []
    for i in range(4):
        left = write_image(root / "images" / f"p{i}_l.png", rng.integers(0, 255, (6, 8), np.uint8))
        right = write_image(
            root / "images" / f"p{i}_r.png", rng.integers(0, 4095, (6, 8), dtype=np.uint16)
        )
        poses.append(
            Pose(
                f"p{i}",
                10 * i,
                "full" if i % 2 == 0 else "half",
                np.array([0.1, -0.9 + 0.1 * i, 0.5, 1.5707, -1.5709 + 1e-17]),
                left.absolute(),
                right.absolute(),
                lmst_h=11.5 + i / 3,
                data_set="alpha",
                temperature_c=-20.25 if i else None,
                extra={"note": f"n{i}"},
            )
        )
    return poses


def _write(root: Path, **changes: object) -> Path:
    arguments: dict[str, object] = {
        "meta": DatasetMeta(
            "test-set", "merb", "unit test", 10.0, (1024, 1024), {"origin": {"tool": "x"}}
        ),
        "fiducials": [mbcp()],
        "arm": mer_arm("merb", tool="mb"),
        "model_sets": _model_sets(),
        "poses": _poses(root),
        "measurements": [Measurement("p1", "left", "mbcp", 511.25, 480.125, 0.9)],
    }
    arguments.update(changes)
    return write_dataset(root, **arguments)  # type: ignore[arg-type]


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return _write(tmp_path / "ds")


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert old in text, f"{old!r} not in {path.name}"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def _problems(dataset: Dataset) -> list[str]:
    return [str(p) for p in dataset.problems]


def _raises(folder: Path) -> str:
    with pytest.raises(DatasetError) as info:
        read_dataset(folder)
    return str(info.value)


# --- round trip ----------------------------------------------------------------------------


def test_exported_members_exist() -> None:
    for name in dataset_module.__all__:
        assert hasattr(dataset_module, name), name


def test_round_trip_reads_back_what_was_written(folder: Path) -> None:
    data = read_dataset(folder)
    assert data.problems == []
    assert data.meta.name == "test-set" and data.meta.rig == "merb"
    assert data.meta.spec_mm == 10.0 and data.meta.image_size == (1024, 1024)
    assert data.meta.extra == {"origin": {"tool": "x"}}
    assert data.fiducials == (mbcp(),)
    assert data.arm == mer_arm("merb", tool="mb")
    assert data.poses == _poses(folder)
    assert data.poses[3].joint_angles[4] == -1.5709 + 1e-17
    assert data.poses[0].temperature_c is None
    assert data.poses[2].extra == {"note": "n2"}
    assert data.measurements == [Measurement("p1", "left", "mbcp", 511.25, 480.125, 0.9)]
    assert data.measurements_for("p1") == data.measurements
    assert data.truth_path is None and data.unknown_files == []
    assert list(data.model_sets) == ["atlo", "hips"]
    for written in _model_sets():
        read = data.model_sets[written.name]
        assert (read.left, read.right) == (written.left, written.right)
        assert read.for_resolution("half") == (written.half_left, written.half_right)
        assert read.half_explicit == written.half_explicit


def test_half_models_are_derived_unless_explicit(folder: Path) -> None:
    data = read_dataset(folder)
    atlo, hips = data.model_sets["atlo"], data.model_sets["hips"]
    assert not atlo.half_explicit and hips.half_explicit
    assert not (folder / "cameras/atlo/half").exists()
    assert (folder / "cameras/hips/half/left.cahv").is_file()
    assert atlo.for_resolution("full") == (atlo.left, atlo.right)
    assert atlo.for_resolution("half") == (half_resolution(atlo.left), half_resolution(atlo.right))
    assert atlo.half_left is not None and atlo.half_left.xdim == 512
    with pytest.raises(ValueError, match="resolution must be 'full' or 'half', got 'quarter'"):
        atlo.for_resolution("quarter")


def test_writer_is_deterministic_byte_for_byte(tmp_path: Path, folder: Path) -> None:
    again = _write(tmp_path / "again")
    data = read_dataset(folder)
    rewritten = write_dataset(
        tmp_path / "rewritten",
        meta=data.meta,
        fiducials=data.fiducials,
        arm=data.arm,
        model_sets=data.model_sets,
        poses=[_rebase(p, folder) for p in data.poses],
        measurements=data.measurements,
    )
    for name in ["dataset.json", "arm.json", "poses.csv", "measurements.csv"]:
        assert (again / name).read_bytes() == (folder / name).read_bytes(), name
        assert (rewritten / name).read_bytes() == (folder / name).read_bytes(), name
    for model in (folder / "cameras").rglob("*.cahv*"):
        rel = model.relative_to(folder)
        assert (again / rel).read_bytes() == model.read_bytes()
        assert (rewritten / rel).read_bytes() == model.read_bytes()
    assert (again / "images/p1_r.png").read_bytes() == (folder / "images/p1_r.png").read_bytes()


def _rebase(pose: Pose, old_root: Path) -> Pose:
    """The pose with image paths relative (as a caller copying images would pass them)."""
    import dataclasses

    return dataclasses.replace(
        pose,
        left_image=pose.left_image.relative_to(old_root) if pose.left_image else None,
        right_image=pose.right_image.relative_to(old_root) if pose.right_image else None,
    )


def test_written_files_follow_the_spec_layout(folder: Path) -> None:
    document = json.loads((folder / "dataset.json").read_text())
    assert list(document)[:8] == [
        "format",
        "version",
        "name",
        "rig",
        "description",
        "spec_mm",
        "image_size",
        "fiducials",
    ]
    assert document["format"] == "kvres-dataset" and document["version"] == 1
    header = (folder / "poses.csv").read_text().splitlines()[0]
    assert header == (
        "pose_id,sol,resolution,joint1,joint2,joint3,joint4,joint5,left_image,right_image,"
        "lmst_h,data_set,temperature_c,note"
    )
    row = (folder / "poses.csv").read_text().splitlines()[2]
    assert row.split(",")[8:10] == ["images/p1_l.png", "images/p1_r.png"]
    assert (folder / "cameras/atlo/left.cahvore").is_file()


def test_writer_rejects_bad_arguments(tmp_path: Path) -> None:
    pose = Pose("x", 1, "full", np.zeros(3))
    with pytest.raises(ValueError, match=r"pose 'x': joint_angles must have shape \(5,\)"):
        _write(tmp_path / "a", poses=[pose])
    outside = Pose("y", 1, "full", np.zeros(5), left_image=tmp_path / "elsewhere.png")
    with pytest.raises(ValueError, match="outside the dataset folder"):
        _write(tmp_path / "b", poses=[outside])
    with pytest.raises(ValueError, match="model_sets must hold at least one ModelSet"):
        _write(tmp_path / "c", model_sets=[])


# --- required items raise, naming file, line and field ------------------------------------


def test_missing_dataset_json_raises(folder: Path) -> None:
    (folder / "dataset.json").unlink()
    assert _raises(folder).startswith("dataset.json: not found in ")


def test_invalid_json_names_the_line(folder: Path) -> None:
    _edit(folder / "dataset.json", '"rig": "merb",', '"rig": "merb"')
    assert _raises(folder) == (
        "dataset.json line 6: is not valid JSON: Expecting ',' delimiter (column 3)"
    )


def test_wrong_version_names_line_and_field(folder: Path) -> None:
    _edit(folder / "dataset.json", '"version": 1', '"version": 2')
    assert _raises(folder) == (
        "dataset.json line 3: version is 2, expected 1 (this reader reads format v1)"
    )


def test_bad_image_size_and_missing_key(folder: Path) -> None:
    path = folder / "dataset.json"
    text = path.read_text()
    _edit(path, '"spec_mm": 10.0', '"spec_mm": -1')
    assert _raises(folder) == "dataset.json line 7: spec_mm is -1, expected a positive number of mm"
    path.write_text(text)
    document = json.loads(text)
    del document["image_size"]
    path.write_text(json.dumps(document, indent=2))
    assert _raises(folder) == (
        "dataset.json line 1: has no 'image_size', expected [samples, lines], two positive integers"
    )


def test_bad_fiducial_names_line_and_field(folder: Path) -> None:
    _edit(folder / "dataset.json", '"polarity": -1', '"polarity": "dark"')
    message = _raises(folder)
    assert message.startswith("dataset.json line ")
    line = int(message.split()[2].rstrip(":"))
    assert '"polarity": "dark"' in (folder / "dataset.json").read_text().splitlines()[line - 1]
    assert message.endswith("fiducials[0].rings[1].polarity is 'dark', expected 1 or -1")


def test_arm_json_missing_or_malformed(folder: Path) -> None:
    path = folder / "arm.json"
    text = path.read_text()
    document = json.loads(text)
    document["joints"][2]["a_m"] = "long"
    path.write_text(json.dumps(document, indent=2))
    message = _raises(folder)
    line = int(message.split()[2].rstrip(":"))
    assert message.startswith("arm.json line ")
    assert message.endswith("joints[2].a_m is 'long', expected a number in metres")
    assert '"a_m": "long"' in path.read_text().splitlines()[line - 1]
    path.unlink()
    assert _raises(folder).startswith("arm.json: not found in ")


def test_no_valid_camera_set_raises(folder: Path) -> None:
    for model in (folder / "cameras").rglob("left.*"):
        model.unlink()
    message = _raises(folder)
    assert message.startswith("cameras: no valid camera model set, expected at least one folder")
    assert "cameras/atlo: has no left.cahv, left.cahvor or left.cahvore" in message


def test_poses_csv_missing_or_header_lacking_a_column(folder: Path) -> None:
    path = folder / "poses.csv"
    _edit(path, "joint3,", "joint_3,")
    assert _raises(folder) == (
        "poses.csv line 1: header lacks 'joint3', expected the columns pose_id, sol, "
        "resolution, joint1, joint2, joint3, joint4, joint5, left_image, right_image"
    )
    path.unlink()
    assert _raises(folder).startswith("poses.csv: not found in ")


# --- bad items become problems; the rest is read -------------------------------------------


def _pose_line(folder: Path, pose_id: str) -> int:
    lines = (folder / "poses.csv").read_text().splitlines()
    return next(i + 1 for i, line in enumerate(lines) if line.startswith(pose_id + ","))


def _set_cell(folder: Path, pose_id: str, column: str, value: str) -> int:
    path = folder / "poses.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    line = _pose_line(folder, pose_id)
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return line


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("joint3", "abc", "joint3 is 'abc', expected a number in radians"),
        ("joint1", "nan", "joint1 is 'nan', expected a number in radians"),
        ("resolution", "quarter", "resolution is 'quarter', expected 'full' or 'half'"),
        ("sol", "12.5", "sol is '12.5', expected a non-negative integer"),
        ("sol", "-3", "sol is '-3', expected a non-negative integer"),
        ("temperature_c", "warm", "temperature_c is 'warm', expected a number in degrees Celsius"),
        ("pose_id", "p0", "pose_id is 'p0', expected a unique id (line 2 has it)"),
    ],
)
def test_bad_pose_row_is_a_problem(folder: Path, column: str, value: str, message: str) -> None:
    line = _set_cell(folder, "p2", column, value)
    data = read_dataset(folder)
    assert [(p.file, p.line, p.field) for p in data.problems] == [("poses.csv", line, column)]
    assert _problems(data) == [f"poses.csv line {line}: {message}"]
    assert [p.pose_id for p in data.poses] == ["p0", "p1", "p3"]


def test_wrong_column_count_is_a_problem(folder: Path) -> None:
    path = folder / "poses.csv"
    line = _pose_line(folder, "p1")
    lines = path.read_text().splitlines()
    lines[line - 1] += ",surplus"
    path.write_text("\n".join(lines) + "\n")
    data = read_dataset(folder)
    assert _problems(data) == [
        f"poses.csv line {line}: has 15 fields, expected 14 (one per header column)"
    ]
    assert [p.pose_id for p in data.poses] == ["p0", "p2", "p3"]
    # The pose's measurement goes with it, silently: its pose already has a problem.
    assert data.measurements == []


def test_missing_image_fails_the_pose_unless_measured(folder: Path) -> None:
    (folder / "images/p2_r.png").unlink()
    (folder / "images/p1_l.png").unlink()
    data = read_dataset(folder)
    assert _problems(data) == [
        f"poses.csv line {_pose_line(folder, 'p1')}: left_image is 'images/p1_l.png', "
        "which does not exist; measurements.csv covers the left camera",
        f"poses.csv line {_pose_line(folder, 'p2')}: right_image is 'images/p2_r.png', "
        "which does not exist",
    ]
    assert [p.pose_id for p in data.poses] == ["p0", "p1", "p3"]
    assert data.poses[1].left_image is None and data.poses[1].right_image is not None


def test_empty_image_needs_a_measurement(folder: Path) -> None:
    line_p1 = _set_cell(folder, "p1", "left_image", "")
    line_p3 = _set_cell(folder, "p3", "right_image", "")
    data = read_dataset(folder)
    assert _problems(data) == [
        f"poses.csv line {line_p3}: right_image is empty and measurements.csv has no right "
        "position for this pose, expected an image path"
    ]
    assert data.poses[1].pose_id == "p1" and data.poses[1].left_image is None
    assert line_p1 != line_p3


def test_image_path_must_stay_inside_the_dataset(folder: Path) -> None:
    line = _set_cell(folder, "p0", "left_image", "../outside.png")
    data = read_dataset(folder)
    assert _problems(data) == [
        f"poses.csv line {line}: left_image is '../outside.png', expected a path relative "
        "to the dataset folder"
    ]


def test_one_broken_camera_set_is_a_problem(folder: Path) -> None:
    _edit(folder / "cameras/hips/right.cahv", "C = ", "C = x")
    data = read_dataset(folder)
    assert list(data.model_sets) == ["atlo"]
    (problem,) = data.problems
    assert (problem.file, problem.line) == ("cameras/hips/right.cahv", 7)
    assert str(problem) == (
        "cameras/hips/right.cahv line 7: C[0] is 'x', expected a number; model set left out"
    )


def test_camera_dimensions_must_match_image_size(folder: Path) -> None:
    _edit(folder / "cameras/atlo/left.cahvore", "Dimensions = 1024 1024", "Dimensions = 512 512")
    _edit(folder / "cameras/hips/half/left.cahv", "Dimensions = 512 512", "Dimensions = 1024 1024")
    with pytest.raises(DatasetError) as info:
        read_dataset(folder)
    message = str(info.value)
    assert (
        "cameras/atlo/left.cahvore: Dimensions are 512 512, expected 1024 1024 "
        "(from image_size in dataset.json); model set left out"
    ) in message
    assert "cameras/hips/half/left.cahv: Dimensions are 1024 1024, expected 512 512" in message


def test_ambiguous_model_files_are_a_problem(folder: Path) -> None:
    (folder / "cameras/hips/left.cahvor").write_text("", encoding="utf-8")
    data = read_dataset(folder)
    assert _problems(data) == [
        "cameras/hips: has several left models (left.cahv, left.cahvor), expected one; "
        "model set left out"
    ]


def test_bad_measurement_rows_are_problems(folder: Path) -> None:
    path = folder / "measurements.csv"
    with path.open("a", encoding="utf-8") as handle:
        handle.write("p0,middle,mbcp,1.0,2.0,\n")  # line 3
        handle.write("p0,left,plate,1.0,2.0,\n")  # line 4
        handle.write("p0,left,mbcp,abc,2.0,\n")  # line 5
        handle.write("ghost,left,mbcp,1.0,2.0,\n")  # line 6
        handle.write("p1,left,mbcp,1.0,2.0,\n")  # line 7: repeats line 2
        handle.write("p3,right,mbcp,1.0,2.0,\n")  # line 8: fine, no score
    data = read_dataset(folder)
    assert _problems(data) == [
        "measurements.csv line 3: camera is 'middle', expected 'left' or 'right'",
        "measurements.csv line 4: fiducial is 'plate', expected one of dataset.json's (mbcp)",
        "measurements.csv line 5: sample is 'abc', expected a number",
        "measurements.csv line 7: repeats pose 'p1', left, 'mbcp' of line 2",
        "measurements.csv line 6: pose_id is 'ghost', expected a pose_id of poses.csv",
    ]
    assert [(m.pose_id, m.camera, m.score) for m in data.measurements] == [
        ("p1", "left", 0.9),
        ("p3", "right", None),
    ]


def test_measurements_header_lacking_a_column_leaves_the_file_out(folder: Path) -> None:
    _edit(folder / "measurements.csv", "sample,", "samp,")
    data = read_dataset(folder)
    assert _problems(data) == [
        "measurements.csv: left out: measurements.csv line 1: header lacks 'sample', expected "
        "the columns pose_id, camera, fiducial, sample, line"
    ]
    assert data.measurements == []


# --- unknown items, truth ------------------------------------------------------------------


def test_unknown_files_and_columns_are_kept_for_export(tmp_path: Path, folder: Path) -> None:
    (folder / "notes.txt").write_text("hello", encoding="utf-8")
    (folder / "extra").mkdir()
    (folder / "extra/log.json").write_text("{}", encoding="utf-8")
    (folder / "cameras/atlo/readme.md").write_text("set notes", encoding="utf-8")
    (folder / "truth.json").write_text("not even json", encoding="utf-8")
    data = read_dataset(folder)
    assert data.problems == []
    assert data.truth_path == folder.absolute() / "truth.json"
    assert data.unknown_files == [
        Path("cameras/atlo/readme.md"),
        Path("extra/log.json"),
        Path("notes.txt"),
    ]
    copied = copy_unknown_files(data, tmp_path / "export")
    assert copied == data.unknown_files
    assert (tmp_path / "export/extra/log.json").read_text() == "{}"
    assert data.poses[0].extra == {"note": "n0"}


def test_truth_is_written_when_given(tmp_path: Path) -> None:
    root = _write(tmp_path / "sim", truth={"effects": [], "seed": 3})
    assert json.loads((root / "truth.json").read_text()) == {"effects": [], "seed": 3}
    assert read_dataset(root).truth_path == root / "truth.json"


def test_lab_triad_dataset_round_trips(tmp_path: Path) -> None:
    fids = list(triad())
    root = _write(tmp_path / "lab", fiducials=fids, measurements=None)
    data = read_dataset(root)
    assert list(data.fiducials) == fids
    assert data.fiducial("triad2") == fids[1]
    assert not (root / "measurements.csv").exists()


def test_problem_reads_as_file_line_message() -> None:
    assert str(Problem("poses.csv", 17, "joint3", "joint3 is 'abc'")) == (
        "poses.csv line 17: joint3 is 'abc'"
    )
    assert str(Problem("cameras/x", None, None, "has no left")) == "cameras/x: has no left"


# --- images --------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_images_round_trip_deterministically(tmp_path: Path, dtype: type) -> None:
    rng = np.random.default_rng(1)
    image = rng.integers(0, np.iinfo(dtype).max, (20, 30), dtype=dtype)
    first = write_image(tmp_path / "a" / "x.png", image)
    second = write_image(tmp_path / "b.png", image)
    back = read_image(first)
    assert back.dtype == dtype and back.shape == (20, 30)
    np.testing.assert_array_equal(back, image)
    assert first.read_bytes() == second.read_bytes()


def test_read_image_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"missing\.png: image not found"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"junk\.png: cannot decode the image"):
        read_image(tmp_path / "junk.png")
    cv2.imwrite(str(tmp_path / "colour.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(DatasetError, match=r"colour\.png: image has shape \(4, 4, 3\)"):
        read_image(tmp_path / "colour.png")


def test_write_image_rejects_bad_arrays(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="array must be a 2-D uint8 or uint16 image"):
        write_image(tmp_path / "f.png", np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match=r"path must end in \.png"):
        write_image(tmp_path / "f.tif", np.zeros((4, 4), np.uint8))


def test_image_paths_relative_to_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    image = write_image(Path("rel") / "images" / "a.png", np.zeros((2, 2), np.uint8))
    pose = Pose("a", 0, "full", np.zeros(5), image, Path("images/a.png"))
    root = _write(Path("rel"), poses=[pose], measurements=None)
    assert (root / "poses.csv").read_text().splitlines()[1].endswith(",images/a.png,images/a.png")
    assert read_dataset("rel").poses[0].left_image == tmp_path / "rel/images/a.png"
