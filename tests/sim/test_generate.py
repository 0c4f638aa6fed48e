"""Generated datasets: readable as v1, reproducible byte for byte, truth consistent."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kvres_core.camera import CAHVORE, half_resolution
from kvres_core.errors import ConfigurationError
from kvres_core.io.dataset import read_dataset, read_image
from kvres_core.sim import NuisanceRates, simulate
from kvres_core.sim.world import mer_rig


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A mission with no effect at all, 5 poses over mixed resolutions."""
    out = tmp_path_factory.mktemp("plain")
    simulate("mission", seed=11, out_dir=out, n_poses=5, with_landing_shift=False)
    return out


@pytest.fixture(scope="module")
def shifted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same mission with the landing shift and a joint offset from sol 300."""
    out = tmp_path_factory.mktemp("shifted")
    simulate(
        "mission",
        seed=11,
        out_dir=out,
        n_poses=5,
        effects=["joint_offset:joint=3,offset_rad=0.004,onset_sol=300"],
    )
    return out


def test_dataset_passes_the_v1_reader(plain: Path) -> None:
    dataset = read_dataset(plain)
    assert dataset.problems == []
    assert len(dataset.poses) == 5
    assert set(dataset.model_sets) == {"atlo"}
    assert dataset.meta.rig == "merb"
    assert [f.name for f in dataset.fiducials] == ["mbcp"]
    for pose in dataset.poses:
        assert pose.left_image is not None and pose.right_image is not None
        image = read_image(pose.left_image)
        assert image.dtype == np.uint16 and image.max() <= 4095
        expected = (512, 512) if pose.resolution == "half" else (1024, 1024)
        assert image.shape == expected
        assert pose.resolution == ("half" if pose.sol < 160 else "full")


def test_same_seed_same_bytes(plain: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    simulate("mission", seed=11, out_dir=again, n_poses=5, with_landing_shift=False)
    first, second = _files(plain), _files(again)
    assert first.keys() == second.keys()
    different = [name for name in first if first[name] != second[name]]
    assert different == []


def test_no_effect_means_truth_equals_nominal(plain: Path) -> None:
    truth = json.loads((plain / "truth.json").read_text())
    assert truth["effects"] == []
    assert truth["worlds"] == [truth["nominal"]]
    atlo = read_dataset(plain).model_sets["atlo"]
    for pose in truth["poses"]:
        for side in ("left", "right"):
            entry = pose["cameras"][side]["fiducials"][0]
            full, half = (
                (atlo.left, atlo.half_left) if side == "left" else (atlo.right, atlo.half_right)
            )
            model = half if pose["resolution"] == "half" else full
            assert model is not None
            uv, _ = model.project(np.asarray(entry["xyz_m"]))
            np.testing.assert_allclose(entry["sample_line"], uv, atol=1e-9)


def _model(d: dict) -> CAHVORE:  # type: ignore[type-arg]
    return CAHVORE(
        c=d["c"],
        a=d["a"],
        h=d["h"],
        v=d["v"],
        o=d["o"],
        r=d["r"],
        e=d["e"],
        mtype=d["mtype"],
        mparm=d["mparm"],
        xdim=d["xdim"],
        ydim=d["ydim"],
    )


def test_effects_move_the_truth_and_only_where_they_apply(plain: Path, shifted: Path) -> None:
    before = json.loads((plain / "truth.json").read_text())
    after = json.loads((shifted / "truth.json").read_text())
    causes = [e["cause"] for e in after["effects"]]
    assert causes == ["camera_rotation", "joint_offset"]
    for p0, p1 in zip(before["poses"], after["poses"], strict=True):
        world = after["worlds"][p1["world"]]
        left0 = p0["cameras"]["left"]["fiducials"][0]
        left1 = p1["cameras"]["left"]["fiducials"][0]
        right1 = p1["cameras"]["right"]["fiducials"][0]
        moved = np.linalg.norm(np.subtract(left1["xyz_m"], left0["xyz_m"]))
        if p1["sol"] < 300:
            assert moved == 0.0  # the joint offset starts at sol 300
            assert left1["sample_line"] == left0["sample_line"]  # left camera untouched
        else:
            assert 0.5e-3 < moved < 4e-3  # 4 mrad at the elbow, some 0.2-0.7 m from the plate
        # the right camera's truth is the projection through the shifted right model
        right = _model(world["right"])
        if p1["resolution"] == "half":
            right = half_resolution(right)
        uv, _ = right.project(np.asarray(right1["xyz_m"]))
        np.testing.assert_allclose(right1["sample_line"], uv, atol=1e-9)
    nominal_right = after["nominal"]["right"]
    assert all(after["worlds"][p["world"]]["right"] != nominal_right for p in after["poses"])


def test_lab_session_has_nine_orientations_per_position(tmp_path: Path) -> None:
    result = simulate(
        "lab",
        seed=2,
        out_dir=tmp_path / "lab",
        n_poses=9,
        nuisances=NuisanceRates.none(),
        bit_depth=8,
    )
    dataset = read_dataset(result.path)
    assert dataset.problems == []
    assert len(dataset.poses) == 9
    assert [f.name for f in dataset.fiducials] == ["triad1", "triad2", "triad3"]
    truth = json.loads((result.path / "truth.json").read_text())
    visible = [
        f["visible"] for p in truth["poses"] for c in p["cameras"].values() for f in c["fiducials"]
    ]
    assert sum(visible) >= 0.8 * len(visible)
    assert read_image(dataset.poses[0].left_image).dtype == np.uint8  # type: ignore[arg-type]


def test_bad_options_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="scenario is 'moon'"):
        simulate("moon", seed=1, out_dir=tmp_path)
    with pytest.raises(ConfigurationError, match=r"joints 1\.\.5"):
        simulate(
            "mission",
            seed=1,
            out_dir=tmp_path,
            n_poses=2,
            effects=["joint_offset:joint=7,offset_rad=0.1"],
        )
    assert not any(tmp_path.iterdir())


def test_rig_names_are_checked() -> None:
    with pytest.raises(ConfigurationError, match="'mars3'"):
        mer_rig("mars3")
