"""Rule 5: the arm's capsule links at the grasp's IK solutions vs objects and their regions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.grasp.arm_clearance import ArmClearance
from services.grasp.candidates import Candidate
from services.grasp.occluded import OccludedRegions
from services.grasp.validate import GraspValidator, ValidationConfig
from services.robot.kinematics import seeds_toward

CONFIG = ValidationConfig()
TOP_DOWN = np.diag([1.0, -1.0, -1.0])
CENTRE = np.array([0.5, 0.0, 0.08])  # contact midpoint on the 5 x 5 x 10 cm target [m]
# A 2 cm thick, 20 cm wide, 80 cm tall wall between the base and the target: the forearm
# (link5 and link6) must cross it to reach down to the target; the hand never comes near.
WALL_EXTENTS = (0.02, 0.2, 0.8)
WALL_CENTRE = (0.33, 0.0, 0.4)
WALL_BOX = ((0.32, -0.1, 0.0), (0.34, 0.1, 0.8))  # the same wall as world box [m]


def _top_down() -> Candidate:
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[:3, 3] = CENTRE - 0.1037 * TOP_DOWN[:, 2]
    half = 0.025 * TOP_DOWN[:, 1]
    return Candidate(T, 0.05, 1.0, np.stack([CENTRE - half, CENTRE + half]))


@pytest.fixture(scope="module")
def target(make_box_cloud) -> np.ndarray:
    """Points of the 5 x 5 x 10 cm target at (0.5, 0, 0.05)."""
    return make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05), seed=1)[0]


def _wall(make_box_cloud, centre=WALL_CENTRE) -> np.ndarray:
    return make_box_cloud(WALL_EXTENTS, centre, n=6000, seed=2)[0]


def _validate(robot, points, volume=None):
    validator = GraspValidator(robot, CONFIG, points, 0.0, volume)
    candidate = _top_down()
    status = validator.geometry_status(1, candidate.T_world_hand)
    return status, validator.validate(1, candidate, seeds_toward(robot, CENTRE))


def test_forearm_through_a_wall_of_points_is_blocked_by_it(robot, target, make_box_cloud) -> None:
    """The hand alone passes, but every IK solution's forearm crosses object 2's wall."""
    hand_status, result = _validate(robot, {1: target, 2: _wall(make_box_cloud)})
    assert hand_status == ("valid", ())
    assert result.status == "blocked" and result.blocking_ids == (2,)
    assert result.reachable and result.q_pregrasp_rad is not None


def test_the_same_wall_moved_aside_leaves_the_grasp_valid(robot, target, make_box_cloud) -> None:
    """With the wall 45 cm to the side the arm is clear and the grasp is valid."""
    wall = _wall(make_box_cloud, (0.33, 0.45, 0.4))
    _, result = _validate(robot, {1: target, 2: wall})
    assert result.status == "valid" and result.blocking_ids == ()


def test_arm_through_the_grasped_objects_own_points_is_a_self_collision(
    robot, target, make_box_cloud
) -> None:
    """A wall that belongs to the target itself cannot be removed first: self collision."""
    _, result = _validate(robot, {1: np.vstack([target, _wall(make_box_cloud)])})
    assert result.status == "self_collision" and not result.reachable


def test_forearm_through_another_objects_region_is_blocked_by_it(
    robot, target, make_box_cloud, make_region_volume
) -> None:
    """Voxels hidden by object 2 where the wall stood block the arm just like points."""
    far = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.3, 0.05), seed=3)[0]
    _, result = _validate(robot, {1: target, 2: far}, make_region_volume([(*WALL_BOX, [2])]))
    assert result.status == "blocked" and result.blocking_ids == (2,)
    _, own = _validate(robot, {1: target, 2: far}, make_region_volume([(*WALL_BOX, [1])]))
    assert own.status == "valid"  # the target's own region never blocks its grasp


def test_base_hand_and_fingers_are_exempt(robot) -> None:
    """At home, points around the base column and between the fingers touch no checked link;
    a point on the forearm does, and is the own points' contact when that object is grasped."""
    q = np.asarray(robot.spec.home_q)
    around_base = np.array([[0.05, 0.0, z] for z in np.arange(0.0, 0.2, 0.01)])
    clearance = ArmClearance(
        robot,
        {2: around_base},
        OccludedRegions.none(),
        CONFIG.arm_margin_m,
        CONFIG.arm_point_cell_m,
        CONFIG.clearance_exempt_links,
    )
    assert clearance.check(1, [q], 0.04).blocking_ids == frozenset()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.full_q(q, 0.04))
    tcp = data.oMf[robot.frame_id(robot.spec.tcp_frame)].translation  # between the fingers
    elbow = data.oMi[robot.model.getJointId("panda_joint4")].translation
    forearm = data.oMi[robot.model.getJointId("panda_joint5")].translation
    points = {2: tcp[None, :], 3: (0.5 * (elbow + forearm))[None, :]}
    clearance = ArmClearance(
        robot, points, OccludedRegions.none(), 0.003, 0.002, CONFIG.clearance_exempt_links
    )
    contact = clearance.check(1, [q], 0.04)
    assert contact.blocking_ids == frozenset({3}) and not contact.own
    assert clearance.check(3, [q], 0.04).own


