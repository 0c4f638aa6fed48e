"""JPL camera models CAHV, CAHVOR and CAHVORE: project, unproject, I/O, scaling, motion.

The math follows JPL's camera-model library (cmod) step by step, so that results agree with
it to 1e-9 pixel (see ``../shared/reference/README.md``). Models are immutable values:

>>> from kvres_core.camera import CAHV
>>> cam = CAHV(c=[0, 0, 0], a=[0, 0, 1], h=[100, 0, 50], v=[0, 100, 40])
>>> uv, rng = cam.project([[0.0, 0.0, 1.0], [0.5, 0.2, 1.0]])
>>> uv.tolist()
[[50.0, 40.0], [100.0, 60.0]]
"""

from __future__ import annotations

from typing import TypeAlias

from kvres_core.camera._base import Internal
from kvres_core.camera.cahv import CAHV
from kvres_core.camera.cahvor import CAHVOR
from kvres_core.camera.cahvore import CAHVORE
from kvres_core.camera.geometry import half_resolution, rotate_model, scale_model, translate_model
from kvres_core.camera.io import format_model, parse_model, read_model, write_model
from kvres_core.camera.params import CameraParametrisation

CameraModel: TypeAlias = CAHV | CAHVOR | CAHVORE
"""Any of the three camera-model classes."""

__all__ = [
    "CAHV",
    "CAHVOR",
    "CAHVORE",
    "CameraModel",
    "CameraParametrisation",
    "Internal",
    "format_model",
    "half_resolution",
    "parse_model",
    "read_model",
    "rotate_model",
    "scale_model",
    "translate_model",
    "write_model",
]
