from __future__ import annotations

import importlib
import pkgutil

import pytest

import kvres_core.sim

MODULES = sorted(
    info.name for info in pkgutil.iter_modules(kvres_core.sim.__path__, prefix="kvres_core.sim.")
)


@pytest.mark.parametrize("name", MODULES)
def test_every_sim_module_exports_names_it_defines(name: str) -> None:
    exported = importlib.import_module(name).__all__
    assert sorted(set(exported)) == sorted(exported)
    assert [m for m in exported if not hasattr(importlib.import_module(name), m)] == []


def test_render_still_serves_the_scene_names_split_from_it() -> None:
    from kvres_core.sim import pose_scene, render

    for member in ("FiducialTruth", "PlateLook", "build_scene", "fiducial_truth"):
        assert getattr(render, member) is getattr(pose_scene, member)
