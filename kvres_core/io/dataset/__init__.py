"""Dataset folders in format v1 (``spec/dataset-v1.md``): read, write, and image I/O.

A dataset is a folder::

    dataset.json  arm.json  cameras/SET/{left,right}.cahv*  [cameras/SET/half/...]
    poses.csv  images/...  [measurements.csv]  [truth.json]

:func:`read_dataset` raises :class:`~kvres_core.errors.DatasetError` when a required item is
missing or malformed, naming the file, the line and the field. One bad pose row, a missing
image or one broken camera set fails only that item: it is left out and described in
``Dataset.problems``. Unknown files and columns are kept (``Dataset.unknown_files``,
``Pose.extra``) so that an export can carry them (:func:`copy_unknown_files`). ``truth.json``
is never read, only located.

:func:`write_dataset` writes a folder the reader accepts, byte for byte the same for the same
input (fixed key and column order, floats written with ``repr``).
"""

from __future__ import annotations

from kvres_core.io.dataset._images import decode_image, png_size, read_image, write_image
from kvres_core.io.dataset._read import read_dataset
from kvres_core.io.dataset._types import (
    DEFAULT_ORIENTATION_SPEC_DEG,
    FORMAT_NAME,
    FORMAT_VERSION,
    Dataset,
    DatasetMeta,
    Measurement,
    ModelSet,
    Pose,
    Problem,
)
from kvres_core.io.dataset._write import copy_unknown_files, write_dataset

__all__ = [
    "DEFAULT_ORIENTATION_SPEC_DEG",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Dataset",
    "DatasetMeta",
    "Measurement",
    "ModelSet",
    "Pose",
    "Problem",
    "copy_unknown_files",
    "decode_image",
    "png_size",
    "read_dataset",
    "read_image",
    "write_dataset",
    "write_image",
]
