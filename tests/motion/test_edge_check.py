"""Tests of batched OMPL edge checks (services/motion/edge_check.py)."""

from __future__ import annotations

import numpy as np
import ompl.base as ob
from scipy.spatial import cKDTree

from services.motion.edge_check import BatchMotionValidator
from services.motion.global_planner import joint_space
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.model import load_robot


def test_batched_edges_answer_as_ompls_own_validator():
    """On 200 random edges through a wall of points, the batch validator accepts exactly
    the edges OMPL's DiscreteMotionValidator accepts, at the same resolution."""
    robot = load_robot()
    collision = RobotCollision(robot)
    xs, zs = np.meshgrid(np.arange(0.2, 0.7, 0.01), np.arange(0.2, 0.75, 0.01))
    wall = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], axis=1)
    scene = CollisionScene(tree=cKDTree(wall), margin_m=0.02)
    space = joint_space(robot.lower_rad, robot.upper_rad)
    info = ob.SpaceInformation(space)
    info.setStateValidityChecker(
        lambda s: collision.is_valid(np.array([s[i] for i in range(7)]), scene)
    )
    info.setStateValidityCheckingResolution(0.05 / space.getMaximumExtent())
    info.setup()
    batch = BatchMotionValidator(info, collision, scene)
    rng = np.random.default_rng(2)
    home = np.array(robot.spec.home_q)
    s1, s2 = space.allocState(), space.allocState()
    answers = []
    for _ in range(200):
        a, b = (np.clip(home + rng.normal(0.0, 0.8, 7), robot.lower_rad, robot.upper_rad)
                for _ in range(2))  # fmt: skip
        for i in range(7):
            s1[i], s2[i] = float(a[i]), float(b[i])
        if not info.isValid(s1):
            continue
        answers.append((info.checkMotion(s1, s2), batch.checkMotion(s1, s2)))
    ompl_says, batch_says = np.array(answers).T
    assert len(answers) > 50 and 0 < ompl_says.sum() < len(answers)
    np.testing.assert_array_equal(batch_says, ompl_says)
