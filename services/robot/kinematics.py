"""Forward and inverse kinematics of the Panda hand frame, fingers held at their open width.

Inverse kinematics is damped least squares on the SE(3) log error expressed in the hand
frame, with the arm joints clamped into their limits (shrunk by a small margin) after each
step. It is pure NumPy + Pinocchio on a 7-DoF model with the fingers locked, so one solve
takes about a millisecond. The solver state is shared per robot and is not thread-safe.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import blas, lapack

from services.robot.model import RobotModel

_FINGER_OPEN_M = 0.04  # each finger joint at its upper limit [m]
_DAMPING_SQ = 1e-4  # DLS damping lambda^2, far from singularities the step is Gauss-Newton
_MAX_STEP_RAD = 0.4  # largest joint change per iteration [rad]
_STALL_ITERS = 12  # give up when the error has not shrunk by 1 % over this many iterations


@dataclass
class _ArmChain:
    """The 7-DoF arm with locked fingers and its scratch data (one per robot model)."""

    robot: RobotModel
    model: pin.Model
    data: pin.Data
    hand_fid: int
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    shoulder_world: np.ndarray  # joint 2 origin, fixed for any q [m]
    reach_m: float  # upper bound on |hand origin - shoulder| [m]
    damping: np.ndarray  # (6, 6) DLS damping lambda^2 I, Fortran order for BLAS


_CHAINS: dict[int, _ArmChain] = {}


def _chain(robot: RobotModel) -> _ArmChain:
    """The cached locked-finger chain of `robot` (built on first use)."""
    chain = _CHAINS.get(id(robot))
    if chain is not None and chain.robot is robot:
        return chain
    full = robot.model
    finger_ids = [full.getJointId(name) for name in robot.spec.finger_joints]
    q_ref = robot.full_q(np.asarray(robot.spec.home_q), _FINGER_OPEN_M)
    model = pin.buildReducedModel(full, finger_ids, q_ref)
    data = model.createData()
    hand_fid = model.getFrameId(robot.spec.hand_frame)
    pin.framesForwardKinematics(model, data, np.asarray(robot.spec.home_q, float))
    shoulder = data.oMi[2].translation.copy()
    # Triangle inequality: the hand origin is never farther from joint 2 than the sum of
    # the joint offsets after it plus the hand frame offset.
    offsets = [np.linalg.norm(model.jointPlacements[j].translation) for j in range(3, 8)]
    hand_offset = np.linalg.norm(model.frames[hand_fid].placement.translation)
    chain = _ArmChain(
        robot=robot,
        model=model,
        data=data,
        hand_fid=hand_fid,
        lower_rad=model.lowerPositionLimit.copy(),
        upper_rad=model.upperPositionLimit.copy(),
        shoulder_world=shoulder,
        reach_m=float(sum(offsets) + hand_offset),
        damping=np.asfortranarray(_DAMPING_SQ * np.eye(6)),
    )
    _CHAINS[id(robot)] = chain
    return chain


def fk_hand(robot: RobotModel, arm_q: np.ndarray) -> np.ndarray:
    """Pose of the `panda_hand` frame in the world (= robot base) frame.

    Args:
        robot: the shared robot model.
        arm_q: 7 arm joint positions [rad].

    Returns:
        T_world_hand, a (4, 4) homogeneous transform [m].
    """
    chain = _chain(robot)
    pin.framesForwardKinematics(chain.model, chain.data, np.asarray(arm_q, float))
    return chain.data.oMf[chain.hand_fid].homogeneous.copy()


def hand_within_reach(robot: RobotModel, T_world_hand: np.ndarray, margin_m: float = 0.0) -> bool:
    """Cheap necessary condition for IK: the hand origin lies within the arm's reach sphere."""
    chain = _chain(robot)
    distance_m = math.dist(np.asarray(T_world_hand)[:3, 3].tolist(), chain.shoulder_world.tolist())
    return distance_m <= chain.reach_m + margin_m


