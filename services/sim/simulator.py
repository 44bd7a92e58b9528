"""The simulated cell: one scene on MuJoCo physics, observed and driven like the real robot.

`Simulator.execute` runs joint trajectories on the position servos at the physics rate,
then the gripper command; what is held, in the bin or dropped is read from physics state.

Execution accepts what a real controller would (`services/robot/trajectory.py`): every
segment is checked before the first physics step, against the Panda's unscaled position,
velocity, acceleration and jerk limits, for finite values and increasing times, and for a
start at the measured joints (segment 0) or at the previous segment's end (the others);
a violation raises `TrajectoryRejected` and the arm does not move. The arm then follows
each segment's own spline (the clamped cubic through its samples), with the spline's
derivative as velocity feed-forward.

A later segment is not blended onto the arm when contact has pushed the arm off the plan:
execution stops before it with the offset in the outcome's reason. The outcome reports the
largest offset between the measured joints and a segment's first sample
(`ExecutionOutcome.start_offset_max_rad`); `benchmarks/segment_offsets.py` prints it over
demo episodes, `results/segment_offsets.txt` holds its output, and `START_TOLERANCE_RAD`
leaves a margin above it. The servo target is continuous across segments either way (each
starts where the previous one's target ended); the offset is a tracking error the joint
impedance absorbs, as on the real arm.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np
from scipy.interpolate import CubicSpline

from protocol.errors import InvalidRequest
from services.robot.model import RobotModel
from services.robot.trajectory import JointLimits, check_request_size, check_trajectory
from services.sim.camera import Camera, Frame
from services.sim.scene import Pose, Scene
from services.sim.world import (
    FINGER_CLOSED_CTRL_M,
    FINGER_OPEN_CTRL_M,
    build_model,
    object_body_name,
)

# Arm pose for observation: turned toward the bin side and folded, out of the camera's view
# of the table (checked by tests/sim/test_simulator.py).
OBSERVE_Q = (-2.5, 0.5, 0.0, -2.3, 0.0, 2.8, 0.785)  # [rad]

HOLD_AFTER_MOTION_S = 0.3  # settle at the last waypoint before the gripper command [s]
GRIPPER_TIMEOUT_S = 1.5
GRIPPER_MIN_S = 0.15
GRIPPER_STILL_M_S = 2e-3  # finger speed below which the gripper is done [m/s]
GRIPPER_STILL_S = 0.05  # the fingers are done once this slow for this long [s]
CHECK_PERIOD_S = 0.02  # arm contact force and the deadline checked this often; tracking batches [s]
TRACKING_LIMIT_RAD = 0.15  # abort: the arm cannot follow the commanded trajectory
BIN_STACK_HEIGHT_M = 0.40  # objects over the bin floor up to this height are in the bin [m]
ARM_CONTACT_LIMIT_N = 60.0  # abort: the robot pushes this hard on the table, bin or itself [N]
# A segment's first sample must be this close to the measured joints [rad]; above the
# offsets contact leaves at segment starts in demo episodes (module docstring).
START_TOLERANCE_RAD = 0.01


@dataclass(frozen=True)
class TrajectorySegment:
    """A joint trajectory for the arm, then a gripper command.

    The arm follows the clamped cubic spline through the samples
    (`services.robot.trajectory.trajectory_spline`); a single sample holds still.
    `Simulator.execute` checks times, values and limits (`check_trajectory`).

    Attributes:
        times_s: sample times from the segment start [s], (N,), 0 first, increasing.
        q_rad: arm joint samples [rad], (N, 7).
        gripper_after: "open", "close" or "none", run after the arm settles.
    """

    times_s: np.ndarray
    q_rad: np.ndarray
    gripper_after: Literal["open", "close", "none"] = "none"

    def __post_init__(self) -> None:
        times = np.asarray(self.times_s, float).reshape(-1)
        q = np.asarray(self.q_rad, float)
        if q.ndim != 2 or q.shape != (times.size, 7) or times.size == 0:
            raise InvalidRequest(
                f"q_rad must be (N, 7) with N = len(times_s) >= 1, got {q.shape}",
                field="q_rad",
            )
        if self.gripper_after not in ("open", "close", "none"):
            raise InvalidRequest(
                f"gripper_after must be 'open', 'close' or 'none', got {self.gripper_after!r}",
                field="gripper_after",
            )
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "q_rad", q)


@dataclass(frozen=True)
class ExecutionOutcome:
    """What physics says after a list of segments ran.

    Attributes:
        held_object_id: object touching both finger pads at the end, or None.
        grasped_after_close: object between both fingers right after the last "close"
            command (None if none was closed on or no close command ran).
        in_bin_ids: objects whose centre of mass lies inside the bin.
        dropped_ids: objects neither on the table, nor in the bin, nor held.
        final_q_rad: arm joints at the end [rad], (7,).
        tracking_error_max_rad: largest |commanded - measured| joint error during motion.
        segments_done: how many segments ran to completion.
        reason: why execution stopped early, or "" when everything ran.
        object_poses: T_world_object (4, 4) of every object at the end.
        start_offset_max_rad: largest |measured - first sample| joint offset at the start
            of a segment that was reached [rad].
    """

    held_object_id: int | None
    grasped_after_close: int | None
    in_bin_ids: tuple[int, ...]
    dropped_ids: tuple[int, ...]
    final_q_rad: np.ndarray
    tracking_error_max_rad: float
    segments_done: int
    reason: str = ""
    object_poses: dict[int, np.ndarray] = field(default_factory=dict)
    start_offset_max_rad: float = 0.0

    @property
    def ok(self) -> bool:
        """True when every segment ran without an abort."""
        return not self.reason


class Simulator:
    """MuJoCo world of one scene with the Panda.

    Args:
        scene: the scene to simulate (object poses are the initial state).
        robot: shared robot model; the MuJoCo robot is built from it.
        width: camera image width [pixels].
        height: camera image height [pixels].
    """

    def __init__(
        self,
        scene: Scene,
        robot: RobotModel,
        width: int = 640,
        height: int = 480,
        sleep: bool = True,
    ):
        self.scene, self.robot = scene, robot
        self.model = build_model(scene, robot, sleep)
        self.data = mujoco.MjData(self.model)
        self._size = (width, height)
        self._camera: Camera | None = None
        m = self.model
        self._arm_qpos = np.array([m.jnt_qposadr[self._jid(n)] for n in robot.spec.arm_joints])
        self._arm_dof = np.array([m.jnt_dofadr[self._jid(n)] for n in robot.spec.arm_joints])
        fingers = robot.spec.finger_joints
        self._finger_qpos = np.array([m.jnt_qposadr[self._jid(n)] for n in fingers])
        self._finger_dof = np.array([m.jnt_dofadr[self._jid(n)] for n in fingers])
        # kv / kp of each arm servo [s]: how far the target must lead to cancel damping lag.
        self._lead_s = m.actuator_biasprm[:7, 2] / m.actuator_biasprm[:7, 1]
        self._limits = JointLimits.panda(robot)  # the controller's, unscaled
        self._object_body = {
            o.id: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, object_body_name(o.id))
            for o in scene.objects
        }
        self._body_object = {b: oid for oid, b in self._object_body.items()}
        self._object_qpos = {
            oid: m.jnt_qposadr[m.body_jntadr[b]] for oid, b in self._object_body.items()
        }
        finger_bodies = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
            for n in ("panda_leftfinger", "panda_rightfinger")
        ]
        self._finger_bodies = tuple(finger_bodies)
        robot_names = [f"panda_link{i}" for i in range(8)] + [
            "panda_leftfinger",
            "panda_rightfinger",
        ]
        robot_bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in robot_names]
        self._geom_robot = np.isin(m.geom_bodyid, robot_bodies)  # (ngeom,) on the arm
        self._geom_static = m.geom_bodyid == 0  # (ngeom,) on the world body
        if m.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            raise ValueError("the arm's contact force check reads elliptic-cone contacts")
        first_q = int(self._arm_qpos[0])
        if not np.array_equal(self._arm_qpos, np.arange(first_q, first_q + 7)):
            raise ValueError("the arm's joints must be consecutive in qpos")
        self._arm_view = self.data.qpos[first_q : first_q + 7]  # a view: measured joints
        self._chunk_start = mujoco.MjData(m)  # `_track`'s copy of the state at a chunk start
        self.reset()

    def _jid(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)

    # --- state -------------------------------------------------------------------------
    def reset(
        self, arm_q: Sequence[float] | None = None, poses: Mapping[int, Pose] | None = None
    ) -> None:
        """Objects back to the scene poses at rest, arm at `arm_q` (default home), open hand.

        Args:
            arm_q: arm joints [rad]; the robot's home pose when None.
            poses: object id -> pose replacing the scene file's (a perturbed initial state,
                `services.sim.perturb`); objects not in it take the scene's pose.
        """
        mujoco.mj_resetData(self.model, self.data)
        for obj in self.scene.objects:
            adr = self._object_qpos[obj.id]
            pose = obj.pose if poses is None else poses.get(obj.id, obj.pose)
            self.data.qpos[adr : adr + 3] = pose.position_m
            self.data.qpos[adr + 3 : adr + 7] = pose.quat_wxyz
        q = np.asarray(self.robot.spec.home_q if arm_q is None else arm_q, float)
        self.data.qpos[self._arm_qpos] = q
        self.data.qpos[self._finger_qpos] = FINGER_OPEN_CTRL_M
        self.data.ctrl[:7] = q
        self.data.ctrl[7:9] = FINGER_OPEN_CTRL_M
        mujoco.mj_forward(self.model, self.data)

    def place_objects(self, poses: dict[int, np.ndarray], far_m: float = 20.0) -> None:
        """Kinematics only: objects in `poses` (id -> T_world_object) there, every other
        object `far_m` away out of every view; no physics step."""
        for obj in self.scene.objects:
            adr = self._object_qpos[obj.id]
            T = poses.get(obj.id)
            if T is None:
                self.data.qpos[adr : adr + 3] = (far_m + obj.id, far_m, 0.0)
                self.data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
            else:
                pose = Pose.from_matrix(T)
                self.data.qpos[adr : adr + 3] = pose.position_m
                self.data.qpos[adr + 3 : adr + 7] = pose.quat_wxyz
        mujoco.mj_forward(self.model, self.data)

    def settle(self, seconds: float) -> None:
        """Step physics for `seconds` [s] holding the current servo targets."""
        mujoco.mj_step(
            self.model, self.data, nstep=max(1, round(seconds / self.model.opt.timestep))
        )

    def arm_q(self) -> np.ndarray:
        """Measured arm joints (7,) [rad]."""
        return self.data.qpos[self._arm_qpos].copy()

    def gripper_width_m(self) -> float:
        """Distance between the finger pads [m] (sum of both finger joints)."""
        return float(self.data.qpos[self._finger_qpos].sum())

    def object_poses(self) -> dict[int, np.ndarray]:
        """Privileged state: T_world_object (4, 4) [m] of each object's base frame."""
        poses = {}
        for oid, b in self._object_body.items():
            T = np.eye(4)
            T[:3, :3] = self.data.xmat[b].reshape(3, 3)
            T[:3, 3] = self.data.xpos[b]
            poses[oid] = T
        return poses

    def render(self) -> Frame:
        """Camera observation of the current state (creates the renderer on first use)."""
        if self._camera is None:
            self._camera = Camera(self.model, [o.id for o in self.scene.objects], *self._size)
        return self._camera.render(self.data)

    def close(self) -> None:
        """Free the renderer, if one was made (from any thread)."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    # --- physics queries ---------------------------------------------------------------
    def objects_between_fingers(self) -> set[int]:
        """Objects in contact with both the left and the right finger."""
        touching: dict[int, set[int]] = {}
        for c in self.data.contact[: self.data.ncon]:
            b1, b2 = self.model.geom_bodyid[c.geom1], self.model.geom_bodyid[c.geom2]
            for finger, other in ((b1, b2), (b2, b1)):
                if finger in self._finger_bodies and other in self._body_object:
                    touching.setdefault(self._body_object[other], set()).add(finger)
        return {oid for oid, fingers in touching.items() if len(fingers) == 2}

    def held_object_id(self) -> int | None:
        """The object pinched by both fingers (the lowest id if several), or None."""
        between = self.objects_between_fingers()
        return min(between) if between else None

    def classify_objects(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(in_bin_ids, dropped_ids) from the objects' centres of mass; held ones excluded.

        In the bin: the centre of mass is over the bin's inner floor, and below
        `BIN_STACK_HEIGHT_M` above it (objects piled on others stick out above the walls).
        """
        t, b = self.scene.table, self.scene.bin
        held = self.objects_between_fingers()
        in_bin, dropped = [], []
        for oid, body in self._object_body.items():
            x, y, z = self.data.xipos[body]
            if (
                abs(x - b.center_m[0]) < 0.5 * b.inner_size_m[0]
                and abs(y - b.center_m[1]) < 0.5 * b.inner_size_m[1]
                and b.floor_z_m - 0.01 < z < b.floor_z_m + BIN_STACK_HEIGHT_M
                and oid not in held
            ):
                in_bin.append(oid)
                continue
            on_table = (
                abs(x - t.center_m[0]) <= 0.5 * t.size_m[0]
                and abs(y - t.center_m[1]) <= 0.5 * t.size_m[1]
                and z > t.center_m[2]
            )
            if not on_table and oid not in held:
                dropped.append(oid)
        return tuple(in_bin), tuple(dropped)

    def _arm_contact_n(self) -> tuple[float, float]:
        """Total normal forces [N] that the robot exerts on the static world (table, bin)
        and on itself (one link against another).

        With elliptic cones a contact's normal force is the first row of its constraint
        block (`efc_force[efc_address]`, what `mj_contactForce` returns); contacts without
        constraint rows (efc_address -1) carry no force.
        """
        contact = self.data.contact
        geoms = contact.geom
        if len(geoms) == 0:
            return 0.0, 0.0
        robot, static = self._geom_robot, self._geom_static
        g1, g2 = geoms[:, 0], geoms[:, 1]
        forces = []
        for hits in ((robot[g1] & static[g2]) | (robot[g2] & static[g1]), robot[g1] & robot[g2]):
            rows = contact.efc_address[hits]
            forces.append(float(np.abs(self.data.efc_force[rows[rows >= 0]]).sum()))
        return forces[0], forces[1]

    # --- execution ---------------------------------------------------------------------
    def execute(
        self, segments: Sequence[TrajectorySegment], deadline: float = float("inf")
    ) -> ExecutionOutcome:
        """Run `segments` in order on the physics; stop at the first one that fails.

        Args:
            segments: the trajectories.
            deadline: `time.monotonic()` after which the caller no longer waits; the arm
                stops where it is and the outcome's reason says so.

        Raises:
            TrajectoryRejected: a segment breaks a limit, is not finite, is too long, or does
                not start at the measured joints (segment 0) or at the previous segment's
                end; raised before any physics step, so nothing moves.
        """
        check_request_size([float(s.times_s[-1]) if len(s.times_s) else 0.0 for s in segments])
        splines, q_start = [], self.arm_q()
        for k, seg in enumerate(segments):
            splines.append(
                check_trajectory(
                    seg.times_s, seg.q_rad, q_start, self._limits, START_TOLERANCE_RAD, k
                )
            )
            q_start = seg.q_rad[-1]
        dt = self.model.opt.timestep
        err_max, reason, done, grasped, offset_max = 0.0, "", 0, None, 0.0
        for k, (seg, spline) in enumerate(zip(segments, splines, strict=True)):
            gap = float(np.max(np.abs(seg.q_rad[0] - self.arm_q())))
            offset_max = max(offset_max, gap)
            if gap > START_TOLERANCE_RAD:  # only k > 0: segment 0 was checked above
                reason = (
                    f"segment {k}: the arm is {gap:.4f} rad off the segment's start (contact "
                    f"pushed it; more than {START_TOLERANCE_RAD} rad is not blended)"
                )
                break
            if spline is not None:
                reason, err = self._track(spline, dt, deadline)
                err_max = max(err_max, err)
                if reason:
                    reason = f"segment {k}: {reason}"
                    break
            self.settle(HOLD_AFTER_MOTION_S)
            if seg.gripper_after != "none":
                self._run_gripper(seg.gripper_after == "close")
                if seg.gripper_after == "close":
                    grasped = self.held_object_id()
            done = k + 1
        in_bin, dropped = self.classify_objects()
        return ExecutionOutcome(
            held_object_id=self.held_object_id(),
            grasped_after_close=grasped,
            in_bin_ids=in_bin,
            dropped_ids=dropped,
            final_q_rad=self.arm_q(),
            tracking_error_max_rad=err_max,
            segments_done=done,
            reason=reason,
            object_poses=self.object_poses(),
            start_offset_max_rad=offset_max,
        )

    def _track(self, spline: CubicSpline, dt: float, deadline: float) -> tuple[str, float]:
        """Servo along `spline` (q(t) [rad] from t = 0) at the physics rate; returns
        (abort reason, max error). Stops where it is once `time.monotonic()` > `deadline`.

        The servo target leads the spline by (kv / kp) * its derivative, which cancels the
        servo's damping lag: the arm sees a PD law with velocity feedforward, like the real
        Panda's joint impedance controller.

        The tracking error is checked after every physics step, as a batch over each
        `CHECK_PERIOD_S` chunk of steps: the chunk's start state is kept (`mj_copyData`),
        and when a step in it went over `TRACKING_LIMIT_RAD` the chunk is run again from
        there up to that step, so the arm stops at exactly the step the limit was first
        passed. The arm's contact force and the deadline are checked at chunk ends.
        """
        duration = float(spline.x[-1])
        steps = max(1, int(np.ceil(duration / dt - 1e-9)))  # one, for a blink-short segment
        t = np.minimum(np.arange(1, steps + 1) * dt, duration)
        targets = spline(t)
        commands = targets + spline(t, 1) * self._lead_s
        model, data, step = self.model, self.data, mujoco.mj_step
        ctrl, arm, start_state = data.ctrl[:7], self._arm_view, self._chunk_start
        measured = np.empty_like(targets)  # arm joints after each step [rad]

        def servo(first: int, end: int) -> None:  # physics steps first .. end - 1
            for i in range(first, end):
                ctrl[:] = commands[i]
                step(model, data)
                measured[i] = arm

        t0, err_max = data.time, 0.0
        check_every = max(1, round(CHECK_PERIOD_S / dt))
        for first in range(0, len(t), check_every):
            end = min(first + check_every, len(t))
            mujoco.mj_copyData(start_state, model, data)
            servo(first, end)
            errors = np.abs(targets[first:end] - measured[first:end]).max(axis=1)
            over = np.flatnonzero(errors > TRACKING_LIMIT_RAD)
            if over.size:
                mujoco.mj_copyData(data, model, start_state)
                servo(first, first + int(over[0]) + 1)
                err = float(errors[over[0]])
                ctrl[:] = self.arm_q()  # stop where it is, like a reflex
                return (
                    f"could not track: joint error {err:.3f} rad at t={data.time - t0:.2f} s"
                ), max(err_max, err)
            err_max = max(err_max, float(errors.max()))
            if end - first == check_every:
                if time.monotonic() > deadline:
                    ctrl[:] = self.arm_q()
                    return "stopped: the caller's deadline passed", err_max
                world_n, self_n = self._arm_contact_n()
                if world_n + self_n > ARM_CONTACT_LIMIT_N:
                    ctrl[:] = self.arm_q()
                    where = "with itself" if self_n > world_n else "on the static world"
                    return f"arm collided: {world_n + self_n:.0f} N {where}", err_max
        ctrl[:] = targets[-1]
        return "", err_max

    def _run_gripper(self, close: bool) -> None:
        """Drive the fingers closed or open; wait until they stop or `GRIPPER_TIMEOUT_S`."""
        self.data.ctrl[7:9] = FINGER_CLOSED_CTRL_M if close else FINGER_OPEN_CTRL_M
        dt = self.model.opt.timestep
        min_steps, max_steps = int(GRIPPER_MIN_S / dt), int(GRIPPER_TIMEOUT_S / dt)
        still_steps = max(1, round(GRIPPER_STILL_S / dt))
        model, data, step = self.model, self.data, mujoco.mj_step
        qvel, fingers, speed = data.qvel, self._finger_dof, np.empty(len(self._finger_dof))
        still = 0
        for i in range(max_steps):
            step(model, data)
            moving = np.maximum.reduce(np.abs(qvel[fingers], out=speed)) > GRIPPER_STILL_M_S
            still = 0 if moving else still + 1
            if i >= min_steps and still >= still_steps:
                break
