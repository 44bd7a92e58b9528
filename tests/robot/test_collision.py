"""Tests of the capsule collision model (services/robot/collision.py)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest
from services.robot.collision import (
    FINGER_LINKS,
    CollisionScene,
    RobotCollision,
    segment_distances,
)
from services.robot.kinematics import fk_hand
from services.robot.model import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def collision(robot):
    return RobotCollision(robot)


@pytest.fixture(scope="module")
def home(robot):
    return np.array(robot.spec.home_q)


def test_home_pose_is_collision_free(collision, home):
    """The home pose clears itself, the table and an empty scene with margin."""
    assert collision.self_clearance(home) > 0.05
    assert collision.clear_of_table(home, 0.0, 0.05)
    assert collision.is_valid(home, CollisionScene(tree=None, margin_m=0.02, table_margin_m=0.02))


def test_capsule_ends_match_pinocchio_spheres(robot, collision, home):
    """Each capsule segment ends at the centres of its link's two URDF end spheres."""
    a, b, radius = collision.capsules_world(home)
    assert a.shape == b.shape == (13, 3) and radius.shape == (13,)
    q = robot.full_q(home)
    data, gdata = robot.model.createData(), pin.GeometryData(robot.capsules)
    pin.updateGeometryPlacements(robot.model, data, robot.capsules, gdata, q)
    centres = np.array([gdata.oMg[i].translation for i in range(robot.capsules.ngeoms)])
    for end in np.concatenate([a, b]):
        assert np.min(np.linalg.norm(centres - end, axis=1)) < 1e-4  # URDF rpy rounding


def test_hand_below_table_is_in_collision(robot, collision, home):
    """A configuration that puts the hand under the table top is rejected."""
    q = home.copy()
    q[1], q[3] = 1.2, -1.5  # hand at about (0.50, 0, -0.07) m
    assert fk_hand(robot, q)[2, 3] < 0.0
    assert not collision.clear_of_table(q, 0.0, 0.0)
    assert not collision.is_valid(q, CollisionScene(tree=None))


def test_folded_wrist_is_self_collision(collision, home):
    """The wrist folded onto the base column is reported as self-collision."""
    q = np.array([0.0, 1.2, 0.0, -2.92, 0.0, 1.57, 0.78])
    assert collision.self_clearance(q) < -0.1
    assert not collision.is_valid(q, CollisionScene(tree=None, table_z_m=None))


def test_clearance_matches_brute_force(collision, home):
    """KD-tree clearance equals the brute-force min over all capsule/point distances."""
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.2, -0.5, 0.0], [0.8, 0.5, 1.0], (3000, 3))
    a, b, radius = collision.capsules_world(home)
    k = np.repeat(np.arange(len(a)), len(points))
    p = np.tile(points, (len(a), 1))
    brute = np.min(segment_distances(a[k], b[k], p, p) - radius[k])
    assert brute < 0.1
    assert collision.clearance_to_points(home, cKDTree(points)) == pytest.approx(brute, abs=1e-9)
    assert collision.clearance_to_points(home, points) == pytest.approx(brute, abs=1e-9)


def test_finger_exclusion_allows_touching_target(robot, collision, home):
    """A point between the fingertips collides unless the finger capsules are excluded."""
    T = fk_hand(robot, home)
    tip = T[:3, :3] @ np.array([0.0, 0.04, 0.10]) + T[:3, 3]  # on the left finger pad
    tree = cKDTree(tip[None])
    assert collision.clearance_to_points(home, tree) < 0.0
    assert collision.clearance_to_points(home, tree, exclude_links=FINGER_LINKS) > 0.0
    scene = CollisionScene(tree=tree, exclude_links=FINGER_LINKS)
    assert collision.is_valid(home, scene)
    with pytest.raises(InvalidRequest):
        collision.link_mask({"panda_link9"})


def test_attached_object_moves_with_hand(robot, collision, home):
    """An obstacle that only the attached object reaches makes the state invalid."""
    T = fk_hand(robot, home)
    attached_hand = np.array([[0.0, 0.0, 0.20], [0.0, 0.0, 0.25]])  # below the fingertips
    obstacle = T[:3, :3] @ np.array([0.0, 0.0, 0.26]) + T[:3, 3]
    tree = cKDTree(obstacle[None])
    free = CollisionScene(tree=tree, margin_m=0.01)
    assert collision.is_valid(home, free)
    carried = CollisionScene(tree=tree, margin_m=0.01, attached_hand_m=attached_hand)
    assert not collision.is_valid(home, carried)
    assert collision.diagnose(home, carried)["attached_points_m"] < 0.01


def test_finger_tip_reach_matches_the_capsule_urdf(collision) -> None:
    """The finger capsules end 10.34 cm along the approach, 1.5 cm radius beyond that."""
    assert collision.finger_tip_m == pytest.approx(0.1034 + 0.015, abs=1e-4)
