"""Parsing injected effects and their size over time."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.errors import ConfigurationError
from kvres_core.sim.effects import (
    CAUSES,
    effect_from_dict,
    effect_to_dict,
    effect_value,
    parse_effect,
)


def test_parse_joint_offset_with_onset() -> None:
    e = parse_effect("joint_offset:joint=3,offset_rad=0.004,onset_sol=200")
    assert e.cause == "joint_offset"
    assert e.param("joint") == 3
    assert e.estimate == (0.004,)
    assert e.onset_sol == 200
    assert e.drift_per_sol is None


@pytest.mark.parametrize("vector", ["[0,0.0044,0]", "0;0.0044;0", "[0, 0.0044, 0]"])
def test_parse_vector_forms(vector: str) -> None:
    e = parse_effect(f"camera_rotation:camera=right,rotation_rad={vector}")
    assert e.estimate == (0.0, 0.0044, 0.0)
    assert e.param("camera") == "right"


def test_every_cause_parses_and_round_trips() -> None:
    examples = {
        "camera_rotation": "camera=head,rotation_rad=[0.001,0,0]",
        "camera_translation": "camera=left,translation_m=[0,0.002,0]",
        "joint_offset": "joint=1,offset_rad=-0.003",
        "joint_compliance": "joint=2,compliance_rad_per_nm=1e-5",
        "link_length": "joint=2,term=a,delta_m=0.002",
        "tool_offset": "fiducial=mbcp,translation_m=[0.003,0,0]",
        "base_rotation": "rotation_rad=[0,0,0.002]",
        "base_translation": "translation_m=[0.001,0,0],drift_per_sol=[1e-6,0,0]",
    }
    assert set(examples) == set(CAUSES)
    for cause, body in examples.items():
        effect = parse_effect(f"{cause}:{body}")
        assert effect_from_dict(effect_to_dict(effect)) == effect


def test_to_dict_uses_the_report_vocabulary() -> None:
    d = effect_to_dict(parse_effect("link_length:joint=2,term=d,delta_m=0.002,onset_sol=5"))
    assert d == {
        "cause": "link_length",
        "params": {"joint": 2, "term": "d"},
        "estimate": {"delta_m": 0.002},
        "onset_sol": 5,
        "drift_per_sol": None,
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("joint_ofset:joint=3,offset_rad=0.004", "unknown cause 'joint_ofset'"),
        ("joint_offset:offset_rad=0.004", "needs parameter 'joint'"),
        ("joint_offset:joint=0,offset_rad=0.004", "joint is 0"),
        ("joint_offset:joint=x,offset_rad=0.004", "joint is 'x'"),
        ("joint_offset:joint=3,offset_rad=abc", "offset_rad is 'abc'"),
        ("joint_offset:joint=3", "needs offset_rad"),
        ("joint_offset:joint=3,offset_rad=0.1,colour=red", "unknown parameter 'colour'"),
        ("camera_rotation:camera=middle,rotation_rad=[0,0,1]", "camera is 'middle'"),
        ("camera_rotation:camera=left,rotation_rad=[0,1]", "expected 3 finite numbers"),
        ("joint_offset:joint=3,offset_rad=0.1,onset_sol=-4", "onset_sol is -4"),
        ("joint_offset:joint=3,joint=2,offset_rad=0.1", "joint is given twice"),
        ("joint_offset:joint", "item 'joint' is not key=value"),
    ],
)
def test_parse_errors_name_the_problem(text: str, message: str) -> None:
    with pytest.raises(ConfigurationError, match=message) as info:
        parse_effect(text)
    assert repr(text) in str(info.value)


def test_value_before_and_after_onset_and_drift() -> None:
    e = parse_effect("joint_offset:joint=3,offset_rad=0.004,onset_sol=200,drift_per_sol=1e-5")
    assert effect_value(e, 199)[0] == 0.0
    assert effect_value(e, 200)[0] == pytest.approx(0.004)
    assert effect_value(e, 300)[0] == pytest.approx(0.004 + 100 * 1e-5)
    always = parse_effect("base_translation:translation_m=[0.001,0,0]")
    np.testing.assert_array_equal(effect_value(always, 0), [0.001, 0.0, 0.0])


def test_nuisance_rates_scale_and_refuse_rates_over_one() -> None:
    from kvres_core.errors import ConfigurationError
    from kvres_core.sim import NuisanceRates

    scaled = NuisanceRates().scaled(2.5)
    assert scaled.shadow == pytest.approx(2.5 * NuisanceRates().shadow)
    assert scaled.out_of_view == pytest.approx(0.1)
    with pytest.raises(ConfigurationError, match="nuisance rate specular is"):
        NuisanceRates().scaled(20.0)


def test_driven_effect_follows_its_factor_from_the_reference() -> None:
    e = parse_effect(
        "camera_rotation:camera=right,driver=temperature_c,per_unit=[0,2.6e-4,0],reference=-40"
    )
    assert (e.driver, e.per_unit, e.reference) == ("temperature_c", (0.0, 2.6e-4, 0.0), -40.0)
    assert effect_value(e, 5, {"temperature_c": -40.0}) == pytest.approx([0.0, 0.0, 0.0])
    assert effect_value(e, 5, {"temperature_c": -30.0}) == pytest.approx([0.0, 2.6e-3, 0.0])
    assert effect_from_dict(effect_to_dict(e)) == e
    assert effect_to_dict(e)["driver"] == {
        "factor": "temperature_c",
        "reference": -40.0,
        "per_unit": {"rotation_rad": [0.0, 2.6e-4, 0.0]},
    }
    with pytest.raises(ConfigurationError, match="driver is 'temperature_c', the pose has"):
        effect_value(e, 5, {"lmst_h": 12.0})


def test_encoder_scale_error_is_an_offset_proportional_to_the_angle() -> None:
    e = parse_effect("joint_offset:joint=2,driver=joint2,per_unit=0.004")
    assert effect_value(e, 0, {"joint2": 1.5})[0] == pytest.approx(0.006)
    assert effect_value(e, 0, {"joint2": -0.5})[0] == pytest.approx(-0.002)


def test_wave_effects_jump_or_swing_with_their_period() -> None:
    square = parse_effect("camera_translation:camera=left,translation_m=[0,0.002,0],period_sol=100")
    assert [effect_value(square, s)[1] for s in (10, 60, 110)] == [0.002, -0.002, 0.002]
    sine = parse_effect("joint_offset:joint=1,offset_rad=0.003,period_sol=200,wave=sine")
    assert effect_value(sine, 50)[0] == pytest.approx(0.003)
    assert effect_from_dict(effect_to_dict(sine)) == sine


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("joint_offset:joint=2,driver=humidity,per_unit=0.1", "driver is 'humidity'"),
        ("joint_offset:joint=2,driver=joint2", "driver and per_unit must be given together"),
        ("joint_offset:joint=2,per_unit=0.1", "driver and per_unit must be given together"),
        ("joint_offset:joint=2,offset_rad=0.1,reference=3", "reference needs a driver"),
        ("joint_offset:joint=2,driver=joint2,per_unit=[1,2]", "per_unit is '\\[1,2\\]'"),
        ("joint_offset:joint=2,offset_rad=0.1,period_sol=-5", "period_sol is '-5'"),
        ("joint_offset:joint=2,offset_rad=0.1,wave=sine", "wave needs period_sol"),
        ("joint_offset:joint=2,offset_rad=0.1,period_sol=9,wave=saw", "wave is 'saw'"),
    ],
)
def test_driver_and_wave_errors_name_the_problem(text: str, message: str) -> None:
    with pytest.raises(ConfigurationError, match=message) as info:
        parse_effect(text)
    assert repr(text) in str(info.value)
