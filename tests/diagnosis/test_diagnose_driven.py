"""Driven forms, the held-out guard and the unexplained verdict of the diagnosis.

Scenes are synthetic (tests/diagnose_scenes.py): the true projection of the plate through the
true world under hidden effects, plus Gaussian noise of the rendered detector's size, with the
simulated mission's climate (temperature follows the season and the time of day). The noise
is independent between the two images, so the diagnosis is told ``noise_ratio=1``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import kvres_core.diagnosis.diagnose as diagnose_module
import kvres_core.diagnosis.lack_of_fit as lof_module
from kvres_core.diagnosis.causes import Cause, predict, residual_3d
from kvres_core.diagnosis.diagnose import Diagnosis, confirm_findings, diagnose
from kvres_core.diagnosis.findings import Term, held_out_summary, split_train_test
from kvres_core.diagnosis.lack_of_fit import runs_test
from kvres_core.io.dataset import ModelSet
from kvres_core.sim import Effect
from tests.diagnose_scenes import Scene, make_scene, score_driven

NOISE_PX = 0.05


def _diagnose(scene: Scene, **options: object) -> Diagnosis:
    w = scene.nominal
    assert w.left is not None and w.right is not None
    return diagnose(
        scene.measurements,
        arm=w.arm,
        fiducials=dict(w.targets),
        model_set=ModelSet("atlo", w.left, w.right),
        **{"noise_ratio": 1.0, **options},  # type: ignore[arg-type]
    )


def test_public_api_is_exported() -> None:
    for name in lof_module.__all__:
        assert hasattr(lof_module, name), name


@pytest.mark.parametrize(
    "effect",
    [
        Effect("camera_rotation", (("camera", "right"),), (0.0,) * 3, driver="temperature_c",
               per_unit=(0.0, math.radians(0.015), 0.0), reference=-40.0),
        Effect("joint_offset", (("joint", 2),), (0.0,), driver="joint2", per_unit=(0.004,)),
        Effect("joint_compliance", (("joint", 2),), (0.0,), driver="pitch_rad",
               per_unit=(0.6 * 6.13e-4 / 0.05,)),
    ],
    ids=["camera-with-temperature", "joint2-encoder-scale", "compliance-with-pitch"],
)  # fmt: skip
def test_driven_cause_is_found_with_its_factor_and_rate(effect: Effect) -> None:
    scene = make_scene([effect], seed=11, n_poses=150, noise_px=NOISE_PX, climate="mission")
    result = _diagnose(scene)
    assert result.findings, "nothing found"
    top = result.findings[0]
    checks = score_driven(top, effect)
    assert checks["named"], (top.cause.label, top.form, top.driver)
    assert checks["estimate"], checks
    assert top.gain > 0.0
    report = top.to_dict()["driver"]
    assert report["factor"] == effect.driver
    assert set(report) == {"factor", "reference", "per_unit", "per_unit_stderr"}
    assert set(report["per_unit"]) == {top.cause.kind.estimate}
    assert result.unexplained is not None and not result.unexplained.significant


def test_joint_offset_following_its_own_angle_is_an_encoder_scale_error() -> None:
    effect = Effect("joint_offset", (("joint", 3),), (0.0,), driver="joint3", per_unit=(-0.004,))
    scene = make_scene([effect], seed=5, n_poses=150, noise_px=NOISE_PX, climate="mission")
    top = _diagnose(scene).findings[0]
    assert top.encoder_scale
    assert top.onset_sol is None and top.drift_per_sol is None


def test_temperature_that_follows_the_time_of_day_is_confounded_with_it() -> None:
    effect = Effect("camera_rotation", (("camera", "right"),), (0.0,) * 3, driver="temperature_c",
                    per_unit=(0.0, math.radians(0.015), 0.0))  # fmt: skip
    scene = make_scene([effect], seed=3, n_poses=150, noise_px=NOISE_PX, climate="diurnal")
    top = _diagnose(scene).findings[0]
    assert top.cause == Cause.make("camera_rotation", camera="right")
    drivers = set(top.drivers())
    assert {"temperature_c", "lmst_h"} <= drivers, drivers
    other = next(c for c in top.confounded_with if c.driver in {"temperature_c", "lmst_h"})
    entry = other.to_dict()
    assert entry["driver"]["factor"] == other.driver and entry["driver"]["per_unit"]


def test_a_finding_that_makes_held_out_data_worse_is_not_confirmed() -> None:
    effect = Effect("joint_offset", (("joint", 3),), (0.004,))
    scene = make_scene([effect], seed=2, n_poses=120, noise_px=NOISE_PX)
    result = _diagnose(scene)
    real = result.findings[0]
    assert real.cause == Cause.make("joint_offset", joint=3)
    bogus = dataclasses.replace(
        real, cause=Cause.make("joint_offset", joint=1), estimate=np.array([0.003])
    )
    test = scene.measurements.subset(~result.train)
    nominal = result.held_out["nominal"]
    kept, dropped, after = confirm_findings([real, bogus], scene.nominal, test, nominal, 10.0)
    assert [f.cause for f in kept] == [real.cause]
    assert [f.cause for f in dropped] == [bogus.cause]
    assert kept[0].gain > 0.0 and after["mean_mm"] < nominal["mean_mm"]
    # alone, the bogus finding makes held-out data worse: a gain below zero, not confirmed
    kept, dropped, _ = confirm_findings([bogus], scene.nominal, test, nominal, 10.0)
    assert not kept and dropped[0].gain < 0.0
    report = dataclasses.replace(result, findings=(), not_confirmed=tuple(dropped)).to_report()
    assert report["findings"] == [] and report["not_confirmed"][0]["gain"] < 0.0


def test_a_finding_that_only_distorts_a_stronger_one_is_not_confirmed() -> None:
    # a joint-1 offset hidden; forced beside it a base rotation (about z they look alike):
    # the joint fit splits the effect between them, so the offset alone *from that fit* gains
    # little and the pair seems to add; refitted alone the offset gains as much as the pair
    effect = Effect("joint_offset", (("joint", 1),), (0.003,))
    scene = make_scene([effect], seed=0, n_poses=120, noise_px=NOISE_PX)
    meas, world = scene.measurements, scene.nominal
    train = split_train_test(meas.n, test_fraction=0.3, seed=0, sol=meas.sol)
    residual = meas.observed() - predict(world, meas)
    held = held_out_summary(residual_3d(world, meas.subset(~train)), spec_mm=10.0)
    offset, base = Cause.make("joint_offset", joint=1), Cause.make("base_rotation")
    prob, _ = diagnose_module._problem(
        world, meas, residual, train, [offset, base], ("constant",), 3, 0.01, (), False
    )
    judged = diagnose_module._fit_and_judge(
        prob, [Term(offset, "constant"), Term(base, "constant")], [(), ()], [0.0, 0.0], world,
        meas, held, refine_iterations=3, systematic_px=0.01, spec_mm=10.0,
    )  # fmt: skip
    assert [f.cause for f in judged.findings] == [offset]
    assert [f.cause for f in judged.not_confirmed] == [base]
    assert judged.findings[0].gain >= judged.not_confirmed[0].gain > 0.0


@pytest.mark.parametrize(
    "effect",
    [
        Effect("joint_offset", (("joint", 3),), (0.004,), period_sol=200.0, wave="sine"),
        Effect("camera_rotation", (("camera", "right"),), (0.0, 0.0015, 0.001),
               period_sol=130.0),
    ],
    ids=["periodic-joint-offset", "camera-jumping-back-and-forth"],
)  # fmt: skip
def test_an_effect_outside_every_form_is_unexplained(effect: Effect) -> None:
    scene = make_scene([effect], seed=4, n_poses=150, noise_px=NOISE_PX, climate="mission")
    result = _diagnose(scene)
    assert all(f.gain > 0.0 for f in result.findings)
    u = result.unexplained
    assert u is not None and u.significant and u.p_value < 0.05
    section = result.to_report()["unexplained"]
    assert {"significant", "p_value", "test_rms_px", "noise_rms_px"} <= set(section)
    assert {"strongest_factor", "correlation"} <= set(section)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_null_mission_has_no_finding_and_nothing_unexplained(seed: int) -> None:
    scene = make_scene([], seed=100 + seed, n_poses=150, noise_px=NOISE_PX, climate="mission")
    result = _diagnose(scene)
    assert not result.findings, [f.cause.label for f in result.findings]
    u = result.unexplained
    assert u is not None and not u.significant, u
    # the noise is measured from the data: close to the simulated one
    assert u.noise_rms_px == pytest.approx(math.sqrt(2.0) * NOISE_PX, rel=0.25)


def test_runs_test_sees_long_runs_and_not_white_noise() -> None:
    rng = np.random.default_rng(0)
    assert runs_test(rng.normal(size=200)) > 0.01
    steps = np.repeat([1.0, -1.0, 1.0, -1.0], 50) + 0.3 * rng.normal(size=200)
    assert runs_test(steps) < 1e-6


def test_drivers_must_be_factors_the_measurements_carry() -> None:
    scene = make_scene([], seed=1, n_poses=60, noise_px=NOISE_PX)
    with pytest.raises(ValueError, match="drivers must be among"):
        _diagnose(scene, drivers=["humidity"])
    assert not _diagnose(scene, drivers=()).findings
