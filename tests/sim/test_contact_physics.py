"""Contact physics: the object's own friction decides a grasp, and the arm collides with itself."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from services.robot.model import load_robot
from services.sim.scene import BinSpec, BoxShape, ObjectSpec, Pose, Scene, TableSpec, TargetSpec
from services.sim.simulator import Simulator, TrajectorySegment

R_TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # panda_hand z pointing down [world]
# From home, the hand swings into link 1 about halfway (found by sampling, see the test).
INTO_ITSELF_Q = (-1.36, -1.08, -0.77, -3.02, -0.36, 0.16, -1.48)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _one_box(friction: float, mass_kg: float = 0.4) -> Scene:
    box = ObjectSpec(
        1, "box", BoxShape((0.05, 0.05, 0.10)), Pose((0.55, 0.0, 0.0)), mass_kg, friction,
        (0.8, 0.2, 0.2, 1.0),
    )  # fmt: skip
    return Scene("box", 0, "", TableSpec(), BinSpec(), TargetSpec(1, "a box"), (box,))


def _ik(robot, tcp_m, q0) -> np.ndarray:
    """Damped least squares on `panda_hand` for a top-down TCP position [m]."""
    fid = robot.frame_id("panda_hand")
    target = pin.SE3(R_TOP_DOWN, np.asarray(tcp_m) - R_TOP_DOWN[:, 2] * 0.1034)
    data, q = robot.model.createData(), np.array(q0, float)
    for _ in range(300):
        pin.framesForwardKinematics(robot.model, data, robot.full_q(q))
        err = pin.log6(data.oMf[fid].actInv(target)).vector
        if np.linalg.norm(err) < 1e-6:
            break
        J = pin.computeFrameJacobian(robot.model, data, robot.full_q(q), fid, pin.LOCAL)[:, :7]
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err)
    return q


def _smooth(q_from, q_to, duration_s: float, gripper: str = "none") -> TrajectorySegment:
    """A rest-to-rest quintic (minimum-jerk) move sampled every 10 ms."""
    t = np.linspace(0.0, duration_s, int(duration_s / 0.01) + 1)
    s = t / duration_s
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    q = np.outer(1 - blend, q_from) + np.outer(blend, q_to)
    return TrajectorySegment(t, q, gripper)


def _grasp_and_lift(robot, friction: float) -> tuple[float, float]:
    """Close on a 0.4 kg box with the standard 70 N per finger and lift 15 cm;
    returns (box rise, hand rise) [m]."""
    sim = Simulator(_one_box(friction), robot, sleep=False)
    home = np.array(robot.spec.home_q)
    above = _ik(robot, (0.55, 0.0, 0.25), home)
    grasp = _ik(robot, (0.55, 0.0, 0.07), above)
    lifted = _ik(robot, (0.55, 0.0, 0.22), grasp)
    sim.settle(0.3)
    out = sim.execute([_smooth(home, above, 2.0, "open"), _smooth(above, grasp, 1.5, "close")])
    assert out.ok, out.reason
    assert out.grasped_after_close == 1
    z_box = sim.object_poses()[1][2, 3]
    hand = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, "panda_hand_tcp")
    z_hand = float(sim.data.site_xpos[hand][2])
    sim.execute([_smooth(sim.arm_q(), lifted, 1.5)])
    return sim.object_poses()[1][2, 3] - z_box, float(sim.data.site_xpos[hand][2]) - z_hand


def test_the_objects_friction_decides_whether_the_grasp_holds(robot) -> None:
    """Same box, same grip force: at friction 0.02 the pads (1.0) cannot hold 0.4 kg
    (2 x 70 N x 0.02 = 2.8 N < 3.9 N), at 0.8 they can; with the larger-friction rule
    both would hold."""
    slip_box, slip_hand = _grasp_and_lift(robot, friction=0.02)
    hold_box, hold_hand = _grasp_and_lift(robot, friction=0.8)
    assert slip_hand == pytest.approx(0.15, abs=0.01)
    assert hold_hand == pytest.approx(0.15, abs=0.01)
    assert hold_box == pytest.approx(hold_hand, abs=0.01)
    assert slip_box < 0.5 * slip_hand  # the slippery box stays behind


def test_a_motion_through_the_arm_itself_is_stopped(robot) -> None:
    """The hand runs into link 1 about halfway; the arm stops there with a reason."""
    sim = Simulator(_one_box(0.8), robot, sleep=False)
    home = np.array(robot.spec.home_q)
    out = sim.execute([_smooth(home, np.array(INTO_ITSELF_Q), 4.0)])
    assert not out.ok
    assert "with itself" in out.reason or "could not track" in out.reason, out.reason
    travelled = (
        np.abs(out.final_q_rad - home).max() / np.abs(np.subtract(INTO_ITSELF_Q, home)).max()
    )
    assert travelled < 0.8
    robot_geom = sim._geom_robot
    d = sim.data
    touching = [robot_geom[c.geom1] and robot_geom[c.geom2] for c in d.contact[: d.ncon]]
    assert any(touching)
