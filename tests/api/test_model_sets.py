"""One reading of a stored camera model set for every job, and the refit options."""

from __future__ import annotations

import numpy as np
import pytest

from app.models import CameraModel, CameraModelSet
from app.services.hips_refit import LOSS_NAMES, SUBSETS, refit_weights
from app.services.model_sets import core_model_set, model_entry, model_texts
from kvres_core.camera import half_resolution, rotate_model
from kvres_core.errors import ConfigurationError
from kvres_core.hips import LOSSES
from kvres_core.hips.correspondences import Correspondences
from tests.factories import hazcam_pair

POINT = np.array([[1.5, 0.1, -0.6]])  # rover frame, in view of the hazcam pair


def _uv(model: object) -> np.ndarray:
    return np.asarray(model.project(POINT)[0])  # type: ignore[attr-defined]


def _stored(*, half_derived: bool) -> tuple[CameraModelSet, list[object]]:
    left, right = hazcam_pair()
    # explicit half models that scaling would not give, so that the test can tell them apart
    halves = [rotate_model(half_resolution(m), (0.0, 0.001, 0.0)) for m in (left, right)]
    models = [
        CameraModel(
            **model_entry(
                m, resolution=res, camera=cam, derived=res == "half" and half_derived, source=""
            )
        )
        for res, pair in (("full", (left, right)), ("half", halves))
        for cam, m in zip(("left", "right"), pair, strict=True)
    ]
    return CameraModelSet(name="atlo", version=1, rig_id=1, models=models), list(halves)


def test_core_model_set_keeps_explicit_half_models() -> None:
    stored, halves = _stored(half_derived=False)
    ms = core_model_set(stored)
    assert ms.half_explicit
    assert np.allclose(_uv(ms.half_right), _uv(halves[1]), atol=1e-6)
    assert not np.allclose(_uv(ms.half_right), _uv(half_resolution(ms.right)), atol=0.1)


def test_core_model_set_derives_half_models_stored_as_derived() -> None:
    stored, halves = _stored(half_derived=True)
    assert model_texts(stored)["half"] == {}
    ms = core_model_set(stored)
    assert not ms.half_explicit
    assert np.allclose(_uv(ms.half_left), _uv(half_resolution(ms.left)))
    assert not np.allclose(_uv(ms.half_left), _uv(halves[0]), atol=0.1)


def test_refit_options_are_the_cores() -> None:
    assert set(LOSS_NAMES) <= set(LOSSES)
    assert SUBSETS == ("pose", "pose+intrinsics", "all")


def _data(n: int) -> Correspondences:
    return Correspondences(
        pose_id=np.array([f"p{k}" for k in range(n)], dtype=np.str_),
        fiducial=np.array(["plate"] * n, dtype=np.str_),
        sol=np.array([30, 10, 20][:n], dtype=np.int64),
        resolution=np.array(["full"] * n, dtype=np.str_),
        points_in_rover=np.array([[1.0, 0.0, 0.0], [1.1, 0.0, 0.0], [3.0, 0.0, 0.0]][:n]),
        uv_left=np.zeros((n, 2)),
        uv_right=np.zeros((n, 2)),
        data_set=np.array([""] * n, dtype=np.str_),
    )


def test_refit_weights_describe_what_they_used() -> None:
    data = _data(3)
    w, text = refit_weights(data, "target", target_m=[1.0, 0.0, 0.0], radius_m=0.2)
    assert text == "target [1.000, 0.000, 0.000] m, radius 0.2 m"
    assert w is not None and w[0] == pytest.approx(1.0) and w[2] < 1e-10
    w, text = refit_weights(data, "approach", growth=2.0)
    assert text == "approach, growth 2 per image"
    assert w is not None and list(w) == pytest.approx([1.0, 0.25, 0.5])  # latest sol counts most
    assert refit_weights(data, "unity") == (None, "unity")


def test_refit_weights_target_without_a_target_names_the_option() -> None:
    with pytest.raises(ConfigurationError, match="--weights target needs --target X,Y,Z"):
        refit_weights(_data(3), "target")
