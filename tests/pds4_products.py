"""Mars 2020 PDS4 products for tests, made from the real Navcam label of ../shared.

The real label is copied with its text changed only where a test needs it: the eye (a
right-eye twin, its camera 0.42 m along +y), and the image array (a small one written beside
the label, so that the product's bytes exist).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

LABEL_NAME = "NLF_0629_0722782785_631ECM_N0301344NCAM00427_06_095J01.xml"


def real_label(reference_dir: Path) -> Path:
    return reference_dir / "labels" / LABEL_NAME


def write_product(
    reference_dir: Path,
    folder: Path,
    *,
    eye: str = "left",
    lines: int = 6,
    samples: int = 8,
    offset: int = 64,
    seed: int = 0,
) -> tuple[Path, np.ndarray]:
    """A label and its 3-band 8-bit image; returns the label path and the (band, line, sample)
    pixels written."""
    text = real_label(reference_dir).read_text(encoding="utf-8")
    stem = LABEL_NAME[:-4]
    if eye == "right":
        right = "NRF" + stem[3:]
        text = text.replace(stem, right).replace(stem.lower(), right.lower())
        text = text.replace(
            "<img:frame_id>Left</img:frame_id>", "<img:frame_id>Right</img:frame_id>"
        )
        text = text.replace("NAVCAM_LEFT</img_surface", "NAVCAM_RIGHT</img_surface")
        text = text.replace(
            '<geom:y_position unit="m">0.764515</geom:y_position>',
            '<geom:y_position unit="m">1.184515</geom:y_position>',
        )
        stem = right
    text = text.replace("<elements>976</elements>", f"<elements>{lines}</elements>")
    text = text.replace("<elements>1296</elements>", f"<elements>{samples}</elements>")
    text = text.replace(
        '<offset unit="byte">46656</offset>', f'<offset unit="byte">{offset}</offset>'
    )
    folder.mkdir(parents=True, exist_ok=True)
    label = folder / f"{stem}.xml"
    label.write_text(text, encoding="utf-8")
    pixels = np.random.default_rng(seed).integers(0, 256, (3, lines, samples), dtype=np.uint8)
    # Last Index Fastest over (Band, Line, Sample): band-sequential bytes after the headers
    (folder / f"{stem}.IMG").write_bytes(b"\0" * offset + pixels.tobytes())
    return label, pixels