def solve_ik(
    robot: RobotModel,
    T_world_hand: np.ndarray,
    q_seed: np.ndarray,
    *,
    pos_tol_m: float = 1e-3,
    rot_tol_rad: float = 1e-2,
    max_iters: int = 200,
    limit_margin_rad: float = 0.01,
) -> np.ndarray | None:
    """Arm joints that put the hand frame at `T_world_hand`, starting from `q_seed`.

    Args:
        robot: the shared robot model.
        T_world_hand: target (4, 4) pose of `panda_hand` in the world frame [m].
        q_seed: 7 arm joints to start from [rad]; clipped into the limits first.
        pos_tol_m: accepted position error of the hand origin [m].
        rot_tol_rad: accepted orientation error (angle of the residual rotation) [rad].
        max_iters: iteration budget; the solve also stops early once it stalls.
        limit_margin_rad: distance kept from every joint limit [rad].

    Returns:
        7 arm joints [rad] within the limits shrunk by `limit_margin_rad`, or None when the
        solve did not reach both tolerances (unreachable pose or a poor seed).
    """
    T_target = np.asarray(T_world_hand, float)
    if T_target.shape != (4, 4):
        raise ValueError(f"T_world_hand must be (4, 4), got {T_target.shape}")
    if not hand_within_reach(robot, T_target, margin_m=pos_tol_m):
        return None
    chain = _chain(robot)
    model, data, fid = chain.model, chain.data, chain.hand_fid
    lower = chain.lower_rad + limit_margin_rad
    upper = chain.upper_rad - limit_margin_rad
    target = pin.SE3(T_target[:3, :3], T_target[:3, 3])
    px, py, pz = T_target[:3, 3].tolist()
    damping = chain.damping
    q = np.minimum(np.maximum(np.asarray(q_seed, float), lower), upper)
    best_err = np.inf
    best_iter = 0
    for it in range(max_iters):
        # Forward kinematics of the joints and of the hand frame alone; the Jacobian's own
        # pass below recomputes the joint placements it needs from q.
        pin.forwardKinematics(model, data, q)
        current = pin.updateFramePlacement(model, data, fid)
        err_local = pin.log6(current.actInv(target)).vector  # [v; w] in the hand frame
        cx, cy, cz = current.translation.tolist()
        _, _, _, wx, wy, wz = err_local.tolist()
        pos_err_m = math.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2)
        rot_err_rad = math.sqrt(wx * wx + wy * wy + wz * wz)
        if pos_err_m < pos_tol_m and rot_err_rad < rot_tol_rad:
            return q
        total = pos_err_m + 0.1 * rot_err_rad
        if total < 0.99 * best_err:
            best_err, best_iter = total, it
        elif it - best_iter > _STALL_ITERS:
            return None
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        # J J^T + damping, upper triangle only: all that the Cholesky solve reads.
        JJt_damped = blas.dsyrk(1.0, J, beta=1.0, c=damping)
        _, y, info = lapack.dposv(JJt_damped, err_local, overwrite_a=1, overwrite_b=1)
        if info != 0:
            return None
        dq = np.dot(y, J)  # J^T y
        dq_list = dq.tolist()
        step = max(max(dq_list), -min(dq_list))
        if step > _MAX_STEP_RAD:
            dq *= _MAX_STEP_RAD / step
        dq += q
        q = np.minimum(np.maximum(dq, lower), upper)
    return None


def solve_ik_multi(
    robot: RobotModel,
    T_world_hand: np.ndarray,
    seeds: Sequence[np.ndarray],
    *,
    pos_tol_m: float = 1e-3,
    rot_tol_rad: float = 1e-2,
    max_iters: int = 200,
    limit_margin_rad: float = 0.01,
) -> np.ndarray | None:
    """`solve_ik` from each seed in turn; returns the first solution, or None if all fail."""
    for q_seed in seeds:
        q = solve_ik(
            robot,
            T_world_hand,
            q_seed,
            pos_tol_m=pos_tol_m,
            rot_tol_rad=rot_tol_rad,
            max_iters=max_iters,
            limit_margin_rad=limit_margin_rad,
        )
        if q is not None:
            return q
    return None


def seeds_toward(robot: RobotModel, target_world: np.ndarray) -> list[np.ndarray]:
    """IK seeds for a hand near `target_world` [m]: home with the base turned toward it, home.

    Args:
        robot: the shared robot model.
        target_world: a point near the wanted hand position, world frame [m].

    Returns:
        Two 7-joint seeds [rad].
    """
    home = np.asarray(robot.spec.home_q, float)
    turned = home.copy()
    yaw_rad = float(np.arctan2(target_world[1], target_world[0]))
    turned[0] = np.clip(yaw_rad, robot.lower_rad[0], robot.upper_rad[0])
    return [turned, home]
