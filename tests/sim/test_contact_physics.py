"""Contact physics: the object's own friction decides a grasp, and the arm collides with itself."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from services.robot.model import load_robot
from services.sim.scene import BinSpec, BoxShape, ObjectSpec, Pose, Scene, TableSpec, TargetSpec
from services.sim.simulator import Simulator
from tests.sim.arm_moves import ik, move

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


def _grasp_and_lift(robot, friction: float) -> tuple[float, float]:
    """Close on a 0.4 kg box with the standard 70 N per finger and lift 15 cm;
    returns (box rise, hand rise) [m]."""
    sim = Simulator(_one_box(friction), robot, sleep=False)
    home = np.array(robot.spec.home_q)
    above = ik(robot, (0.55, 0.0, 0.25), home)
    grasp = ik(robot, (0.55, 0.0, 0.07), above)
    lifted = ik(robot, (0.55, 0.0, 0.22), grasp)
    sim.settle(0.3)
    out = sim.execute([move(home, above, 2.0, "open"), move(above, grasp, 1.5, "close")])
    assert out.ok, out.reason
    assert out.grasped_after_close == 1
    z_box = sim.object_poses()[1][2, 3]
    hand = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, "panda_hand_tcp")
    z_hand = float(sim.data.site_xpos[hand][2])
    sim.execute([move(sim.arm_q(), lifted, 1.5)])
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
    out = sim.execute([move(home, np.array(INTO_ITSELF_Q), 4.0)])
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
