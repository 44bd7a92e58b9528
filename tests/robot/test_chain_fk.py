"""Tests of batched forward kinematics (services/robot/chain_fk.py)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.robot.chain_fk import ChainFK
from services.robot.model import load_robot


@pytest.mark.parametrize("count", [1, 2, 40])
def test_placements_match_pinocchio(count):
    """Every joint placement of random configurations equals Pinocchio's to 1e-12."""
    robot = load_robot()
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(count)
    arm = rng.uniform(robot.lower_rad, robot.upper_rad, (count, 7))
    q = np.column_stack([arm, rng.uniform(0.0, 0.04, (count, 2))])
    placements = ChainFK(model).placements(q)
    assert placements.shape == (count, model.njoints, 4, 4)
    for k in range(count):
        pin.forwardKinematics(model, data, q[k])
        expected = np.array([m.homogeneous for m in data.oMi])
        np.testing.assert_allclose(placements[k], expected, rtol=0.0, atol=1e-12)
