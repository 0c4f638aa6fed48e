"""Bad bytes, oversized fields, NUL bytes, links out of the folder and oversized images: each
fails its own row (or pose) with file, line and field named, never the whole import."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kvres_core.errors import DatasetError
from kvres_core.io.dataset import png_size, read_dataset, read_image, write_image
from tests.io.test_dataset import _write


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return _write(tmp_path / "ds")


def _replace_bytes(path: Path, old: bytes, new: bytes) -> None:
    data = path.read_bytes()
    assert old in data
    path.write_bytes(data.replace(old, new, 1))


def _problems(folder: Path) -> tuple[list[str], list[str]]:
    dataset = read_dataset(folder)
    return [p.pose_id for p in dataset.poses], [str(p) for p in dataset.problems]


def test_one_non_utf8_byte_fails_its_row_only(folder: Path) -> None:
    _replace_bytes(folder / "poses.csv", b"n2", b"n\xff")
    column = (folder / "poses.csv").read_bytes().splitlines()[3].index(b"\xff") + 1
    poses, problems = _problems(folder)
    assert poses == ["p0", "p1", "p3"]
    assert problems == [f"poses.csv line 4: is not UTF-8 text: byte 0xff at column {column}"]


def test_a_one_megabyte_field_fails_its_row_only(folder: Path) -> None:
    _replace_bytes(folder / "poses.csv", b"n1", b"n" * 1_000_000)
    poses, problems = _problems(folder)
    assert poses == ["p0", "p2", "p3"]
    assert any(p.startswith("poses.csv line 3: has 1000") for p in problems), problems
    assert any(p.endswith("expected at most 65536 per line") for p in problems)


def test_a_nul_byte_is_refused_not_stored(folder: Path) -> None:
    _replace_bytes(folder / "poses.csv", b"n3", b"n\x003")
    column = (folder / "poses.csv").read_bytes().splitlines()[4].index(b"\x00") + 1
    poses, problems = _problems(folder)
    assert poses == ["p0", "p1", "p2"]
    assert problems == [f"poses.csv line 5: holds a NUL byte at column {column}, expected text"]


def test_bad_bytes_in_the_header_fail_the_file_with_its_line(folder: Path) -> None:
    _replace_bytes(folder / "poses.csv", b"pose_id", b"pose_\xffid")
    with pytest.raises(DatasetError, match=r"^poses.csv line 1: header is not UTF-8 text"):
        read_dataset(folder)


def test_a_non_utf8_json_file_names_its_line(folder: Path) -> None:
    _replace_bytes(folder / "dataset.json", b"test-set", b"test-\xe9set")
    with pytest.raises(DatasetError, match=r"^dataset.json line \d+: is not UTF-8 text: byte 0xe9"):
        read_dataset(folder)


def test_an_image_link_leading_outside_is_refused(folder: Path, tmp_path: Path) -> None:
    secret = write_image(tmp_path / "elsewhere" / "other.png", np.zeros((6, 8), np.uint8))
    image = folder / "images" / "p0_l.png"
    image.unlink()
    image.symlink_to(secret)
    poses, problems = _problems(folder)
    assert "p0" not in poses
    assert (
        f"poses.csv line 2: left_image is 'images/p0_l.png', a link to {str(secret)!r} outside "
        "the dataset folder, expected a file in it"
    ) in problems


def test_a_link_to_a_system_file_is_refused(folder: Path) -> None:
    image = folder / "images" / "p1_r.png"
    image.unlink()
    image.symlink_to("/etc/passwd")
    poses, problems = _problems(folder)
    assert "p1" not in poses
    assert any("a link to '/etc/passwd' outside the dataset folder" in p for p in problems)


def test_a_linked_images_folder_fails_every_pose_in_it(folder: Path, tmp_path: Path) -> None:
    (folder / "images").rename(tmp_path / "moved")
    (folder / "images").symlink_to(tmp_path / "moved")
    poses, problems = _problems(folder)
    assert poses == []
    assert sum("outside the dataset folder" in p for p in problems) == 8


def test_a_linked_required_file_is_refused(folder: Path, tmp_path: Path) -> None:
    (folder / "arm.json").rename(tmp_path / "arm.json")
    (folder / "arm.json").symlink_to(tmp_path / "arm.json")
    with pytest.raises(DatasetError, match=r"^arm.json: is a link to .* outside the dataset"):
        read_dataset(folder)


def test_a_link_inside_the_folder_is_fine(folder: Path) -> None:
    image = folder / "images" / "p0_l.png"
    image.rename(folder / "images" / "real.png")
    image.symlink_to(folder / "images" / "real.png")
    poses, _ = _problems(folder)
    assert "p0" in poses


def test_an_image_larger_than_image_size_fails_its_pose(folder: Path) -> None:
    write_image(folder / "images" / "p2_l.png", np.zeros((1100, 20), np.uint8))
    poses, problems = _problems(folder)
    assert "p2" not in poses
    assert (
        "poses.csv line 4: left_image is 20 x 1100 pixels, expected at most 1024 x 1024 (full)"
        in problems
    )


def test_a_half_resolution_image_is_held_to_half_the_size(folder: Path) -> None:
    write_image(folder / "images" / "p1_l.png", np.zeros((600, 20), np.uint8))
    poses, problems = _problems(folder)
    assert "p1" not in poses
    assert any("expected at most 512 x 512 (half)" in p for p in problems)


def test_the_pixel_limit_is_read_from_the_header(folder: Path) -> None:
    dataset = read_dataset(folder, max_image_pixels=40)
    assert dataset.poses == []
    assert any("has 8 x 6 pixels, over the limit of 40 pixels" in str(p) for p in dataset.problems)


def test_png_size_reads_the_header_only(tmp_path: Path) -> None:
    path = write_image(tmp_path / "a.png", np.zeros((30, 70), np.uint16))
    assert png_size(path) == (70, 30)
    (tmp_path / "b.png").write_bytes(b"not a png at all, really not")
    with pytest.raises(DatasetError, match="not a PNG"):
        png_size(tmp_path / "b.png")


def test_read_image_refuses_a_huge_png_before_decoding(tmp_path: Path) -> None:
    # A forged header claiming 20000 x 20000 pixels; decoding it would need 400 MB.
    path = write_image(tmp_path / "huge.png", np.zeros((2, 2), np.uint8))
    data = bytearray(path.read_bytes())
    data[16:24] = (20000).to_bytes(4, "big") * 2
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="image is 20000 x 20000 pixels, over the limit"):
        read_image(path, max_pixels=40_000_000)
