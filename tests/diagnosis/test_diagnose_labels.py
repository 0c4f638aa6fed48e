"""The real case: rigid MER-1 kinematics against the tool positions in the flight labels.

The flight software wrote the tool frame's origin (IDD_COORDINATE_SYSTEM) into each MER-1
label next to the encoder angles; the rigid DH model (compliances zeroed) misses them by about
7 mm, mostly downward. Diagnosing the rigid model against those 3D positions must name the
gravity deflection (a joint compliance).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from kvres_core.arm.kinematics import mer_arm, mer_tool
from kvres_core.diagnosis.causes import Measurements
from kvres_core.diagnosis.diagnose import diagnose
from kvres_core.io.articulation import ArmState

# the label parsing cache of the articulation tests: each real label is parsed once a session
from tests.io.test_articulation import _mer1_labels, _read, _unique


def _states(reference_dir: Path) -> list[ArmState]:
    return _unique([_read(p) for p in _mer1_labels(reference_dir)])


def test_rigid_kinematics_against_label_tool_positions_names_the_gravity_sag(
    reference_dir: Path,
) -> None:
    states = _states(reference_dir)
    assert len(states) == 8  # distinct arm states of the MER-1 labels
    arm = mer_arm("merb", tool="turret")  # tool frames become targets in the turret frame
    rigid = dataclasses.replace(
        arm, joints=tuple(dataclasses.replace(j, compliance_rad_per_nm=0.0) for j in arm.joints)
    )
    tools = sorted({s.tool or "" for s in states})
    targets = {name: np.asarray(mer_tool(name).xyz_m) for name in tools}
    meas = Measurements(
        np.array([s.joint_angles_rad[:5] for s in states]),
        [s.sol or 0 for s in states],
        [s.tool or "" for s in states],
        points_m=np.array([s.tool_origin_m for s in states]),
        attitude_rad=np.array([s.attitude_rad for s in states]),
    )
    # eight arm states leave six training ones: the split matters, so judge several seeds.
    # A rotation of the whole arm base about y also lowers the tool more the further it
    # reaches; on some splits it fits the six as well, and then the compliance must be in its
    # confounded group
    tops = []
    for seed in range(8):
        result = diagnose(
            meas, arm=rigid, fiducials=targets, forms=("constant",), min_train_poses=5,
            seed=seed, test_fraction=0.25,
        )  # fmt: skip
        assert result.ok and result.kind == "points"
        assert result.baseline["train_rms_mm"] is not None
        assert result.baseline["train_rms_mm"] > 5.0
        top = result.findings[0]
        assert ("joint_compliance", (("joint", 3),)) in {(c.cause, c.params) for c in top.names()}
        assert top.gain > 0.3, (seed, top.gain)  # the held-out residual down by a third
        tops.append(top)
    softer = [t for t in tops if t.cause.cause == "joint_compliance"]
    assert len(softer) >= 6, [t.cause.label for t in tops]
    assert all(t.estimate[0] > 0.0 for t in softer)  # a softer joint
    report = result.to_report()
    assert report["baseline"]["train_rms_px"] is None
    assert report["findings"][0]["cause"] in {"joint_compliance", "base_rotation"}
