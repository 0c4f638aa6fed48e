from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kvres_core.errors import LabelError
from kvres_core.io.pds import load_label, read_image


def _products(reference_dir: Path) -> list[Path]:
    products = sorted((reference_dir / "mer_edr").glob("*.IMG"))
    assert len(products) == 6
    return products


def test_read_image_matches_label_statistics(reference_dir: Path) -> None:
    for product in _products(reference_dir):
        stats = load_label(product)["IMAGE"]
        pixels = read_image(product)
        assert pixels.shape == (1024, 1024)
        assert pixels.dtype == np.uint16
        assert int(pixels.min()) == stats["MINIMUM"], product.name
        assert int(pixels.max()) == stats["MAXIMUM"], product.name
        assert float(np.median(pixels)) == stats["MEDIAN"], product.name
        assert float(pixels.mean()) == pytest.approx(stats["MEAN"], abs=1e-3), product.name
        assert float(pixels.std()) == pytest.approx(stats["STANDARD_DEVIATION"], abs=1e-3)


def test_read_image_truncated_product_names_file(reference_dir: Path, tmp_path: Path) -> None:
    product = _products(reference_dir)[0]
    truncated = tmp_path / product.name
    truncated.write_bytes(product.read_bytes()[:100_000])
    with pytest.raises(LabelError, match=rf"{truncated.name}: IMAGE at byte 40960 needs 2097152"):
        read_image(truncated)


def test_detached_label_has_no_pixels(reference_dir: Path) -> None:
    label = next((reference_dir / "labels").glob("1F*.LBL"))
    with pytest.raises(LabelError, match="truncated product or detached label"):
        read_image(label)


def test_load_label_reads_only_the_label_records(reference_dir: Path) -> None:
    label = load_label(_products(reference_dir)[0])
    assert label["PLANET_DAY_NUMBER"] == 4000
    assert label["INSTRUMENT_ID"] == "FRONT_HAZCAM_LEFT"


def test_load_label_missing_file_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.LBL"
    with pytest.raises(LabelError, match=r"nope\.LBL: cannot read the label"):
        load_label(missing)


def test_load_label_without_end_names_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.LBL"
    path.write_text("PDS_VERSION_ID = PDS3\nFOO = 1\n")
    with pytest.raises(LabelError, match=r"broken\.LBL: no END line"):
        load_label(path)
