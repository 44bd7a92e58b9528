"""Simulator: kinematics agree with Pinocchio, camera geometry, and physical pick and drop."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from protocol.errors import InvalidRequest
from services.robot.model import load_robot
from services.sim.scene import (
    BinSpec,
    BoxShape,
    ObjectSpec,
    Pose,
    Scene,
    TableSpec,
    TargetSpec,
    load_scene,
)
from services.sim.simulator import OBSERVE_Q, Simulator, TrajectorySegment
from services.sim.world import object_body_name
from tests.sim.arm_moves import R_TOP_DOWN, ik, move

DEMO = Path(__file__).resolve().parents[2] / "data" / "scenes" / "demo.json"


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def demo_sim(robot) -> Simulator:
    sim = Simulator(load_scene(DEMO), robot)
    sim.reset(OBSERVE_Q)
    return sim


def _box_scene(*boxes: tuple[int, tuple[float, float]]) -> Scene:
    objects = tuple(
        ObjectSpec(
            oid,
            f"box_{oid}",
            BoxShape((0.05, 0.05, 0.10)),
            Pose((x, y, 0.0)),
            0.25,
            0.8,
            (0.8, 0.2, 0.2, 1.0),
        )
        for oid, (x, y) in boxes
    )
    return Scene("boxes", 0, "", TableSpec(), BinSpec(), TargetSpec(boxes[0][0], "a box"), objects)


def test_mujoco_kinematics_match_pinocchio(robot) -> None:
    """panda_hand and TCP poses agree with Pinocchio to < 1 mm / 1 mrad at random q."""
    sim = Simulator(_box_scene((1, (0.6, 0.0))), robot)
    pdata = robot.model.createData()
    rng = np.random.default_rng(3)
    for _ in range(8):
        q = rng.uniform(robot.lower_rad, robot.upper_rad)
        sim.reset(q)
        pin.framesForwardKinematics(robot.model, pdata, robot.full_q(q))
        for name in ("panda_hand", "panda_hand_tcp"):
            sid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, name)
            oMf = pdata.oMf[robot.frame_id(name)]
            assert np.linalg.norm(sim.data.site_xpos[sid] - oMf.translation) < 1e-3
            R = sim.data.site_xmat[sid].reshape(3, 3)
            assert np.linalg.norm(pin.log3(R.T @ oMf.rotation)) < 1e-3


def test_render_shapes_and_camera_pose(demo_sim: Simulator) -> None:
    """Frames have the documented shapes/dtypes; the camera sits where the world says."""
    frame = demo_sim.render()
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_m.shape == (480, 640) and frame.depth_m.dtype == np.float32
    assert frame.segmentation.shape == (480, 640) and frame.segmentation.dtype == np.int32
    T = frame.T_world_camera
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    assert T[:3, 3] == pytest.approx([-0.25, 0.0, 0.90])
    assert T[2, 2] < -0.5  # optical axis points down toward the table
    assert frame.K[0, 2] == pytest.approx(319.5) and frame.K[1, 2] == pytest.approx(239.5)


def test_depth_of_a_table_pixel_matches_geometry(demo_sim: Simulator) -> None:
    """Depth at the pixel of a free table point equals its camera-frame z to 3 mm."""
    frame = demo_sim.render()
    point = np.array([0.85, 0.33, 0.0, 1.0])  # table top, clear of objects
    p_cam = np.linalg.inv(frame.T_world_camera) @ point
    u, v, _ = frame.K @ (p_cam[:3] / p_cam[2])
    u, v = round(u), round(v)
    ray = np.linalg.inv(frame.K) @ np.array([u, v, 1.0])  # exact pixel centre, z_cam = 1
    ray_world = frame.T_world_camera[:3, :3] @ ray
    z_expected = -frame.T_world_camera[2, 3] / ray_world[2]  # hit of the plane z = 0
    assert frame.segmentation[v, u] == 0
    assert frame.depth_m[v, u] == pytest.approx(z_expected, abs=3e-3)


def test_demo_segmentation_hides_the_target(demo_sim: Simulator) -> None:
    """All blockers are visible at the start, the target has zero pixels."""
    seg = demo_sim.render().segmentation
    visible = set(np.unique(seg).tolist()) - {0}
    target = demo_sim.scene.target.object_id
    assert target not in visible
    assert visible == {o.id for o in demo_sim.scene.objects} - {target}


def test_observe_pose_leaves_the_table_clear(demo_sim: Simulator) -> None:
    """At OBSERVE_Q no robot pixel lies in front of the table region x >= 0.35 m."""
    frame = demo_sim.render()
    v, u = np.mgrid[0:480, 0:640]
    rays = np.linalg.inv(frame.K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    rays_world = frame.T_world_camera[:3, :3] @ rays
    z_plane = -frame.T_world_camera[2, 3] / rays_world[2]
    hit = frame.T_world_camera[:3, 3, None] + rays_world * z_plane
    table = (hit[0] > 0.35) & (hit[0] < 0.95) & (np.abs(hit[1]) < 0.45) & (z_plane > 0)
    background = table & (frame.segmentation.ravel() == 0)
    # Pixels of the table region that show no object must show the table plane itself.
    err = np.abs(frame.depth_m.ravel()[background] - z_plane[background])
    assert background.sum() > 40_000  # enough table pixels for the check to mean something
    assert np.mean(err > 0.01) < 0.002


def test_physical_pick_and_place_in_bin(robot) -> None:
    """Fingers close on a box, friction lifts it 15 cm with the hand, it lands in the bin."""
    sim = Simulator(_box_scene((1, (0.55, 0.0))), robot)
    home = np.array(robot.spec.home_q)
    above = ik(robot, (0.55, 0.0, 0.25), home)
    grasp = ik(robot, (0.55, 0.0, 0.07), above)
    lifted = ik(robot, (0.55, 0.0, 0.22), grasp)
    over_bin = ik(robot, (0.35, -0.62, 0.25), lifted)
    sim.settle(0.3)
    out = sim.execute([move(home, above, 2.0, "open"), move(above, grasp, 1.5, "close")])
    assert out.ok, out.reason
    assert out.grasped_after_close == 1
    assert 0.04 < sim.gripper_width_m() < 0.05  # fingers rest on the 5 cm box
    z_box, z_tcp = sim.object_poses()[1][2, 3], _tcp_z(sim)

    out = sim.execute([move(grasp, lifted, 1.5)])
    assert out.ok, out.reason
    assert out.held_object_id == 1
    rise_box, rise_tcp = sim.object_poses()[1][2, 3] - z_box, _tcp_z(sim) - z_tcp
    assert rise_tcp == pytest.approx(0.15, abs=0.01)
    assert rise_box == pytest.approx(rise_tcp, abs=0.01)

    out = sim.execute([move(lifted, over_bin, 2.5, "open"), move(over_bin, OBSERVE_Q, 2.0)])
    assert out.ok, out.reason
    assert out.held_object_id is None
    assert out.in_bin_ids == (1,) and out.dropped_ids == ()
    assert out.tracking_error_max_rad < 0.1


def _asleep(sim: Simulator, oid: int) -> bool:
    body = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, object_body_name(oid))
    return int(sim.data.body_awake[body]) == int(mujoco.mjtSleepState.mjS_ASLEEP)


def test_pushed_off_table_is_dropped(robot) -> None:
    """A box swept over the table edge by the closed hand ends up in dropped_ids; it was
    asleep at rest before the hand touched it (touching wakes it), the other box sleeps on."""
    sim = Simulator(_box_scene((1, (0.50, 0.37)), (2, (0.60, -0.2))), robot)
    sim.settle(0.5)
    assert _asleep(sim, 1) and _asleep(sim, 2)
    home = np.array(robot.spec.home_q)
    start = ik(robot, (0.50, 0.22, 0.15), home)  # the descent clears the box
    low = ik(robot, (0.50, 0.22, 0.04), start)
    end = ik(robot, (0.50, 0.55, 0.04), low)
    out = sim.execute(
        [
            move(home, start, 1.5, "close"),
            move(start, low, 1.0),
            move(low, end, 1.5),
            TrajectorySegment(np.array([0.0, 1.0]), np.stack([end, end])),  # let it fall
        ]
    )
    assert out.ok, out.reason
    assert out.dropped_ids == (1,)
    assert out.in_bin_ids == ()
    assert sim.object_poses()[1][2, 3] < -0.5  # on the floor
    assert np.linalg.norm(sim.object_poses()[2][:2, 3] - (0.60, -0.2)) < 1e-3


def test_without_sleep_every_body_stays_awake(robot) -> None:
    """`sleep=False` simulates every body at every step, even at rest."""
    sim = Simulator(_box_scene((1, (0.50, 0.37))), robot, sleep=False)
    sim.settle(0.5)
    assert not _asleep(sim, 1)


def test_bad_segments_are_rejected(robot) -> None:
    """Malformed or discontinuous trajectories raise InvalidRequest before moving."""
    with pytest.raises(InvalidRequest):
        TrajectorySegment(np.array([0.0, 1.0]), np.zeros((3, 7)))
    with pytest.raises(InvalidRequest):
        TrajectorySegment(np.array([0.0]), np.zeros((1, 7)), "squeeze")  # type: ignore[arg-type]
    sim = Simulator(_box_scene((1, (0.6, 0.0))), robot)
    far = np.array(OBSERVE_Q)
    with pytest.raises(InvalidRequest):
        sim.execute([TrajectorySegment(np.array([0.0, 1.0]), np.stack([far, far]))])


def _tcp_z(sim: Simulator) -> float:
    sid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, "panda_hand_tcp")
    return float(sim.data.site_xpos[sid][2])


def test_driving_into_the_table_is_reported(robot) -> None:
    """Commanding the hand 5 cm into the table stops execution with a collision reason."""
    sim = Simulator(_box_scene((1, (0.45, 0.3))), robot)
    home = np.array(robot.spec.home_q)
    above = ik(robot, (0.7, 0.0, 0.2), home)
    below = ik(robot, (0.7, 0.0, -0.05), above)
    out = sim.execute([move(home, above, 2.0), move(above, below, 1.0)])
    assert not out.ok
    assert out.segments_done == 1
    assert "collided" in out.reason or "track" in out.reason


def _top_down_pick(sim: Simulator, robot, yaw_rad: float) -> int | None:
    """Open above the target, descend, close, lift; the id held at the end."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_TOP_DOWN
    x, y, _ = sim.scene.object(sim.scene.target.object_id).pose.position_m
    above = ik(robot, (x, y, 0.30), np.array(robot.spec.home_q), R)
    grasp = ik(robot, (x, y, 0.05), above, R)
    lifted = ik(robot, (x, y, 0.25), grasp, R)
    home = np.array(robot.spec.home_q)
    out = sim.execute(
        [
            move(home, above, 2.0, "open"),
            move(above, grasp, 1.5, "close"),
            move(grasp, lifted, 1.5),
        ]
    )
    return out.held_object_id


