"""Mars 2020 PDS4 labels (``kvres_core.io.pds4``) on the real Navcam label of ../shared."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import kvres_core.io.pds4 as pds4_module
from kvres_core.arm.kinematics import gravity_vector, mer_arm
from kvres_core.camera import CAHVORE
from kvres_core.errors import LabelError
from kvres_core.io.pds4 import is_pds4_label, read_pds4_image, read_pds4_label
from tests.pds4_products import real_label, write_product


@pytest.fixture(scope="module")
def label(reference_dir: Path) -> pds4_module.Pds4Label:
    return read_pds4_label(real_label(reference_dir))


def test_public_api_is_exported() -> None:
    for name in pds4_module.__all__:
        assert hasattr(pds4_module, name), name


def test_camera_model_projects_as_the_model_written_by_hand_from_the_label(
    label: pds4_module.Pds4Label,
) -> None:
    # geom:CAHVORE_Model of the label, typed in by hand
    by_hand = CAHVORE(
        c=[0.955584, 0.764515, -1.95254],
        a=[-0.35631, 0.916392, 0.182443],
        h=[-3229.43, 141.993, 229.563],
        v=[-168.067, 400.716, 3088.89],
        o=[-0.357624, 0.915861, 0.182539],
        r=[1.736e-06, 0.0501396, -0.0171254],
        e=[-8.0e-09, 1.0e-08, -2.9e-08],
        mtype=2,
        mparm=0.0,
        xdim=1296,
        ydim=976,
    )
    model = label.camera_model
    assert isinstance(model, CAHVORE)
    assert (model.mtype, model.mparm, model.xdim, model.ydim) == (2, 0.0, 1296, 976)
    a = np.array([-0.35631, 0.916392, 0.182443])
    side = np.cross(a, [0.0, 0.0, 1.0])
    points = np.array(
        [by_hand.c + r * (a + t * side) for r in (0.5, 2.0, 8.0) for t in (-0.2, 0, 0.3)]
    )
    expected, _ = by_hand.project(points)
    assert np.all(np.isfinite(expected))
    uv, _ = model.project(points)
    np.testing.assert_allclose(uv, expected, rtol=0, atol=1e-9)
    assert label.model_frame == "ROVER_NAV_FRAME(30,1344,4)"
    assert label.model_interpolation == ("Temperature", -19.6144)


def test_arm_angles_are_the_labels_hall_sensor_and_resolver_values(
    label: pds4_module.Pds4Label, reference_dir: Path
) -> None:
    hall = (1.57291, -0.286141, -2.81939, 3.11068, 4.86046)
    resolver = (1.57228, -0.285633, -2.82144, 3.11019, 4.86115)
    assert label.hall_angles_rad == hall and label.resolver_angles_rad == resolver
    assert label.joint_angles_rad == hall and label.sensor == "hall"
    by_resolver = read_pds4_label(real_label(reference_dir), sensor="resolver")
    assert by_resolver.joint_angles_rad == resolver and by_resolver.hall_angles_rad == hall
    assert label.selected_instrument == "DOCKING POST"


def test_temperatures_sol_and_local_times_read_to_the_labels_values(
    label: pds4_module.Pds4Label,
) -> None:
    assert label.camera_temperature_c == -19.6144  # NAVCAM_LEFT_CAL, the model's temperature
    assert label.joint_temperatures_c == (
        ("AZIMUTH JOINT", -38.4707),
        ("ELEVATION JOINT", -36.5302),
        ("ELBOW JOINT", -30.082),
        ("WRIST JOINT", -32.7637),
        ("TURRET JOINT", -44.572),
    )
    assert label.sol == 629
    assert label.lmst_h == pytest.approx(13 + 21 / 60 + 49.137 / 3600, abs=1e-12)
    assert label.ltst_h == pytest.approx(12 + 33 / 60 + 33 / 3600, abs=1e-12)
    assert (label.product_id, label.host) == (
        "NLF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01",
        "Mars2020",
    )
    assert (label.instrument_id, label.eye) == ("NAVCAM_LEFT", "left")
    assert label.image_size == (1296, 976)


def test_attitude_reproduces_the_labels_gravity_direction(label: pds4_module.Pds4Label) -> None:
    g = np.array([-0.08021072911388244, -0.06839581830437126, 0.9944286052671126])
    assert label.gravity_unit == tuple(g)
    assert label.attitude_rad is not None
    back = gravity_vector(mer_arm("merb"), np.array(label.attitude_rad))
    np.testing.assert_allclose(back / np.linalg.norm(back), g / np.linalg.norm(g), atol=1e-12)
    assert math.degrees(label.attitude_rad[1]) == pytest.approx(4.60, abs=0.01)


def test_image_is_read_where_the_label_puts_it(reference_dir: Path, tmp_path: Path) -> None:
    path, pixels = write_product(reference_dir, tmp_path, lines=5, samples=7, offset=100)
    assert is_pds4_label(path) and not is_pds4_label(path.with_suffix(".IMG"))
    image = read_pds4_image(path)
    assert image.shape == (5, 7) and image.dtype == np.uint8
    np.testing.assert_array_equal(image, np.rint(pixels.mean(axis=0)).astype(np.uint8))
    path.with_suffix(".IMG").write_bytes(b"\0" * 120)
    with pytest.raises(LabelError, match=r"needs 105 bytes, the file has 20 there"):
        read_pds4_image(path)


def test_bad_xml_names_the_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text('<?xml version="1.0"?>\n<Product_Observational>\n<a></b>\n')
    with pytest.raises(LabelError, match=r"bad.xml line 3: not well-formed XML"):
        read_pds4_label(bad)
    other = tmp_path / "other.xml"
    other.write_text("<html/>")
    with pytest.raises(LabelError, match=r"other.xml: root element is 'html', expected a PDS4"):
        read_pds4_label(other)


def test_malformed_model_field_is_named(reference_dir: Path, tmp_path: Path) -> None:
    text = real_label(reference_dir).read_text(encoding="utf-8")
    text = text.replace(
        '<geom:x_position unit="m">0.955584</geom:x_position>',
        '<geom:x_position unit="m">abc</geom:x_position>',
    )
    path = tmp_path / "broken.xml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(
        LabelError,
        match=r"broken.xml: geom:Vector_Center/geom:x_position is 'abc', expected a number",
    ):
        read_pds4_label(path)
