"""Arm state from PDS3 labels, and the arm model checked against the labels' tool frames."""

from __future__ import annotations

import dataclasses
import doctest
import functools
import importlib
import math
import re
from pathlib import Path

import numpy as np
import pvl
import pytest
from scipy.spatial.transform import Rotation

import kvres_core.io.articulation as articulation_module
from kvres_core.arm.jacobian import fiducial_jacobian_params
from kvres_core.arm.kinematics import ArmModel, forward_kinematics, mer_arm, mer_tool, within_limits
from kvres_core.errors import LabelError
from kvres_core.io.articulation import ArmState, read_articulation, rover_from_host

# pvl takes most of a second per label, so each real label is parsed once per session
_read = functools.cache(read_articulation)

MINIMAL = """PDS_VERSION_ID = PDS3
INSTRUMENT_HOST_ID = {host}
PLANET_DAY_NUMBER = 17
LOCAL_TRUE_SOLAR_TIME = {ltst}
GROUP = IDD_ARTICULATION_STATE
  ARTICULATION_DEVICE_ANGLE = ({angles})
  ARTICULATION_DEVICE_TEMP = (1e+30 <degC>, -3.5 <degC>)
  ARTICULATION_DEVICE_TEMP_NAME = ("AZIMUTH JOINT 1", "TURRET JOINT 5")
END_GROUP = IDD_ARTICULATION_STATE
END
"""


def _mer1_labels(reference_dir: Path) -> list[Path]:
    return sorted((reference_dir / "mer_edr").glob("1F*.IMG")) + sorted(
        (reference_dir / "labels").glob("1[NP]*.LBL")
    )


def test_public_api_is_exported() -> None:
    for name in articulation_module.__all__:
        assert hasattr(articulation_module, name), name


@pytest.mark.parametrize(
    "module", ["kvres_core.arm.kinematics", "kvres_core.arm.model", "kvres_core.io.articulation"]
)
def test_docstring_examples_run(module: str) -> None:
    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted > 0 and result.failed == 0


def test_mer_label_gives_encoders_potentiometers_time_gravity_and_tool(
    reference_dir: Path,
) -> None:
    state = _read(reference_dir / "mer_edr" / "1F483288473EFFCMUFP1214L0M1.IMG")
    assert state.host_id == "MER1" and state.rover == "merb"
    assert state.product_id == "1F483288473EFFCMUFP1214L0M1"
    assert state.instrument_id == "FRONT_HAZCAM_LEFT"
    assert state.sol == 4000
    assert state.ltst_h == pytest.approx(12 + 25 / 60 + 27 / 3600, abs=1e-12)
    assert state.joint_angles_rad == (-0.11828, -0.900024, 0.500028, 1.57071, -1.57093)
    assert state.joint_names[3] == "JOINT 4 WRIST-ENCODER"
    assert state.secondary_kind == "potentiometer"
    assert state.secondary_angles_rad == (-0.122035, -0.908181, 0.470663, 1.61916, -1.58286)
    assert state.gravity_unit == (0.0471938, -0.155783, 0.986663)
    assert state.instrument == "APXS" and state.mode == "FREE SPACE"
    assert state.temperatures_c == (("AZIMUTH JOINT 1", None), ("TURRET JOINT 5", -1.02823))
    assert state.tool_frame == "APXS_FRAME" and state.tool == "apxs"
    assert state.tool_origin_m == (1.24616, -0.0123547, -0.566832)
    assert state.tool_quaternion == (0.430606, -0.359322, 0.608461, 0.561463)
    assert state.tool_reference_frame == "ROVER_FRAME"
    roll, pitch = state.attitude_rad or (math.nan, math.nan)
    assert roll == pytest.approx(math.atan2(-0.155783, 0.986663))
    assert pitch == pytest.approx(math.atan2(-0.0471938, math.hypot(0.155783, 0.986663)))