def test_demo_target_needs_two_removals(robot) -> None:
    """In demo.json the hidden mug cannot be picked top-down until both side boxes are gone."""
    demo = load_scene(DEMO)
    target = demo.target.object_id
    for yaw in (0.0, np.pi / 2):
        assert _top_down_pick(Simulator(demo, robot), robot, yaw) is None
    sides = {3, 4}  # left_tea_box, right_tea_box
    cleared = dataclasses.replace(demo, objects=tuple(o for o in demo.objects if o.id not in sides))
    assert _top_down_pick(Simulator(cleared, robot), robot, 0.0) == target


def test_a_renderer_used_by_a_handler_thread_is_freed_by_the_main_thread(robot) -> None:
    """The sim renders on its request-handler thread and is freed on the main thread at exit;
    freeing used to fail there with EGL_BAD_ACCESS (the context stayed bound to the handler).
    Freed, it renders again from yet another thread with a new renderer."""
    sim = Simulator(load_scene(DEMO), robot, 160, 120)
    sim.reset(OBSERVE_Q)
    frames = []
    worker = threading.Thread(target=lambda: frames.append(sim.render()))
    worker.start()
    worker.join()
    assert frames[0].rgb.shape == (120, 160, 3)
    sim.close()  # raised EGLError(EGL_BAD_ACCESS) before
    again = []
    worker = threading.Thread(target=lambda: again.append(sim.render()))
    worker.start()
    worker.join()
    assert np.array_equal(again[0].segmentation, frames[0].segmentation)
    sim.close()
