"""Validation of single candidates: hand model, points, table, IK and pre-grasp."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError
from services.grasp.candidates import Candidate
from services.grasp.hand import HandModel
from services.grasp.validate import ArmTableCheck, GraspValidator, ValidationConfig
from services.robot.kinematics import fk_hand, seeds_toward

CONFIG = ValidationConfig()
TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # hand x along world x, closing along world y


def _top_down(centre_world, width_m: float, depth_m: float = 0.1037, R=TOP_DOWN) -> Candidate:
    """A candidate with its contact midpoint at `centre_world`, `depth_m` along hand z."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(centre_world) - depth_m * R[:, 2]
    half = 0.5 * width_m * R[:, 1]
    contacts = np.stack([centre_world - half, centre_world + half])
    return Candidate(T, width_m, 1.0, contacts)


def _validate(robot, points, oid, candidate):
    validator = GraspValidator(robot, CONFIG, points, 0.0)
    return validator.validate(oid, candidate, seeds_toward(robot, candidate.T_world_hand[:3, 3]))


def test_hand_model_is_measured_from_the_urdf(robot) -> None:
    """Fully open, the pads face each other 8 cm apart and span 9.44..11.29 cm along hand z."""
    hand = HandModel.from_robot(robot, 0.08)
    assert hand.opening_m == pytest.approx(0.08, abs=1e-3)
    assert hand.pads_lo_m[2] == pytest.approx(0.0944, abs=1e-4)
    assert hand.pads_hi_m[2] == pytest.approx(0.1129, abs=1e-4)
    assert hand.gap_lo_m[2] == pytest.approx(0.066, abs=1e-3)  # hand mesh face
    narrow = HandModel.from_robot(robot, 0.04)
    assert narrow.opening_m == pytest.approx(0.04, abs=1e-3)


def test_isolated_box_top_down_grasp_is_valid_with_ik(robot, make_box_cloud) -> None:
    """A top-down grasp near the top of a lone 5 x 5 x 10 cm box is valid; IK hits both poses."""
    points, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    result = _validate(robot, {1: points}, 1, _top_down(np.array([0.5, 0.0, 0.08]), 0.05))
    assert result.status == "valid" and result.blocking_ids == ()
    assert result.reachable
    np.testing.assert_allclose(
        fk_hand(robot, result.q_grasp_rad)[:3, 3], result.T_world_hand[:3, 3], atol=1e-3
    )
    np.testing.assert_allclose(
        fk_hand(robot, result.q_pregrasp_rad)[:3, 3], result.T_world_pregrasp[:3, 3], atol=1e-3
    )
    assert result.T_world_pregrasp[2, 3] == pytest.approx(result.T_world_hand[2, 3] + 0.10)
    assert np.all(result.q_grasp_rad >= robot.lower_rad) and np.all(
        result.q_grasp_rad <= robot.upper_rad
    )


def test_neighbour_next_to_the_fingers_blocks(robot, make_box_cloud) -> None:
    """A box 1 cm beside the target along the closing axis blocks the grasp and is named."""
    target, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05), seed=1)
    other, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.06, 0.05), seed=2)
    result = _validate(robot, {1: target, 2: other}, 1, _top_down(np.array([0.5, 0.0, 0.08]), 0.05))
    assert result.status == "blocked" and result.blocking_ids == (2,)
    assert result.q_grasp_rad is not None  # reachable, hence counted for blocked-by


def test_grasp_too_deep_hits_the_palm(robot, make_box_cloud) -> None:
    """Contacts 7 cm below the top of a box put its top inside the palm: self collision."""
    points, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    result = _validate(robot, {1: points}, 1, _top_down(np.array([0.5, 0.0, 0.03]), 0.05))
    assert result.status == "self_collision"


def test_wide_object_collides_with_the_fingers(robot, make_box_cloud) -> None:
    """Closing across a 10 cm side puts the object inside the fingers: self collision."""
    points, _ = make_box_cloud((0.05, 0.10, 0.10), (0.5, 0.0, 0.05))
    result = _validate(robot, {1: points}, 1, _top_down(np.array([0.5, 0.0, 0.08]), 0.10))
    assert result.status == "self_collision"


def test_nothing_between_the_pads_is_empty(robot, make_box_cloud) -> None:
    """A grasp 10 cm beside the object has no target points between the pads."""
    points, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    result = _validate(robot, {1: points}, 1, _top_down(np.array([0.5, 0.15, 0.08]), 0.05))
    assert result.status == "empty"


def test_finger_tips_below_the_table_collide(robot, make_box_cloud) -> None:
    """Contacts 5 mm above the table push the finger tips under it: table collision."""
    points, _ = make_box_cloud((0.05, 0.05, 0.02), (0.5, 0.0, 0.01))
    result = _validate(robot, {1: points}, 1, _top_down(np.array([0.5, 0.0, 0.005]), 0.05))
    assert result.status == "table_collision"
    assert result.q_grasp_rad is None  # rejected before IK


def test_far_box_is_unreachable(robot, make_box_cloud) -> None:
    """A box at x = 1.5 m passes the geometry checks but has no IK solution."""
    points, _ = make_box_cloud((0.05, 0.05, 0.10), (1.5, 0.0, 0.05))
    result = _validate(robot, {1: points}, 1, _top_down(np.array([1.5, 0.0, 0.08]), 0.05))
    assert result.status == "unreachable" and result.q_grasp_rad is None


def test_arm_capsules_measure_height_above_table(robot) -> None:
    """At home the arm's lowest capsule is well above the table; folded down it is below."""
    check = ArmTableCheck(robot, CONFIG.table_exempt_links)
    assert check.lowest_z(np.array(robot.spec.home_q), 0.04) > 0.2
    down = np.array(robot.spec.home_q)
    down[1], down[3] = 1.2, -1.5  # hand at about (0.50, 0, -0.07) m, wrist under the table top
    assert check.lowest_z(down, 0.04) < -0.05


def test_bad_config_raises() -> None:
    """An opening beyond the Panda's 8 cm, a negative arm margin or a zero cell are refused."""
    with pytest.raises(ConfigError):
        ValidationConfig(pre_close_opening_m=0.1)
    with pytest.raises(ConfigError, match="arm_margin_m"):
        ValidationConfig(arm_margin_m=-0.001)
    with pytest.raises(ConfigError, match="arm_point_cell_m"):
        ValidationConfig(arm_point_cell_m=0.0)


def test_top_face_between_the_fingers_is_enough_on_a_partial_cloud(robot) -> None:
    """With only the top face of a 5 cm box seen, a grasp 2.5 cm below it is valid, not empty."""
    g = np.arange(-0.024, 0.0241, 0.004)
    top = np.array([(0.5 + u, v, 0.10) for u in g for v in g])
    result = _validate(robot, {1: top}, 1, _top_down(np.array([0.5, 0.0, 0.075]), 0.05))
    assert result.status == "valid"


def test_too_wide_top_face_lies_in_the_fingers_path(robot) -> None:
    """The top face of a 12 cm box reaches into the fingers' swept path: self collision."""
    g = np.arange(-0.06, 0.0601, 0.004)
    top = np.array([(0.5 + u, v, 0.10) for u in g for v in g])
    result = _validate(robot, {1: top}, 1, _top_down(np.array([0.5, 0.0, 0.075]), 0.05))
    assert result.status == "self_collision"