def test_msl_label_gives_encoders_resolvers_and_quoted_time(reference_dir: Path) -> None:
    state = _read(reference_dir / "labels" / "FLB_431397159EDR_F0141262FHAZ00323M1.LBL")
    assert state.rover == "msl" and state.sol == 382
    assert state.ltst_h == pytest.approx(9 + 59 / 60 + 49 / 3600, abs=1e-12)
    assert state.joint_angles_rad == (1.5721, -0.277779, -2.81629, 3.1211, 0.593767)
    assert state.secondary_kind == "resolver"
    assert state.secondary_angles_rad == (1.56832, -0.277815, -2.82554, 3.11658, 0.593504)
    assert len(state.temperatures_c) == 5 and state.temperatures_c[0] == ("AZIMUTH JOINT", -54.8723)
    assert state.instrument == "PORTIONER TUBE"
    assert state.tool_frame == "ARM_PORTION_FRAME" and state.tool is None
    assert state.tool_reference_frame == "ROVER_MECH_FRAME"
    assert state.gravity_unit == (-0.0237431, -0.036406, 0.999055)


def test_every_mer1_label_reads(reference_dir: Path) -> None:
    paths = _mer1_labels(reference_dir)
    assert len(paths) == 12
    for path in paths:
        state = _read(path)
        assert state.rover == "merb" and len(state.joint_angles_rad) == 5
        assert len(state.secondary_angles_rad) == 5 and state.tool in ("apxs", "mi")
        assert 4000 <= (state.sol or 0) <= 4386 and 12.0 < (state.ltst_h or 0) < 16.0
        assert state.gravity_unit is not None
        assert abs(np.linalg.norm(state.gravity_unit) - 1) < 1e-3
        assert within_limits(mer_arm("merb"), state.joint_angles_rad)  # the assumed limits


def test_text_and_parsed_module_give_the_same_state() -> None:
    text = MINIMAL.format(host="MER2", ltst="09:30:36", angles="0.1, 0.2, 0.3, 0.4")
    state = read_articulation(text)
    assert state.source == "<label text>" and state.rover == "mera"
    assert state.ltst_h == pytest.approx(9.51)
    # no angle names: the first half are the encoders, the rest the second sensor
    assert state.joint_angles_rad == (0.1, 0.2) and state.secondary_angles_rad == (0.3, 0.4)
    assert state.temperatures_c == (("AZIMUTH JOINT 1", None), ("TURRET JOINT 5", -3.5))
    assert state.gravity_unit is None and state.attitude_rad is None and state.tool is None
    module = pvl.loads(text)
    assert dataclasses.replace(read_articulation(module), source=state.source) == state


def test_rover_from_host() -> None:
    assert rover_from_host("MER1") == "merb"
    assert rover_from_host("MER-2") == "mera"
    assert rover_from_host("MSL") == "msl"
    assert rover_from_host("M2020") is None


def test_label_without_arm_group_names_file_and_group(tmp_path: Path) -> None:
    path = tmp_path / "1N000000000.LBL"
    path.write_text("PDS_VERSION_ID = PDS3\nPLANET_DAY_NUMBER = 3\nEND\n")
    with pytest.raises(LabelError) as info:
        read_articulation(path)
    assert str(info.value) == (
        f"{path}: no arm articulation group, expected IDD_ARTICULATION_STATE (MER) "
        "or ARM_ARTICULATION_STATE (MSL)"
    )


@pytest.mark.parametrize(
    ("ltst", "angles", "message"),
    [
        ("12:00:00", "0.1, abc", "IDD_ARTICULATION_STATE.ARTICULATION_DEVICE_ANGLE[1] is 'abc'"),
        ("noon", "0.1, 0.2", "LOCAL_TRUE_SOLAR_TIME is 'noon', expected hh:mm:ss"),
    ],
)
def test_malformed_fields_raise_label_error(ltst: str, angles: str, message: str) -> None:
    with pytest.raises(LabelError, match=re.escape(message)):
        read_articulation(MINIMAL.format(host="MER1", ltst=ltst, angles=angles))


def test_arm_state_is_a_frozen_value() -> None:
    state = read_articulation(MINIMAL.format(host="MER1", ltst="12:00:00", angles="0.5, 0.6"))
    assert isinstance(state, ArmState)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.sol = 3  # type: ignore[misc]


# --- the arm model against the flight software's tool frames in real MER-1 labels ----------


def _unique(states: list[ArmState]) -> list[ArmState]:
    seen: dict[tuple, ArmState] = {}
    for s in states:
        seen.setdefault((s.joint_angles_rad, s.tool, s.gravity_unit), s)
    return list(seen.values())


