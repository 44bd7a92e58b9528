"""Tests of the capsule collision model (services/robot/collision.py)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest
from services.robot.collision import (
    BASE_LINKS,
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


def _exact_valid(collision, q, scene, points) -> bool:
    """The reference check: every clearance measured against every point (no bounds)."""
    a, b, radius = collision.capsules_world(q, scene.finger_m)
    if collision.self_clearance(q, scene.finger_m) < scene.self_margin_m:
        return False
    keep = ~collision.link_mask(scene.exclude_links)
    over_table = keep & ~np.isin(collision.capsule_links, list(BASE_LINKS))
    lowest = np.minimum(a[over_table, 2], b[over_table, 2]) - radius[over_table]
    if scene.table_z_m is not None and lowest.min() < scene.table_z_m + scene.table_margin_m:
        return False
    k = np.repeat(np.flatnonzero(keep), len(points))
    p = np.tile(points, (int(keep.sum()), 1))
    if np.min(segment_distances(a[k], b[k], p, p) - radius[k]) < scene.margin_m:
        return False
    if scene.attached_hand_m is None:
        return True
    T = fk_hand(collision.robot, q)
    held = scene.attached_hand_m @ T[:3, :3].T + T[:3, 3]
    gaps = np.linalg.norm(held[:, None, :] - points[None, :, :], axis=2)
    return bool(gaps.min() >= scene.attached_radius_m + scene.margin_m)


def test_batched_check_equals_the_exact_one_near_obstacles(robot, collision):
    """Over 1500 configurations near a cluttered cloud, `valid_mask` accepts exactly the
    configurations the exact all-points check accepts: the distance bounds never accept a
    colliding one (conservative) and never reject a free one (the undecided are measured)."""
    rng = np.random.default_rng(7)
    q_reach = np.array([0.0, 0.35, 0.0, -2.1, 0.0, 2.4, 0.785])  # hand 15 cm over the boxes
    T = fk_hand(robot, q_reach)
    centres = T[:3, 3] + rng.uniform([-0.15, -0.15, -0.25], [0.15, 0.15, -0.1], (8, 3))
    boxes = [c + rng.uniform(-0.04, 0.04, (150, 3)) for c in centres]
    points = np.concatenate([*boxes, rng.uniform([0.2, -0.4, 0.0], [0.8, 0.4, 0.02], (400, 3))])
    held = rng.uniform([-0.03, -0.03, 0.11], [0.03, 0.03, 0.2], (60, 3))  # between the fingers
    scenes = [
        CollisionScene(tree=cKDTree(points), margin_m=0.01, table_z_m=0.0),
        CollisionScene(tree=cKDTree(points), margin_m=0.003, exclude_links=FINGER_LINKS),
        CollisionScene(tree=cKDTree(points), margin_m=0.01, table_z_m=None, attached_hand_m=held),
    ]
    configs = q_reach + rng.normal(0.0, 1.0, (500, 7)) * rng.choice([0.05, 0.15, 0.4], (500, 1))
    configs = np.clip(configs, robot.lower_rad, robot.upper_rad)
    for scene in scenes:
        fast = collision.valid_mask(configs, scene)
        exact = np.array([_exact_valid(collision, q, scene, points) for q in configs])
        assert 0.1 < exact.mean() < 0.9  # both kinds, many near the boundary
        assert not np.any(fast & ~exact), "a colliding configuration was accepted"
        assert np.array_equal(fast, exact)
        singles = np.array([collision.is_valid(q, scene) for q in configs[:40]])
        assert np.array_equal(singles, exact[:40])


def test_first_invalid_and_all_valid_agree_with_the_mask(robot, collision):
    """`first_invalid` names the first rejected row and `all_valid` is the mask's all()."""
    home = np.array(robot.spec.home_q)
    line = home + np.linspace(0.0, 1.0, 150)[:, None] * np.array([0, 0.5, 0, 0.6, 0, 0, 0])
    hand_at = fk_hand(robot, line[100])[:3, 3]  # an obstacle point where row 100 has the hand
    scene = CollisionScene(tree=cKDTree(hand_at[None]), margin_m=0.01, table_z_m=None)
    mask = collision.valid_mask(line, scene)
    assert mask[0] and not mask.all()
    assert collision.first_invalid(line, scene, chunk=16) == int(np.argmin(mask))
    assert not collision.all_valid(line, scene)
    assert collision.all_valid(line[mask], scene)
    assert collision.first_invalid(line[:0], scene) is None
