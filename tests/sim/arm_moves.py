"""Test helpers that drive the simulated arm: top-down IK and smooth joint moves."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.sim.simulator import TrajectorySegment

R_TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # panda_hand z pointing down [world]


def ik(robot, tcp_m, q0, R_world_hand=R_TOP_DOWN) -> np.ndarray:
    """Damped least squares on `panda_hand` for a TCP position [m] and hand rotation."""
    fid = robot.frame_id("panda_hand")
    target = pin.SE3(R_world_hand, np.asarray(tcp_m) - R_world_hand[:, 2] * 0.1034)
    data, q = robot.model.createData(), np.array(q0, float)
    for _ in range(300):
        pin.framesForwardKinematics(robot.model, data, robot.full_q(q))
        err = pin.log6(data.oMf[fid].actInv(target)).vector
        if np.linalg.norm(err) < 1e-6:
            break
        J = pin.computeFrameJacobian(robot.model, data, robot.full_q(q), fid, pin.LOCAL)[:, :7]
        q = np.clip(
            q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err),
            robot.lower_rad,
            robot.upper_rad,
        )
    if np.linalg.norm(err) > 1e-4:
        raise RuntimeError(f"IK did not converge for {tcp_m}: error {np.linalg.norm(err)}")
    return q


def move(q_from, q_to, duration_s: float, gripper: str = "none", samples: int = 25):
    """Rest-to-rest quintic (minimum-jerk) line from `q_from`, `samples` samples from t = 0."""
    s = np.linspace(0.0, 1.0, samples)
    r = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    return TrajectorySegment(s * duration_s, np.outer(1 - r, q_from) + np.outer(r, q_to), gripper)
