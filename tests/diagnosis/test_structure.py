"""Residual structure against the factors, and the extended model's flat residual."""

from __future__ import annotations

import doctest
import importlib
import json

import numpy as np
import pytest

import kvres_core.diagnosis.structure as structure_module
from kvres_core.diagnosis.diagnose import diagnose
from kvres_core.diagnosis.structure import factor_trends, rank_correlation, residual_structure
from kvres_core.io.dataset import ModelSet
from kvres_core.sim import parse_effect
from tests.diagnose_scenes import make_scene


def test_factors_and_residuals_have_a_row_per_pose() -> None:
    scene = make_scene([], seed=71, n_poses=150, pose_seed=2)
    s = residual_structure(scene.nominal, scene.measurements)
    expected = {"sol", "lmst_h", "temperature_c", "roll_rad", "pitch_rad", "range_m"}
    expected |= {f"joint{j}" for j in range(1, 6)} | {f"torque{j}" for j in range(1, 6)}
    expected |= {"left_sample", "left_line", "right_sample", "right_line", "view_angle_deg"}
    assert set(s.factors) == expected
    assert all(v.shape == (150,) for v in (*s.factors.values(), *s.residuals.values()))
    assert np.all((s.factors["range_m"] > 0.3) & (s.factors["range_m"] < 1.0))
    assert np.all(s.factors["view_angle_deg"] < 70.0)
    # noise only: image residuals of about 0.2 px, 3D residuals of a few mm
    assert 0.15 < np.std(s.residuals["left_du_px"]) < 0.25
    assert np.median(s.residuals["residual_mm"]) < 5.0
    quiver = s.quiver("right")
    assert set(quiver) == {"sample", "line", "du", "dv"}
    json.dumps(s.to_dict())  # JSON-ready
    with pytest.raises(ValueError, match="camera must be"):
        s.quiver("middle")


def test_a_hidden_cause_shows_as_structure_and_the_extended_model_removes_it() -> None:
    effect = parse_effect("joint_offset:joint=2,offset_rad=0.004,onset_sol=450")
    scene = make_scene([effect], seed=72, n_poses=200, pose_seed=0)
    trends = factor_trends(residual_structure(scene.nominal, scene.measurements))
    assert next(iter(trends)) == "sol"  # the step in time is the strongest structure
    comp, rho = trends["sol"]["strongest"]
    assert abs(rho) > 0.5 and sum(trends["sol"]["count"]) == 200
    w = scene.nominal
    assert w.left is not None and w.right is not None
    result = diagnose(
        scene.measurements,
        arm=w.arm,
        fiducials=dict(w.targets),
        model_set=ModelSet("a", w.left, w.right),
    )
    after = residual_structure(
        w, scene.measurements, changes=result.changes(scene.measurements.sol)
    )
    assert abs(rank_correlation(after.factors["sol"], after.residuals[comp])) < 0.2
    assert np.std(after.residuals["left_dv_px"]) < 0.6 * np.std(
        residual_structure(w, scene.measurements).residuals["left_dv_px"]
    )


def test_rank_correlation_is_spearman_and_nan_when_undefined() -> None:
    x = np.arange(10.0)
    assert rank_correlation(x, x**3) == pytest.approx(1.0)
    assert rank_correlation(x, -x) == pytest.approx(-1.0)
    assert np.isnan(rank_correlation(x, np.ones(10)))
    assert np.isnan(rank_correlation([1.0, np.nan], [2.0, 3.0]))


def test_public_api_and_docstring() -> None:
    for name in structure_module.__all__:
        assert hasattr(structure_module, name)
    result = doctest.testmod(importlib.import_module("kvres_core.diagnosis.structure"))
    assert result.attempted > 0 and result.failed == 0
