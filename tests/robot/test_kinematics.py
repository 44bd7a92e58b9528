"""Forward and inverse kinematics of the Panda hand frame."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.robot.kinematics import (
    fk_hand,
    hand_within_reach,
    seeds_toward,
    solve_ik,
    solve_ik_multi,
)
from services.robot.model import RobotModel, load_robot


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    """The shared Panda model."""
    return load_robot()


def _pose_error(robot: RobotModel, q: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Position [m] and rotation [rad] error of the hand at q against T."""
    T_q = fk_hand(robot, q)
    rot = pin.log3(T_q[:3, :3].T @ T[:3, :3])
    return float(np.linalg.norm(T_q[:3, 3] - T[:3, 3])), float(np.linalg.norm(rot))


def test_fk_hand_matches_full_model(robot: RobotModel) -> None:
    """fk_hand equals the full 9-DoF model's panda_hand placement at the same arm joints."""
    q = np.array(robot.spec.home_q) + 0.1
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.full_q(q, 0.02))
    expected = data.oMf[robot.frame_id(robot.spec.hand_frame)].homogeneous
    np.testing.assert_allclose(fk_hand(robot, q), expected, atol=1e-12)


def test_random_reachable_poses_are_solved_within_limits(robot: RobotModel) -> None:
    """IK of FK(random q) reaches both tolerances for >= 90 % of poses, always within limits."""
    rng = np.random.default_rng(7)
    lower, upper = robot.lower_rad, robot.upper_rad
    solved = 0
    for _ in range(40):
        T = fk_hand(robot, rng.uniform(lower + 0.1, upper - 0.1))
        seeds = [*seeds_toward(robot, T[:3, 3]), *rng.uniform(lower, upper, (2, 7))]
        q = solve_ik_multi(robot, T, seeds)
        if q is None:
            continue
        solved += 1
        pos_err_m, rot_err_rad = _pose_error(robot, q, T)
        assert pos_err_m < 1e-3 and rot_err_rad < 1e-2
        assert np.all(q >= lower + 0.01 - 1e-12) and np.all(q <= upper - 0.01 + 1e-12)
    assert solved >= 36


def test_nearby_seed_converges_with_one_call(robot: RobotModel) -> None:
    """solve_ik from a seed 0.2 rad off the answer converges to the requested tolerance."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        q_true = rng.uniform(robot.lower_rad + 0.3, robot.upper_rad - 0.3)
        T = fk_hand(robot, q_true)
        q = solve_ik(robot, T, q_true + rng.uniform(-0.2, 0.2, 7), pos_tol_m=1e-4)
        assert q is not None
        assert _pose_error(robot, q, T)[0] < 1e-4


def test_top_down_table_poses_are_solved(robot: RobotModel) -> None:
    """Top-down hand poses over the near table (x 0.3..0.65, y +-0.3, z 0.1..0.2) are all solved."""
    rng = np.random.default_rng(11)
    for _ in range(30):
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        T = np.eye(4)
        T[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.0, yaw) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [rng.uniform(0.3, 0.65), rng.uniform(-0.3, 0.3), rng.uniform(0.1, 0.2)]
        assert solve_ik_multi(robot, T, seeds_toward(robot, T[:3, 3])) is not None


def test_pose_two_metres_away_returns_none(robot: RobotModel) -> None:
    """A hand pose 2 m from the base is outside the reach sphere: no solution."""
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.3]
    assert not hand_within_reach(robot, T)
    assert solve_ik(robot, T, np.array(robot.spec.home_q)) is None


def test_bad_pose_shape_raises(robot: RobotModel) -> None:
    """A target that is not 4 x 4 is a caller error."""
    with pytest.raises(ValueError, match="4, 4"):
        solve_ik(robot, np.eye(3), np.array(robot.spec.home_q))


def _plain_dls(robot: RobotModel, T: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
    """The damped least squares loop written plainly: full frame FK, the frame Jacobian with
    its own FK, a dense damped normal matrix (the reference for `solve_ik`'s defaults)."""
    from scipy.linalg import lapack

    from services.robot.kinematics import _chain

    if not hand_within_reach(robot, T, margin_m=1e-3):
        return None
    chain = _chain(robot)
    model, data, fid = chain.model, chain.data, chain.hand_fid
    lower, upper = chain.lower_rad + 0.01, chain.upper_rad - 0.01
    target = pin.SE3(T[:3, :3], T[:3, 3])
    q = np.minimum(np.maximum(np.asarray(q_seed, float), lower), upper)
    best_err, best_iter = np.inf, 0
    for it in range(200):
        pin.framesForwardKinematics(model, data, q)
        current = data.oMf[fid]
        err = pin.log6(current.actInv(target)).vector
        pos_err = float(np.linalg.norm(T[:3, 3] - current.translation))
        rot_err = float(np.linalg.norm(err[3:]))
        if pos_err < 1e-3 and rot_err < 1e-2:
            return q
        total = pos_err + 0.1 * rot_err
        if total < 0.99 * best_err:
            best_err, best_iter = total, it
        elif it - best_iter > 12:
            return None
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        _, y, info = lapack.dposv(J @ J.T + 1e-4 * np.eye(6), err)
        if info != 0:
            return None
        dq = J.T @ y
        step = float(np.abs(dq).max())
        if step > 0.4:
            dq *= 0.4 / step
        q = np.minimum(np.maximum(q + dq, lower), upper)
    return None


def test_solve_ik_returns_the_plain_loops_joints_bit_for_bit(robot: RobotModel) -> None:
    """solve_ik gives exactly the plain DLS loop's answer (same joints to the last bit, same
    failures) from near and far seeds, so its shortcuts change no grasp or motion plan."""
    rng = np.random.default_rng(13)
    lower, upper = robot.lower_rad, robot.upper_rad
    outcomes = []
    for _ in range(40):
        q_true = rng.uniform(lower + 0.1, upper - 0.1)
        T = fk_hand(robot, q_true)
        for q_seed in (q_true + rng.uniform(-0.3, 0.3, 7), rng.uniform(lower, upper)):
            got, expected = solve_ik(robot, T, q_seed), _plain_dls(robot, T, q_seed)
            outcomes.append(expected is not None)
            assert (got is None) == (expected is None)
            if got is not None:
                assert np.array_equal(got, expected)
    assert 0 < sum(outcomes) < len(outcomes)  # both successes and failures were compared
