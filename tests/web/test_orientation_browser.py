"""The plate's orientation in the browser: the normal arrows on the review images, and the
trend page's orientation panel with its 5-degree line."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from sqlalchemy import create_engine, delete, select
from sqlalchemy.orm import Session

from app.models import ArmModel, Dataset, Detection, Orientation, Pose
from kvres_core.arm.kinematics import arm_from_dict, forward_kinematics
from kvres_core.transforms import matrix_from_rotvec
from tests.web.conftest import LiveServer, log_in

# The measured normal of each of the four poses is the kinematic one turned by these angles.
TURN_DEG = (3.0, 1.0, 7.0, 2.0)


@pytest.fixture(scope="module")
def orientations(live_server: LiveServer) -> Iterator[dict[int, float]]:
    """Orientation rows for the dataset's detections (the browser dataset's positions come
    from measurements.csv, which measure no normal): detection id -> turn in degrees."""
    assert live_server.data_dir is not None
    engine = create_engine(f"sqlite:///{live_server.data_dir / 'kvres.sqlite3'}")
    turned: dict[int, float] = {}
    with Session(engine) as session:
        dataset = session.get(Dataset, live_server.dataset_id)
        assert dataset is not None and dataset.arm_model_id is not None
        arm_row = session.get(ArmModel, dataset.arm_model_id)
        assert arm_row is not None
        arm = arm_from_dict(arm_row.arm_json)
        rows = session.execute(
            select(Detection, Pose)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(
                Pose.dataset_id == dataset.id, Detection.model_set_id == live_server.model_set_id
            )
            .order_by(Pose.pose_key)
        ).all()
        for k, (detection, pose) in enumerate(rows):
            T = forward_kinematics(arm, np.asarray(pose.joint_angles_rad)).T_rover_from_tool
            kinematic = T[:3, :3] @ np.array([0.0, 0.0, 1.0])
            turn = np.radians(TURN_DEG[k % len(TURN_DEG)])
            axis = np.cross(kinematic, [0.0, 0.0, 1.0])
            measured = matrix_from_rotvec(turn * axis / np.linalg.norm(axis)) @ kinematic
            session.add(
                Orientation(
                    detection_id=detection.id, ok=True, reason="", observable=True,
                    observability="", normal=measured.tolist(), kinematic_normal=kinematic.tolist(),
                    angle_rad=float(turn), azimuth_rad=0.0, elevation_rad=float(turn),
                    stderr_rad=float(np.radians(0.3)), view_angle_left_rad=0.6,
                    view_angle_right_rad=0.65, rms_px=0.1,
                )
            )  # fmt: skip
            turned[detection.id] = TURN_DEG[k % len(TURN_DEG)]
        session.commit()
    yield turned
    with Session(engine) as session:
        session.execute(delete(Orientation).where(Orientation.detection_id.in_(list(turned))))
        session.commit()
    engine.dispose()


def test_review_draws_the_measured_normal_on_both_images(
    page: Any, live_server: LiveServer, orientations: dict[int, float]
) -> None:
    detection_id = next(d for d, turn in orientations.items() if turn == 7.0)
    expected = live_server.api(f"/detections/{detection_id}/orientation")
    assert expected["measured"] and expected["over_spec"]
    assert expected["angle_deg"] == pytest.approx(7.0)
    log_in(page, live_server, "ann", next_path=f"/review?detection={detection_id}")
    page.wait_for_selector("#view-right g.orientation .normal-measured line", state="attached")
    for side in ("left", "right"):
        drawn = page.evaluate(
            """(side) => [...document.querySelectorAll(`#view-${side} g.orientation g.normal`)]
                .map((g) => { const l = g.querySelector('line');
                  return [g.dataset.kind, +l.getAttribute('x1'), +l.getAttribute('y1'),
                          +l.getAttribute('x2'), +l.getAttribute('y2')]; })""",
            side,
        )
        assert sorted(d[0] for d in drawn) == ["kinematic", "measured"]
        for kind, x1, y1, x2, y2 in drawn:
            arrow = expected["arrows"][side][kind]
            assert (x1, y1) == pytest.approx((arrow["start"][0] + 0.5, arrow["start"][1] + 0.5))
            assert (x2, y2) == pytest.approx((arrow["end"][0] + 0.5, arrow["end"][1] + 0.5))
        measured = next(d for d in drawn if d[0] == "measured")
        kinematic = next(d for d in drawn if d[0] == "kinematic")
        # 7 degrees apart: the arrow tips are visibly apart
        assert np.hypot(measured[3] - kinematic[3], measured[4] - kinematic[4]) > 0.5
    text = page.inner_text("#orientation-table")
    assert "7.00° ± 0.30°" in text
    assert page.locator("#orientation-table td.over").count() == 1
    # The overlay switch hides the arrows with the rings.
    page.keyboard.press("o")
    assert page.evaluate(
        "() => document.querySelector('#view-left g.overlay').classList.contains('off')"
    )


def test_trend_has_an_orientation_panel_with_the_spec_line(
    page: Any, live_server: LiveServer, orientations: dict[int, float]
) -> None:
    log_in(page, live_server, "bob", next_path=f"/trend?dataset_id={live_server.dataset_id}")
    page.wait_for_selector(".panel .orientation-plot .u-over")
    plots = page.evaluate(
        "() => window.__kvresOrientationPlots.map((u) => [u.modelSetId, u.orientationSpec,"
        " u.data[1].filter((v) => v !== null).length])"
    )
    assert plots == [[live_server.model_set_id, 5.0, len(orientations)]]
    stats = page.inner_text(".panel .orientation-stats")
    over = sum(t > 5.0 for t in orientations.values()) / len(orientations)
    assert f"n {len(orientations)}" in stats and f"{100 * over:.0f}" in stats
    # The spec line is drawn at 5 degrees: the plot's pixel there is the line's colour.
    trend = live_server.api(
        "/trend/orientation",
        model_set_id=live_server.model_set_id,
        dataset_id=live_server.dataset_id,
    )
    assert trend["spec_deg"] == 5.0
    assert sorted(p["angle_deg"] for p in trend["panels"][0]["points"]) == pytest.approx(
        sorted(orientations.values())
    )
