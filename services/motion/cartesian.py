"""Straight-line moves of the `panda_hand` frame with Pink differential IK.

The line from the current hand pose to a goal pose is cut into targets `step_m` apart
(orientation interpolated on SO(3)); Pink drives a FrameTask on `panda_hand` to each
target under the joint limits (ConfigurationLimit, daqp QP solver). The result is then
verified, not trusted: every waypoint's hand position must stay within
`max_deviation_m` of the line, its orientation within `max_rotation_error_rad`, the
last waypoint must reach the goal, and every joint-space step must be collision-free.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pink
import pinocchio as pin
from pink.limits import ConfigurationLimit

from protocol.errors import ConfigError, PlanningFailed
from services.motion.timing import densify
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.model import RobotModel

_FINGER_OPEN_M = 0.04  # finger joints are locked here; they do not affect the hand frame


@dataclass(frozen=True)
class CartesianConfig:
    """Tracking and verification limits of a straight-line hand move.

    Attributes:
        step_m: spacing of the line targets [m].
        dt_s: Pink integration step [s] (only scales the QP velocities).
        max_iters_per_step: Pink iterations allowed to converge on one target.
        converge_tol_m: position error at which a target counts as reached [m].
        goal_tol_m: allowed position error at the end of the line [m].
        max_deviation_m: allowed distance of any waypoint's hand from the line [m].
        max_rotation_error_rad: allowed orientation error of any waypoint [rad].
        damping: Pink's Tikhonov damping, keeps the redundant joint still.
        check_step_rad: largest joint step between collision checks [rad].
    """

    step_m: float = 0.005
    dt_s: float = 0.01
    max_iters_per_step: int = 10
    converge_tol_m: float = 5e-4
    goal_tol_m: float = 2e-3
    max_deviation_m: float = 0.01
    max_rotation_error_rad: float = 0.05
    damping: float = 1e-6
    check_step_rad: float = 0.01

    def __post_init__(self) -> None:
        for name in ("step_m", "dt_s", "converge_tol_m", "goal_tol_m", "max_deviation_m"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0", field=name, value=getattr(self, name))
        if self.max_iters_per_step < 1:
            raise ConfigError("max_iters_per_step must be >= 1")


@dataclass(frozen=True)
class CartesianPath:
    """A verified straight-line joint path.

    Attributes:
        q_rad: waypoints [rad], (N, 7), the first row is the start configuration.
        max_deviation_m: largest hand distance from the line over all waypoints [m].
        max_rotation_error_rad: largest hand orientation error over all waypoints [rad].
        plan_time_s: time spent [s].
    """

    q_rad: np.ndarray
    max_deviation_m: float
    max_rotation_error_rad: float
    plan_time_s: float


class CartesianPlanner:
    """Straight hand lines for grasp approaches and lifts.

    Args:
        robot: shared robot model.
        collision: capsule model used to check every step.
        config: tracking and verification limits.
    """

    def __init__(
        self, robot: RobotModel, collision: RobotCollision, config: CartesianConfig
    ) -> None:
        self.robot = robot
        self.collision = collision
        self.config = config
        finger_ids = [robot.model.getJointId(name) for name in robot.spec.finger_joints]
        q_ref = robot.full_q(np.asarray(robot.spec.home_q), _FINGER_OPEN_M)
        self._model = pin.buildReducedModel(robot.model, finger_ids, q_ref)
        self._data = self._model.createData()
        self._hand = robot.spec.hand_frame
        self._hand_fid = self._model.getFrameId(self._hand)
        self._limits = [ConfigurationLimit(self._model)]
        self._lower = self._model.lowerPositionLimit.copy()
        self._upper = self._model.upperPositionLimit.copy()

    def hand_pose(self, arm_q: np.ndarray) -> pin.SE3:
        """T_world_hand of `arm_q` [rad]."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(arm_q, float))
        return self._data.oMf[self._hand_fid].copy()

    def offset(
        self, start_q: np.ndarray, translation_m: np.ndarray, scene: CollisionScene, *, frame: str
    ) -> CartesianPath:
        """Move the hand by `translation_m` [m], expressed in `frame` ("world" or "hand")."""
        start = self.hand_pose(start_q)
        offset = np.asarray(translation_m, float)
        if frame == "hand":
            offset = start.rotation @ offset
        elif frame != "world":
            raise ValueError(f"frame must be 'world' or 'hand', got {frame!r}")
        goal = pin.SE3(start.rotation, start.translation + offset)
        return self.line(start_q, goal.homogeneous, scene)

    def line(
        self, start_q: np.ndarray, T_world_goal: np.ndarray, scene: CollisionScene
    ) -> CartesianPath:
        """Joint path that moves the hand on a straight line to `T_world_goal`.

        Args:
            start_q: arm joints at the start [rad], (7,).
            T_world_goal: goal pose of `panda_hand` in the world frame, (4, 4) [m].
            scene: obstacles every step must clear.

        Raises:
            PlanningFailed: the QP failed, the hand left the line, missed the goal, or a
                step is in collision; the evidence says which and by how much.
        """
        t0 = time.perf_counter()
        cfg = self.config
        q = np.clip(np.asarray(start_q, float), self._lower, self._upper)
        start = self.hand_pose(q)
        goal = pin.SE3(np.asarray(T_world_goal, float))
        length_m = float(np.linalg.norm(goal.translation - start.translation))
        n_steps = max(1, int(np.ceil(length_m / cfg.step_m)))
        rel = pin.log3(start.rotation.T @ goal.rotation)
        task = pink.FrameTask(self._hand, position_cost=1.0, orientation_cost=0.5)
        configuration = pink.Configuration(self._model, self._data, q)
        path = [q]
        for k in range(1, n_steps + 1):
            s = k / n_steps
            target = pin.SE3(
                start.rotation @ pin.exp3(s * rel),
                (1 - s) * start.translation + s * goal.translation,
            )
            task.set_target(target)
            iters = cfg.max_iters_per_step * (5 if k == n_steps else 1)
            for _ in range(iters):
                try:
                    velocity = pink.solve_ik(
                        configuration,
                        [task],
                        cfg.dt_s,
                        solver="daqp",
                        damping=cfg.damping,
                        limits=self._limits,
                        safety_break=False,
                    )
                except pink.exceptions.PinkError as exc:
                    raise PlanningFailed(
                        "Pink differential IK failed on the Cartesian line",
                        step=k,
                        steps=n_steps,
                        reason=type(exc).__name__,
                    ) from exc
                q = np.clip(configuration.integrate(velocity, cfg.dt_s), self._lower, self._upper)
                configuration.update(q)
                reached = configuration.get_transform_frame_to_world(self._hand)
                error_m = float(np.linalg.norm(reached.translation - target.translation))
                if error_m < cfg.converge_tol_m:
                    break
            if error_m > cfg.max_deviation_m:  # no point tracking the rest of the line
                raise PlanningFailed(
                    "the hand cannot follow the straight line (joint limits or reach)",
                    step=k,
                    steps=n_steps,
                    length_m=round(length_m, 4),
                    tracking_error_m=round(error_m, 4),
                )
            path.append(q)
        q_path = np.array(path)
        deviation_m, rotation_rad, goal_error_m = self._tracking(q_path, start, goal, rel)
        evidence = {
            "length_m": round(length_m, 4),
            "max_deviation_m": round(deviation_m, 4),
            "max_rotation_error_rad": round(rotation_rad, 4),
            "goal_error_m": round(goal_error_m, 4),
        }
        if deviation_m > cfg.max_deviation_m or rotation_rad > cfg.max_rotation_error_rad:
            raise PlanningFailed("the hand left the straight line", **evidence)
        if goal_error_m > cfg.goal_tol_m:
            raise PlanningFailed("the Cartesian move stopped short of its goal", **evidence)
        dense = densify(q_path, cfg.check_step_rad)
        i = self.collision.first_invalid(dense, scene)
        if i is not None:
            raise PlanningFailed(
                "the Cartesian move collides",
                fraction_done=round(i / max(1, len(dense) - 1), 3),
                clearance_m=self.collision.diagnose(dense[i], scene),
                **evidence,
            )
        return CartesianPath(q_path, deviation_m, rotation_rad, time.perf_counter() - t0)

    def _tracking(
        self, q_path: np.ndarray, start: pin.SE3, goal: pin.SE3, rel: np.ndarray
    ) -> tuple[float, float, float]:
        """Largest line deviation [m], orientation error [rad] and final goal error [m]."""
        p0, p1 = start.translation, goal.translation
        d = p1 - p0
        deviation, rotation = 0.0, 0.0
        for q in q_path:
            pose = self.hand_pose(q)
            t = np.clip(np.dot(pose.translation - p0, d) / max(np.dot(d, d), 1e-12), 0.0, 1.0)
            deviation = max(deviation, float(np.linalg.norm(pose.translation - (p0 + t * d))))
            expected = start.rotation @ pin.exp3(t * rel)
            rotation = max(rotation, float(np.linalg.norm(pin.log3(expected.T @ pose.rotation))))
        goal_error = float(np.linalg.norm(self.hand_pose(q_path[-1]).translation - p1))
        return deviation, rotation, goal_error
