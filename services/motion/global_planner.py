"""Collision-free joint-space motions with OMPL's RRTConnect.

The state space is the 7-D box of the arm's joint limits; a state is valid when
`RobotCollision.is_valid` accepts it against a `CollisionScene` (obstacle points in a
cKDTree, the table, the bin, an attached object, self-collision). Edges are checked at
a fixed joint-space resolution so the hand moves about 1 cm between checks, all states of
an edge in one batch (`BatchMotionValidator`, same states and answers as OMPL's own).

Queries are reproducible: before each one, OMPL's seed generator is reseeded from a hash
of the query (start, goal, obstacle points, clearances, attached object), so the same
request gives the same path in any process. OMPL draws every planner's and sampler's seed
from that generator (`ompl::RNG::setSeed`), and all of them are created inside the query.
A query that runs into a time limit (RRTConnect's or the shortcutting budget) depends on
the machine's speed and may still differ between runs.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from protocol.errors import ConfigError, InvalidRequest, PlanningFailed
from services.motion.edge_check import BatchMotionValidator, state_array
from services.motion.timing import densify
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.model import RobotModel

ou.setLogLevel(ou.LOG_WARN)  # OMPL's per-query INFO lines would flood service logs

_LIMIT_TOL_RAD = 1e-4  # a start this far outside a joint limit is clamped, not rejected


@dataclass(frozen=True)
class GlobalPlannerConfig:
    """Limits of one joint-space query.

    Attributes:
        time_limit_s: RRTConnect time budget per query [s].
        simplify_time_s: path shortcutting/smoothing budget per query [s]; a safety net
            only, since a query that reaches it depends on the machine's speed.
        check_resolution_rad: longest joint-space step between state checks [rad]
            (Euclidean over 7 joints; 0.01 rad moves the hand about 1 cm at full reach).
        range_rad: RRTConnect extension length [rad]; 0 leaves OMPL's default.
        waypoint_step_rad: largest joint step between returned waypoints [rad].
        seed: mixed into the per-query hash that seeds OMPL; 0 keeps OMPL's own random
            seed (queries are then not reproducible).
        max_shortcut_passes: shortcutting passes per query; a fixed count, not only the
            time budget, keeps the result independent of the machine's speed.
    """

    time_limit_s: float = 2.0
    simplify_time_s: float = 1.0  # a safety net: the pass count below bounds the work
    check_resolution_rad: float = 0.01
    range_rad: float = 0.0
    waypoint_step_rad: float = 0.05
    seed: int = 1  # any non-zero value makes queries reproducible
    max_shortcut_passes: int = 4  # passes stop earlier once one shortens the path < 2 %

    def __post_init__(self) -> None:
        positive = ("time_limit_s", "check_resolution_rad", "waypoint_step_rad")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0", field=name, value=getattr(self, name))
        if self.simplify_time_s < 0.0 or self.range_rad < 0.0:
            raise ConfigError("simplify_time_s and range_rad must be >= 0")
        if self.seed < 0 or self.max_shortcut_passes < 0:
            raise ConfigError("seed and max_shortcut_passes must be >= 0")


@dataclass(frozen=True)
class JointPath:
    """A collision-checked joint path.

    Attributes:
        q_rad: waypoints [rad], (N, 7), consecutive rows at most `waypoint_step_rad` apart.
        plan_time_s: RRTConnect time [s].
        simplify_time_s: shortcutting time [s].
        state_checks: number of validity checks the query made.
    """

    q_rad: np.ndarray
    plan_time_s: float
    simplify_time_s: float
    state_checks: int


class GlobalPlanner:
    """RRTConnect between two arm configurations in a `CollisionScene`.

    Args:
        robot: shared robot model (joint limits).
        collision: capsule model used for every validity check.
        config: query limits.
    """

    def __init__(
        self, robot: RobotModel, collision: RobotCollision, config: GlobalPlannerConfig
    ) -> None:
        self.robot = robot
        self.collision = collision
        self.config = config
        self._lower, self._upper = robot.lower_rad, robot.upper_rad

    def _checked_q(self, name: str, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise InvalidRequest(f"{name} must be 7 finite joint angles [rad]", shape=q.shape)
        outside = (q < self._lower - _LIMIT_TOL_RAD) | (q > self._upper + _LIMIT_TOL_RAD)
        if outside.any():
            raise InvalidRequest(
                f"{name} is outside the joint limits",
                joints=np.flatnonzero(outside).tolist(),
                q_rad=np.round(q, 4).tolist(),
                lower_rad=self._lower.tolist(),
                upper_rad=self._upper.tolist(),
            )
        return np.clip(q, self._lower, self._upper)

    def plan(self, start_q: np.ndarray, goal_q: np.ndarray, scene: CollisionScene) -> JointPath:
        """A collision-free path from `start_q` to `goal_q` [rad].

        Raises:
            InvalidRequest: a configuration is malformed or outside the joint limits.
            PlanningFailed: start or goal in collision, or no path within the time limit;
                the evidence names which clearances failed and the time spent.
        """
        start = self._checked_q("start_q", start_q)
        goal = self._checked_q("goal_q", goal_q)
        start_ok = self.collision.is_valid(start, scene)
        goal_ok = self.collision.is_valid(goal, scene)
        if not (start_ok and goal_ok):
            which = "start" if not start_ok else "goal"
            raise PlanningFailed(
                f"{which} configuration is in collision",
                start_valid=start_ok,
                goal_valid=goal_ok,
                start_clearance_m=self.collision.diagnose(start, scene),
                goal_clearance_m=self.collision.diagnose(goal, scene),
                margin_m=scene.margin_m,
                time_s=0.0,
            )
        if np.max(np.abs(goal - start)) < 1e-6:
            return JointPath(np.stack([start, goal]), 0.0, 0.0, 0)

        checks = [0]

        def is_valid(state) -> bool:
            checks[0] += 1
            return self.collision.is_valid(state_array(state, 7), scene)

        if self.config.seed:
            _seed_ompl(query_seed(start, goal, scene, self.config.seed))
        space = joint_space(self._lower, self._upper)
        setup = og.SimpleSetup(space)
        setup.setStateValidityChecker(is_valid)
        info = setup.getSpaceInformation()
        info.setStateValidityCheckingResolution(
            self.config.check_resolution_rad / space.getMaximumExtent()
        )
        edges = BatchMotionValidator(info, self.collision, scene)
        info.setMotionValidator(edges)
        start_state, goal_state = space.allocState(), space.allocState()
        for i in range(7):
            start_state[i] = float(start[i])
            goal_state[i] = float(goal[i])
        setup.setStartAndGoalStates(start_state, goal_state)
        direct = densify(np.stack([start, goal]), self.config.check_resolution_rad)
        if self.collision.all_valid(direct[1:-1], scene):
            # The straight joint-space segment is free: no sampling, no detour.
            path = densify(np.stack([start, goal]), self.config.waypoint_step_rad)
            return JointPath(path, 0.0, 0.0, len(direct) - 2)
        planner = og.RRTConnect(info)
        if self.config.range_rad > 0.0:
            planner.setRange(self.config.range_rad)
        setup.setPlanner(planner)

        t0 = time.perf_counter()
        setup.solve(self.config.time_limit_s)
        plan_time_s = time.perf_counter() - t0
        if not setup.haveExactSolutionPath():
            raise PlanningFailed(
                "RRTConnect found no collision-free path within the time limit",
                start_valid=True,
                goal_valid=True,
                time_s=round(plan_time_s, 3),
                time_limit_s=self.config.time_limit_s,
                state_checks=checks[0] + edges.state_checks,
                margin_m=scene.margin_m,
            )
        path = setup.getSolutionPath()
        simplify_time_s = _shortcut(
            info, path, self.config.simplify_time_s, self.config.max_shortcut_passes
        )
        vertices = np.array(
            [[path.getState(k)[i] for i in range(7)] for k in range(path.getStateCount())]
        )
        vertices[0], vertices[-1] = start, goal
        return JointPath(
            densify(vertices, self.config.waypoint_step_rad),
            plan_time_s,
            simplify_time_s,
            checks[0] + edges.state_checks,
        )


def query_seed(start: np.ndarray, goal: np.ndarray, scene: CollisionScene, salt: int) -> int:
    """A non-zero 32-bit seed from everything that defines one query.

    Args:
        start: start joints [rad], (7,).
        goal: goal joints [rad], (7,).
        scene: obstacles and clearances of the query.
        salt: the planner's configured seed.
    """
    h = hashlib.blake2b(digest_size=8)
    h.update(np.int64(salt).tobytes())
    h.update(np.ascontiguousarray(start, np.float64).tobytes())
    h.update(np.ascontiguousarray(goal, np.float64).tobytes())
    if scene.tree is not None:
        h.update(np.ascontiguousarray(scene.tree.data, np.float64).tobytes())
    if scene.attached_hand_m is not None:
        h.update(np.ascontiguousarray(scene.attached_hand_m, np.float64).tobytes())
    numbers = (
        scene.margin_m,
        np.nan if scene.table_z_m is None else scene.table_z_m,
        scene.table_margin_m,
        scene.self_margin_m,
        scene.finger_m,
        scene.attached_radius_m,
        float(scene.attached_vs_table),
    )
    h.update(np.array(numbers, np.float64).tobytes())
    h.update(",".join(sorted(scene.exclude_links)).encode())
    return int.from_bytes(h.digest(), "little") % (2**32 - 1) + 1


def _seed_ompl(seed: int) -> None:
    """Reseed OMPL's generator of RNG seeds; every RNG created afterwards follows from it.

    OMPL logs an error when it is reseeded after its first RNG was created, because RNGs
    that already exist keep their state; each query here creates its own, so the message
    does not apply and is silenced for this call.
    """
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(seed)
    finally:
        ou.setLogLevel(level)


def joint_space(lower_rad: np.ndarray, upper_rad: np.ndarray) -> ob.RealVectorStateSpace:
    """OMPL's 7-D joint space bounded by the joint limits [rad]."""
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(lower_rad[i]))
        bounds.setHigh(i, float(upper_rad[i]))
    space.setBounds(bounds)
    return space


def _shortcut(
    info: ob.SpaceInformation, path: og.PathGeometric, budget_s: float, max_passes: int
) -> float:
    """Drop redundant vertices and shortcut `path` in place, at most `max_passes` passes and
    until `budget_s` [s] is spent.

    OMPL's `simplify` overruns its time limit by 2-4x here (each pass checks many long
    edges), so the passes run one by one and stop once a pass no longer shortens the path.

    Returns:
        Time spent [s].
    """
    t0 = time.perf_counter()
    if budget_s <= 0.0:
        return 0.0
    simplifier = og.PathSimplifier(info)
    simplifier.reduceVertices(path)
    length = path.length()
    for _ in range(max_passes):
        if time.perf_counter() - t0 >= budget_s:
            break
        simplifier.partialShortcutPath(path)
        simplifier.reduceVertices(path)
        if path.length() > 0.98 * length:
            break
        length = path.length()
    return time.perf_counter() - t0