def _residuals(arm: ArmModel, states: list[ArmState], *, deflection: bool):
    """Per label: label tool origin - FK tool origin (3,), and the angle between (degrees)."""
    out = []
    for state in states:
        tooled = dataclasses.replace(arm, tool=mer_tool(state.tool or ""))
        fk = forward_kinematics(
            tooled, state.joint_angles_rad, attitude_rad=state.attitude_rad, deflection=deflection
        ).T_rover_from_tool
        label_rot = Rotation.from_quat(state.tool_quaternion, scalar_first=True)
        angle = (label_rot.inv() * Rotation.from_matrix(fk[:3, :3])).magnitude()
        out.append((np.array(state.tool_origin_m) - fk[:3, 3], math.degrees(angle)))
    return out


def _kind(path: Path) -> str:
    return {"F": "fhaz", "N": "navcam", "P": "pancam"}[path.name[1]]


def test_rigid_fk_reproduces_the_label_tool_origins(reference_dir: Path) -> None:
    paths = _mer1_labels(reference_dir)
    residuals = _residuals(mer_arm("merb"), [_read(p) for p in paths], deflection=False)
    limits_mm = {"fhaz": (7.5, 9.0), "navcam": (1.5, 2.5), "pancam": (4.5, 5.5)}
    for path, (r, angle) in zip(paths, residuals, strict=True):
        lo, hi = limits_mm[_kind(path)]
        assert lo <= np.linalg.norm(r) * 1e3 <= hi, (path.name, r)
        assert r[2] > 0.0, path.name  # the remainder points down
        if _kind(path) != "navcam":
            assert np.argmax(np.abs(r)) == 2, path.name  # mostly down in the extended poses
        assert 0.2 <= angle <= 1.1, path.name  # scalar-first quaternion: 0.25-1.0 degrees
    assert sum(_kind(p) == "fhaz" for p in paths) == 6


def test_deflection_explains_the_downward_remainder(reference_dir: Path) -> None:
    paths = _mer1_labels(reference_dir)
    states = [_read(p) for p in paths]
    rigid = _residuals(mer_arm("merb"), states, deflection=False)
    bent = _residuals(mer_arm("merb"), states, deflection=True)
    for path, (r0, a0), (r1, a1) in zip(paths, rigid, bent, strict=True):
        assert abs(r1[2]) < 1e-3 < r0[2], path.name
        assert np.linalg.norm(r1) < np.linalg.norm(r0), path.name
        if _kind(path) == "navcam":  # near-stowed: little sag, orientation about unchanged
            assert a1 < a0 + 0.01, path.name
        else:
            assert np.linalg.norm(r1) < 0.45 * np.linalg.norm(r0), path.name
            assert a1 < 0.5 * a0, path.name
    rms_rigid = math.sqrt(np.mean([r @ r for r, _ in rigid]))
    rms_bent = math.sqrt(np.mean([r @ r for r, _ in bent]))
    assert rms_rigid > 5.5e-3 and rms_bent < 1.6e-3


def test_shipped_compliances_are_the_least_squares_fit_to_the_labels(
    reference_dir: Path,
) -> None:
    states = _unique([_read(p) for p in _mer1_labels(reference_dir)])
    assert len(states) == 8  # the five navcam labels share one arm state
    arm = mer_arm("merb")
    rows, rhs = [], []
    for state in states:
        tooled = dataclasses.replace(arm, tool=mer_tool(state.tool or ""))
        jac, names = fiducial_jacobian_params(
            tooled,
            state.joint_angles_rad,
            [0.0, 0.0, 0.0],
            params=("compliance",),
            attitude_rad=state.attitude_rad,
        )
        ((r, _),) = _residuals(arm, [state], deflection=True)
        rows.append(jac[:, 1:3])  # joints 2 and 3
        rhs.append(r)
    step, *_ = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)
    shipped = arm.compliance_rad_per_nm[1:3]
    assert names[1:3] == ("compliance[2]", "compliance[3]")
    # a Gauss-Newton step from the shipped values moves them by under 1 %
    assert np.all(np.abs(step) < 0.01 * shipped), (shipped, step)
