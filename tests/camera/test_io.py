"""Camera-model files as cmod_read / cmod_write handle them, and models from PDS3 labels."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from kvres_core.camera import (
    CAHV,
    CAHVOR,
    CAHVORE,
    format_model,
    parse_model,
    read_model,
    write_model,
)
from kvres_core.errors import CameraModelError
from kvres_core.io.camera_label import from_pds_label
from kvres_core.io.pds import load_label

from .vectors import load_vectors, model_of

EXAMPLES = ["model_example.cahv", "model_example.cahvor", "model_example.cahvore"]
INTERNAL_PREFIXES = ("Hs    =", "Hc    =", "Vs    =", "Vc    =", "Theta =")


def _comment(text: str) -> str:
    first = text.splitlines()[0]
    assert first.startswith("# ")
    return first[2:]


@pytest.mark.parametrize("name", EXAMPLES)
def test_read_example_gives_the_reference_model(reference_dir: Path, name: str) -> None:
    entries = [e for e in load_vectors(reference_dir).values() if e.get("example_file") == name]
    assert len(entries) == 1
    assert read_model(reference_dir / name) == model_of(entries[0])


@pytest.mark.parametrize("name", ["model_example.cahvor", "model_example.cahvore"])
def test_write_reproduces_example_byte_for_byte(
    reference_dir: Path, tmp_path: Path, name: str
) -> None:
    original = (reference_dir / name).read_bytes()
    out = tmp_path / name
    write_model(read_model(reference_dir / name), out, comment=_comment(original.decode()))
    assert out.read_bytes() == original


def test_write_reproduces_cahv_example_apart_from_rounded_internals(
    reference_dir: Path, tmp_path: Path
) -> None:
    # README caveat 7: cmod wrote Hs..Theta before its vectors were rounded to 9 decimals
    original = (reference_dir / "model_example.cahv").read_text().splitlines()
    out = tmp_path / "m.cahv"
    write_model(read_model(reference_dir / "model_example.cahv"), out, comment=original[0][2:])
    written = out.read_text().splitlines()
    assert len(written) == len(original)
    for want, got in zip(original, written, strict=True):
        if want.startswith(INTERNAL_PREFIXES):
            assert got[:8] == want[:8]
            assert float(got[8:].split()[0]) == pytest.approx(float(want[8:].split()[0]), abs=1e-6)
        else:
            assert got == want


@pytest.mark.parametrize("name", EXAMPLES)
def test_write_then_read_returns_the_model(reference_dir: Path, tmp_path: Path, name: str) -> None:
    model = read_model(reference_dir / name)
    write_model(model, tmp_path / name, comment="round trip")
    assert read_model(tmp_path / name) == model


def test_covariance_block_has_one_row_and_column_per_parameter() -> None:
    rows = {}
    for model in (
        CAHV([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0]),
        CAHVOR([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]),
        CAHVORE([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0], [0, 0, 0], 2),
    ):
        lines = format_model(model).splitlines()
        start = lines.index("S =") + 1
        block = lines[start : lines.index("", start)]
        rows[type(model).__name__] = (len(block), {len(line.split()) for line in block})
    assert rows == {"CAHV": (12, {12}), "CAHVOR": (18, {18}), "CAHVORE": (21, {21})}


def test_cahv_without_dimensions_has_unknown_size_and_writes_none() -> None:
    model = CAHV([0, 0, 0], [0, 0, 1], [100, 0, 50], [0, 100, 40])
    text = format_model(model, comment="no size")
    assert "Dimensions" not in text
    again = parse_model(text)
    assert (again.xdim, again.ydim) == (-1, -1)
    assert again == model


@pytest.mark.parametrize(
    ("mtype", "mparm", "line"),
    [
        (1, 0.0, "Model = CAHVORE1 = perspective, distortion, pupil"),
        (2, 0.0, "Model = CAHVORE2 = fish-eye"),
        (3, -0.25, "Model = CAHVORE3,-0.25 = general"),
    ],
)
def test_cahvore_model_line_carries_type_and_linearity(
    reference_dir: Path, mtype: int, mparm: float, line: str
) -> None:
    model = read_model(reference_dir / "model_example.cahvore")
    assert isinstance(model, CAHVORE)
    variant = model.replace(mtype=mtype, mparm=mparm)
    text = format_model(variant)
    assert text.splitlines()[2] == line
    assert parse_model(text) == variant


def test_class_is_decided_by_keys_not_by_model_line(reference_dir: Path) -> None:
    text = (reference_dir / "model_example.cahvor").read_text()
    relabelled = text.replace("Model = CAHVOR = perspective, distortion", "Model = CAHV")
    assert isinstance(parse_model(relabelled), CAHVOR)


def _edit(reference_dir: Path, tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (reference_dir / name).read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def test_truncated_file_names_file_line_and_number_expected(
    reference_dir: Path, tmp_path: Path
) -> None:
    text = (reference_dir / "model_example.cahvore").read_text()
    path = tmp_path / "cut.cahvore"
    path.write_text(text[: text.index("E =") + len("E =      0.001442000")])
    with pytest.raises(CameraModelError) as err:
        read_model(path)
    assert str(err.value) == f"{path} line 13: E[1] is the end of the file, expected a number"


def test_non_number_names_file_line_and_field(reference_dir: Path, tmp_path: Path) -> None:
    path = _edit(reference_dir, tmp_path, "model_example.cahvor", "452.204000000", "abc")
    with pytest.raises(CameraModelError) as err:
        read_model(path)
    assert str(err.value) == f"{path} line 9: H[1] is 'abc', expected a number"


def test_missing_r_of_cahvor_is_named(reference_dir: Path, tmp_path: Path) -> None:
    path = _edit(reference_dir, tmp_path, "model_example.cahvor", "\nR =", "\nQ =")
    with pytest.raises(CameraModelError, match=r"no 'R =' line found .* expected an R vector"):
        read_model(path)


def test_key_with_other_spacing_is_not_found(reference_dir: Path, tmp_path: Path) -> None:
    path = _edit(reference_dir, tmp_path, "model_example.cahv", "\nV =", "\nV  =")
    with pytest.raises(CameraModelError, match=re.escape(f"{path}: no 'V =' line found")):
        read_model(path)


def test_cahvore_needs_dimensions(reference_dir: Path, tmp_path: Path) -> None:
    path = _edit(reference_dir, tmp_path, "model_example.cahvore", "Dimensions =", "Size =")
    with pytest.raises(CameraModelError, match=r"no 'Dimensions =' line found"):
        read_model(path)


def test_cahvore_unknown_type_is_refused(reference_dir: Path, tmp_path: Path) -> None:
    path = _edit(reference_dir, tmp_path, "model_example.cahvore", "CAHVORE3,0.37", "CAHVORE5")
    with pytest.raises(CameraModelError) as err:
        read_model(path)
    assert str(err.value) == (
        f"{path} line 3: model type CAHVORE5, expected CAHVORE1, CAHVORE2 or CAHVORE3"
    )


def test_cahvore_type_without_linearity_has_p_zero(reference_dir: Path, tmp_path: Path) -> None:
    path = _edit(reference_dir, tmp_path, "model_example.cahvore", "CAHVORE3,0.37", "CAHVORE2")
    model = read_model(path)
    assert isinstance(model, CAHVORE)
    assert (model.mtype, model.mparm) == (2, 0.0)


def test_missing_file_is_a_camera_model_error(tmp_path: Path) -> None:
    with pytest.raises(CameraModelError, match=r"nothing\.cahv: cannot read"):
        read_model(tmp_path / "nothing.cahv")


def test_comment_that_looks_like_a_key_is_refused() -> None:
    model = CAHV([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0])
    with pytest.raises(ValueError, match=r"comment must not contain 'V ='"):
        format_model(model, comment="left camera, V = 3")
    with pytest.raises(ValueError, match=r"comment must be a single line"):
        format_model(model, comment="two\nlines")


# --- PDS3 labels --------------------------------------------------------------------------

_COMPONENT = re.compile(r"MODEL_COMPONENT_(\d)\s*=\s*\(?([^)\r\n]*)\)?")
_TYPE = re.compile(r"MODEL_TYPE\s*=\s*(\w+)")


def _label_values(path: Path) -> tuple[str, dict[int, list[float]]]:
    """MODEL_TYPE and MODEL_COMPONENT_n straight from the label text (not through pvl)."""
    head = path.read_bytes()[:200_000].decode("latin-1")
    head = head[: re.search(r"^\s*END\s*$", head, re.MULTILINE).end()]
    group = head[head.index("GROUP                             = GEOMETRIC_CAMERA_MODEL") :]
    group = group[: group.index("END_GROUP")]
    values = {int(n): [float(x) for x in body.split(",")] for n, body in _COMPONENT.findall(group)}
    return _TYPE.search(group).group(1), values


def _label_paths(reference_dir: Path) -> list[Path]:
    labels = sorted((reference_dir / "labels").glob("*.LBL"))
    products = sorted((reference_dir / "mer_edr").glob("*.IMG"))
    assert len(labels) == 10
    assert len(products) == 6
    return labels + products


def test_every_reference_label_gives_its_model(reference_dir: Path) -> None:
    classes = {"CAHV": CAHV, "CAHVOR": CAHVOR, "CAHVORE": CAHVORE}
    for path in _label_paths(reference_dir):
        mtype, values = _label_values(path)
        model = from_pds_label(path)
        assert type(model) is classes[mtype], path.name
        assert (model.xdim, model.ydim) == (1024, 1024), path.name
        names = ["c", "a", "h", "v", "o", "r", "e"][: len(model.vector_fields)]
        for index, name in enumerate(names, start=1):
            assert getattr(model, name).tolist() == values[index], (path.name, name)
        if isinstance(model, CAHVORE):
            assert (float(model.mtype), model.mparm) == (values[8][0], values[9][0]), path.name


def test_label_as_text_or_parsed_gives_the_same_model(reference_dir: Path) -> None:
    path = reference_dir / "labels" / "1N491020376ILFCNY9P0706L0M1.LBL"
    text = path.read_bytes().decode("latin-1")
    model = from_pds_label(path)
    assert from_pds_label(text) == model
    assert from_pds_label(load_label(path)) == model
    assert isinstance(model, CAHVOR)
    np.testing.assert_array_equal(model.r, [0.00096, -0.002183, 0.018547])


def test_label_without_camera_model_names_file_and_group(
    reference_dir: Path, tmp_path: Path
) -> None:
    text = (reference_dir / "labels" / "1F483288473EFFCMUFP1214L0M1.LBL").read_text("latin-1")
    start = text.index("GROUP                             = GEOMETRIC_CAMERA_MODEL")
    end = text.index("END_GROUP                         = GEOMETRIC_CAMERA_MODEL")
    path = tmp_path / "no_model.LBL"
    after = text.index("\n", end) + 1
    path.write_text(text[:start] + text[after:], "latin-1")
    with pytest.raises(CameraModelError) as err:
        from_pds_label(path)
    assert str(err.value) == (
        f"{path}: no GEOMETRIC_CAMERA_MODEL group in the label, expected a camera model"
    )


def test_label_with_missing_component_names_it() -> None:
    text = (
        "PDS_VERSION_ID = PDS3\nGROUP = GEOMETRIC_CAMERA_MODEL\n MODEL_TYPE = CAHVOR\n"
        " MODEL_COMPONENT_1 = (0,0,0)\n MODEL_COMPONENT_2 = (0,0,1)\n"
        " MODEL_COMPONENT_3 = (1,0,0)\n MODEL_COMPONENT_4 = (0,1,0)\n"
        " MODEL_COMPONENT_5 = (0,0,1)\nEND_GROUP = GEOMETRIC_CAMERA_MODEL\nEND\n"
    )
    with pytest.raises(CameraModelError) as err:
        from_pds_label(text)
    assert str(err.value) == (
        "<label text>: GEOMETRIC_CAMERA_MODEL has no MODEL_COMPONENT_6, expected a 3-vector"
    )
    assert from_pds_label(text.replace(" MODEL_TYPE = CAHVOR", " MODEL_TYPE = CAHV")).xdim == -1