def test_without_exemptions_the_base_column_would_touch(robot) -> None:
    """The same points around the base touch link0/link1 once no link is exempt."""
    around_base = np.array([[0.05, 0.0, z] for z in np.arange(0.0, 0.2, 0.01)])
    clearance = ArmClearance(robot, {2: around_base}, OccludedRegions.none(), 0.003, 0.002, ())
    q = np.asarray(robot.spec.home_q)
    assert clearance.check(1, [q], 0.04).blocking_ids == frozenset({2})


def test_only_contacts_off_the_wrist_call_for_other_ik_solutions(robot) -> None:
    """The wrist (link7) is rigid with the hand: its contact is IK-independent; the
    forearm's is not."""
    q = np.asarray(robot.spec.home_q)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.full_q(q, 0.04))
    wrist = data.oMi[robot.model.getJointId("panda_joint7")].translation
    forearm = data.oMi[robot.model.getJointId("panda_joint5")].translation
    exempt = CONFIG.clearance_exempt_links
    on_wrist = ArmClearance(robot, {2: wrist[None]}, OccludedRegions.none(), 0.003, 0.002, exempt)
    on_arm = ArmClearance(robot, {2: forearm[None]}, OccludedRegions.none(), 0.003, 0.002, exempt)
    wrist_contact, arm_contact = on_wrist.check(1, [q], 0.04), on_arm.check(1, [q], 0.04)
    assert wrist_contact.blocking_ids == frozenset({2}) and not wrist_contact.ik_dependent
    assert arm_contact.blocking_ids == frozenset({2}) and arm_contact.ik_dependent


def test_link_boxes_are_the_placed_capsules_boxes(robot) -> None:
    """The link AABBs that gate the octree tests, computed from the joint placements, are the
    boxes of each capsule as coal places it (both end spheres) grown by the margin, to 1e-5 m."""
    margin_m = 0.003
    clearance = ArmClearance(
        robot, {}, OccludedRegions.none(), margin_m, 0.002, CONFIG.clearance_exempt_links
    )
    rng = np.random.default_rng(5)
    for q in rng.uniform(robot.lower_rad, robot.upper_rad, (20, 7)):
        lo, hi = clearance._place(q, 0.04)
        for k, link in enumerate(clearance._links):
            clearance._move(k)
            M, capsule = link.getTransform(), link.collisionGeometry()
            ends = M.getTranslation() + np.outer(
                [-1.0, 1.0], capsule.halfLength * M.getRotation()[:, 2]
            )
            reach = capsule.radius + margin_m
            np.testing.assert_allclose(lo[k], ends.min(axis=0) - reach, atol=1.1e-5)
            np.testing.assert_allclose(hi[k], ends.max(axis=0) + reach, atol=1.1e-5)
            assert np.all(lo[k] <= ends.min(axis=0) - reach)
            assert np.all(hi[k] >= ends.max(axis=0) + reach)
