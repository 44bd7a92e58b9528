"""The planner on the demo scene's rendered single-view clouds, and one physical pick."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from services.grasp.planner import GraspPlanner
from services.perception.pointcloud import CloudConfig, object_clouds
from services.robot.kinematics import solve_ik
from services.sim.scene import load_scene
from services.sim.simulator import OBSERVE_Q, Simulator, TrajectorySegment

DEMO = Path(__file__).resolve().parents[2] / "data" / "scenes" / "demo.json"


def _observe(sim: Simulator) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Per-object points and normals of one rendered frame at the observe pose."""
    sim.reset(OBSERVE_Q)
    f = sim.render()
    clouds = object_clouds(f.depth_m, f.segmentation, f.K, f.T_world_camera, CloudConfig())
    return (
        {c.object_id: c.points_world.astype(float) for c in clouds},
        {c.object_id: c.normals_world.astype(float) for c in clouds},
    )


def _move(q_from, q_to, duration_s: float, gripper: str = "none") -> TrajectorySegment:
    """Rest-to-rest quintic (minimum-jerk) line from `q_from`, 25 samples from t = 0."""
    s = np.linspace(0.0, 1.0, 25)
    r = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    return TrajectorySegment(s * duration_s, np.outer(1 - r, q_from) + np.outer(r, q_to), gripper)


@pytest.fixture(scope="module")
def demo(robot):
    """The demo scene, its planner and the plan of its first observation."""
    scene = load_scene(DEMO)
    planner = GraspPlanner(robot=robot)
    points, normals = _observe(Simulator(scene, robot))
    return scene, planner, planner.plan(points, normals, 0.0, seed=0)


def test_every_visible_demo_object_gets_a_valid_grasp(demo) -> None:
    """Boxes 2-5, the bottle and the blue mug all get valid grasps; box 3 closes along y."""
    _, _, plan = demo
    assert sorted(plan) == [2, 3, 4, 5, 6, 7]  # the target (1) is hidden
    assert all(plan[oid].valid for oid in plan)
    for oid, axis in ((2, 0), (3, 1), (4, 1), (5, 0)):
        best = plan[oid].valid[0].T_world_hand
        assert best[2, 2] < -0.95 and abs(best[axis, 1]) > 0.95  # top-down, across 5 cm


def test_best_grasp_of_box_3_lifts_it_in_the_simulator(robot, demo) -> None:
    """Open at the pre-grasp, descend, close, lift 15 cm: the box is held and rose with it."""
    scene, _, plan = demo
    g = plan[3].valid[0]
    sim = Simulator(scene, robot)
    sim.reset(OBSERVE_Q)
    T_lift = g.T_world_hand.copy()
    T_lift[2, 3] += 0.15
    q_lift = solve_ik(robot, T_lift, g.q_grasp_rad)
    assert q_lift is not None
    out = sim.execute(
        [
            _move(np.array(OBSERVE_Q), g.q_pregrasp_rad, 2.5, "open"),
            _move(g.q_pregrasp_rad, g.q_grasp_rad, 1.5, "close"),
            _move(g.q_grasp_rad, q_lift, 1.5),
        ]
    )
    assert out.ok, out.reason
    assert out.held_object_id == 3
    assert out.object_poses[3][2, 3] == pytest.approx(0.15, abs=0.01)


def test_uncovered_target_is_blocked_by_the_remaining_walls(robot, demo) -> None:
    """With boxes 2 and 3 gone the mug is seen; its reachable grasps are blocked by 4 and 5."""
    scene, planner, _ = demo
    kept = tuple(o for o in scene.objects if o.id not in (2, 3))
    points, normals = _observe(Simulator(dataclasses.replace(scene, objects=kept), robot))
    target = planner.plan(points, normals, 0.0, seed=0)[1]
    assert target.valid == [] and target.status_counts["blocked"] >= 10
    assert set(target.blocked_by) == {4, 5}
