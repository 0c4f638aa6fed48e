"""Properties over the whole image: 2D -> 3D -> 2D, derivatives, shapes, value semantics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kvres_core.camera as camera
from kvres_core.camera import CAHV, CAHVOR, CAHVORE, CameraModel

from .vectors import MODEL_NAMES, load_vectors, model_of

WIDE = [
    "cahvore_t3_mer1_fhaz_left",
    "cahvore_t2_variant",
    "cahvore_t3_negative_p_variant",
    "cahvor_fhaz_like_wide",
]
SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)


@pytest.fixture(scope="module")
def models(reference_dir: Path) -> dict[str, CameraModel]:
    return {name: model_of(entry) for name, entry in load_vectors(reference_dir).items()}


def _unit_variant(model: CameraModel) -> CameraModel:
    """A and O normalised: README caveat 3, the round trip is then exact to rounding."""
    changes = {"a": model.a / np.linalg.norm(model.a)}
    if isinstance(model, CAHVOR | CAHVORE):
        changes["o"] = model.o / np.linalg.norm(model.o)
    return model.replace(**changes)


def _pixels_and_distances(size: int) -> st.SearchStrategy[list[tuple[float, float, float]]]:
    edge = st.sampled_from([-0.5, size - 0.5])
    coordinate = st.one_of(edge, st.floats(-0.5, size - 0.5))
    distance = st.floats(0.05, 10.0)
    return st.lists(st.tuples(coordinate, coordinate, distance), min_size=1, max_size=16)


def _round_trip_miss(model: CameraModel, samples: list[tuple[float, float, float]]) -> float:
    data = np.array(samples)
    uv, distance = data[:, :2], data[:, 2]
    origin, direction = model.unproject(uv)
    back, _ = model.project(origin + distance[:, None] * direction)
    return float(np.abs(back - uv).max())


@pytest.mark.parametrize("name", WIDE)
def test_round_trip_over_whole_image_with_unit_vectors(
    name: str, models: dict[str, CameraModel]
) -> None:
    model = _unit_variant(models[name])

    @SETTINGS
    @given(_pixels_and_distances(model.xdim))
    def check(samples: list[tuple[float, float, float]]) -> None:
        assert _round_trip_miss(model, samples) < 1e-6

    check()


@pytest.mark.parametrize("name", WIDE)
def test_round_trip_with_label_vectors_within_caveat_3(
    name: str, models: dict[str, CameraModel]
) -> None:
    model = models[name]

    @SETTINGS
    @given(_pixels_and_distances(model.xdim))
    def check(samples: list[tuple[float, float, float]]) -> None:
        # README caveat 3: |O| != 1 makes cmod miss by up to 4e-4 px (4.04e-4 on a 129x129
        # grid of the negative-P variant); exactness needs unit A and O
        assert _round_trip_miss(model, samples) < 4.5e-4

    check()


@pytest.mark.parametrize("name", WIDE)
def test_round_trip_on_a_dense_grid_including_corners(
    name: str, models: dict[str, CameraModel]
) -> None:
    model = _unit_variant(models[name])
    edges = np.linspace(-0.5, model.xdim - 0.5, 65)
    grid = np.stack(np.meshgrid(edges, edges), axis=-1)  # (65, 65, 2)
    origin, direction = model.unproject(grid)
    for distance in (0.1, 1.0, 8.0):
        back, _ = model.project(origin + distance * direction)
        assert np.abs(back - grid).max() < 1e-9


def _numeric_project_jacobian(model: CameraModel, points: np.ndarray) -> np.ndarray:
    step = 1e-6
    columns = []
    for i in range(3):
        offset = np.zeros(3)
        offset[i] = step
        up, _ = model.project(points + offset)
        down, _ = model.project(points - offset)
        columns.append((up - down) / (2 * step))
    return np.stack(columns, axis=-1)  # (N, 2, 3)


def _numeric_unproject_jacobian(model: CameraModel, uv: np.ndarray) -> tuple[np.ndarray, ...]:
    step = 1e-4
    origins, directions = [], []
    for j in range(2):
        offset = np.zeros(2)
        offset[j] = step
        o_up, d_up = model.unproject(uv + offset)
        o_down, d_down = model.unproject(uv - offset)
        origins.append((o_up - o_down) / (2 * step))
        directions.append((d_up - d_down) / (2 * step))
    return np.stack(origins, axis=-1), np.stack(directions, axis=-1)  # (N, 3, 2)


def _relative(got: np.ndarray, want: np.ndarray) -> float:
    scale = np.abs(want).max(axis=(-2, -1), keepdims=True)
    return float((np.abs(got - want) / scale).max())


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_partials_are_derivatives_of_the_mapping(name: str, models: dict[str, CameraModel]) -> None:
    """cmod's partials against finite differences (README caveats 1 and 2: 1e-4 relative)."""
    model = _unit_variant(models[name])
    rng = np.random.default_rng(3)
    uv = rng.uniform(0, model.xdim - 1, size=(50, 2))
    origin, direction, dorigin, ddirection = model.unproject(uv, jacobian=True)
    points = origin + rng.uniform(0.3, 3.0, size=(50, 1)) * direction
    _, _, duv = model.project(points, jacobian=True)
    assert _relative(duv, _numeric_project_jacobian(model, points)) < 1e-6
    want_origin, want_direction = _numeric_unproject_jacobian(model, uv)
    if isinstance(model, CAHVOR):
        # cmod's CAHVOR partial is taken before renormalisation: compare on the ray's normal
        projector = np.eye(3) - direction[:, :, None] * direction[:, None, :]
        ddirection = projector @ ddirection
    assert _relative(ddirection, want_direction) < 1e-6
    np.testing.assert_allclose(dorigin, want_origin, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_functions_vectorise_over_leading_axes(name: str, models: dict[str, CameraModel]) -> None:
    model = models[name]
    rng = np.random.default_rng(11)
    uv = rng.uniform(0, model.xdim - 1, size=(4, 5, 2))
    origin, direction, dorigin, ddirection = model.unproject(uv, jacobian=True)
    assert origin.shape == direction.shape == (4, 5, 3)
    assert dorigin.shape == ddirection.shape == (4, 5, 3, 2)
    points = origin + direction
    got, rng_along, duv = model.project(points, jacobian=True)
    assert got.shape == (4, 5, 2) and rng_along.shape == (4, 5) and duv.shape == (4, 5, 2, 3)
    for i, j in [(0, 0), (3, 4), (2, 1)]:
        one_uv, one_range, one_duv = model.project(points[i, j], jacobian=True)
        assert one_uv.shape == (2,) and np.shape(one_range) == () and one_duv.shape == (2, 3)
        np.testing.assert_array_equal(one_uv, got[i, j])
        np.testing.assert_array_equal(one_duv, duv[i, j])
        one_origin, one_direction = model.unproject(uv[i, j])
        np.testing.assert_array_equal(one_direction, direction[i, j])
        np.testing.assert_array_equal(one_origin, origin[i, j])
    empty_uv, empty_range = model.project(np.zeros((0, 3)))
    assert empty_uv.shape == (0, 2) and empty_range.shape == (0,)


def test_wrong_shapes_name_the_argument(models: dict[str, CameraModel]) -> None:
    model = models["cahv_fhaz_linearized"]
    with pytest.raises(ValueError, match=r"^points must have shape \(\.\.\., 3\), got \(5, 2\)$"):
        model.project(np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"^uv must have shape \(\.\.\., 2\), got \(3,\)$"):
        model.unproject([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"^c must have shape \(3,\), got \(2,\)$"):
        CAHV([0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0])
    with pytest.raises(ValueError, match=r"^h must be finite, got nan at index \(1,\)$"):
        CAHV([0, 0, 0], [0, 0, 1], [1, np.nan, 0], [0, 1, 0])
    with pytest.raises(ValueError, match=r"mtype must be 1, 2 or 3"):
        CAHVORE([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0], [0, 0, 0], 4)
    with pytest.raises(ValueError, match=r"xdim must be >= -1"):
        CAHV([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0], xdim=-2)


def test_point_beyond_a_perspective_cahvore_is_nan_without_warnings(
    models: dict[str, CameraModel],
) -> None:
    """cmod's "theta out of bounds": L = 1 cannot see 90 degrees off its axis."""
    model = models["cahvore_t1_variant"]
    assert isinstance(model, CAHVORE)
    behind = model.c - 1.0 * model.o + 0.01 * model.h / np.linalg.norm(model.h)
    ahead = model.c + model.o
    uv, rng_along = model.project(np.stack([behind, ahead]))
    assert np.isnan(uv[0]).all() and np.isnan(rng_along[0])
    assert np.isfinite(uv[1]).all()


def test_models_are_values(models: dict[str, CameraModel]) -> None:
    model = models["cahvore_t3_mer1_fhaz_left"]
    assert isinstance(model, CAHVORE)
    twin = CAHVORE(
        model.c.tolist(), model.a.tolist(), model.h.tolist(), model.v.tolist(),
        model.o.tolist(), model.r.tolist(), model.e.tolist(), 3.0, 0.37,
        xdim=1024, ydim=1024,
    )  # fmt: skip
    assert twin == model and hash(twin) == hash(model)
    assert {model: "left"}[twin] == "left"
    assert twin.replace(mparm=0.36) != model
    assert model.replace(xdim=512) != model
    assert CAHV(model.c, model.a, model.h, model.v) != CAHVOR(
        model.c, model.a, model.h, model.v, model.o, model.r
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.mtype = 2  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        model.c[0] = 1.0
    source = np.array([0.0, 0.0, 1.0])
    cam = CAHV([0, 0, 0], source, [1, 0, 0], [0, 1, 0])
    source[2] = 5.0
    assert cam.a[2] == 1.0
    assert repr(cam) == (
        "CAHV(c=[0.0, 0.0, 0.0], a=[0.0, 0.0, 1.0], h=[1.0, 0.0, 0.0], v=[0.0, 1.0, 0.0], "
        "xdim=-1, ydim=-1)"
    )


def test_public_api_is_exported() -> None:
    assert sorted(camera.__all__) == sorted(
        [
            "CAHV", "CAHVOR", "CAHVORE", "CameraModel", "CameraParametrisation", "Internal",
            "format_model", "half_resolution", "parse_model", "read_model",
            "rotate_model", "scale_model", "translate_model", "write_model",
        ]
    )  # fmt: skip
    for name in camera.__all__:
        assert hasattr(camera, name), name


def test_reference_models_are_available(models: dict[str, CameraModel]) -> None:
    assert sorted(models) == sorted(MODEL_NAMES)
