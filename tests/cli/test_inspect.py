from __future__ import annotations

import io
import re
from pathlib import Path

from app.cli import main
from app.cli.inspect import inspect_products


def test_inspect_reference_products_reports_sag_explaining_fsw_positions(
    reference_dir: Path,
) -> None:
    out = io.StringIO()
    status = inspect_products([str(reference_dir / "mer_edr")], out=out)
    text = out.getvalue()
    assert status == 0
    assert text.count("FRONT_HAZCAM_LEFT") == 6
    assert "CAHVORE T=3 P=0.37, 1024x1024" in text
    assert "DN 5..4046" in text  # pixels of 1F483288473 as its label's MINIMUM/MAXIMUM
    match = re.search(r"rigid FK RMS ([\d.]+) mm .* with gravity sag RMS ([\d.]+) mm", text)
    assert match is not None, text
    rigid_rms, sag_rms = float(match[1]), float(match[2])
    assert 7.5 < rigid_rms < 9.0
    assert sag_rms < 0.5 * rigid_rms


def test_inspect_bad_file_fails_itself_not_the_batch(reference_dir: Path, tmp_path: Path) -> None:
    bad = tmp_path / "broken.LBL"
    bad.write_text("PDS_VERSION_ID = PDS3\nPLANET_DAY_NUMBER = 3\nEND\n")
    good = next((reference_dir / "labels").glob("1P*.LBL"))
    out = io.StringIO()
    assert inspect_products([str(bad), str(good)], out=out) == 1
    text = out.getvalue()
    assert "broken.LBL" in text and "IDD_ARTICULATION_STATE" in text
    assert "MI_FRAME, flight software" in text
    assert "1 of 2 files could not be read" in text


def test_cli_inspect_missing_folder(tmp_path: Path) -> None:
    assert main(["inspect", str(tmp_path)]) == 1


def test_inspect_prints_a_mars_2020_pds4_label_beside_pds3_ones(reference_dir: Path) -> None:
    labels = reference_dir / "labels"
    pds4 = labels / "NLF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01.xml"
    out = io.StringIO()
    assert inspect_products([str(pds4), str(next(labels.glob("1P*.LBL")))], out=out) == 0
    text = out.getvalue()
    assert (
        "NLF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01  Mars2020 (PDS4)  NAVCAM_LEFT  "
        "sol 629, LMST 13:21:49, LTST 12:33:33\n"
    ) in text
    assert "  camera    CAHVORE T=2 P=0, 1296x976, hs " in text
    assert "            C = (+0.955584, +0.764515, -1.952540) m" in text
    assert "frame ROVER_NAV_FRAME(30,1344,4), interpolated at temperature -19.6144" in text
    assert (
        "joints    hall sensor (rad) (used): +1.57291 -0.28614 -2.81939 +3.11068 +4.86046" in text
    )
    assert "joints    resolver (rad): +1.57228 -0.28563 -2.82144 +3.11019 +4.86115" in text
    assert "temp      camera -19.61 °C (temperature_c); joints °C: azimuth -38.5," in text
    assert "roll -3.93°, pitch +4.60°" in text
    assert "DOCKING POST: no shipped arm model for Mars 2020" in text
    assert "MI_FRAME, flight software" in text  # the PDS3 label as before
    assert "Arm model vs flight software over 1 labels" in text


def test_make_inspect_reads_the_pds4_label(reference_dir: Path) -> None:
    makefile = (Path(__file__).resolve().parents[2] / "Makefile").read_text(encoding="utf-8")
    (line,) = [x for x in makefile.splitlines() if "kvres inspect" in x and "$(BIN)" in x]
    assert "$(SHARED)/reference/labels" in line
    from app.cli.inspect import label_files

    names = [p.name for p in label_files([reference_dir / "labels"])]
    assert "NLF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01.xml" in names
