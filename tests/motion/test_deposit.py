"""Tests of the deposition into the bin (services/motion/deposit.py)."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import PlanningFailed
from services.motion.deposit import DepositLimits, plan_deposit, retreat_m
from services.motion.pick import PickConfig, PickPlanner
from services.motion.scene import BinBox, PickScene, attach
from services.robot.collision import CollisionScene
from services.robot.kinematics import fk_hand, seeds_toward, solve_ik_multi
from services.robot.model import load_robot

# The demo cell's bin: inner floor centre, inner size, wall height [m].
BIN = BinBox.from_description([0.35, -0.64, -0.12], [0.32, 0.30], 0.20)
HAND_DOWN = np.diag([1.0, -1.0, -1.0])


def _block(lo, hi, step_m: float = 0.01) -> np.ndarray:
    """Points filling the axis-aligned box `lo`..`hi` [m] on a `step_m` grid, (N, 3)."""
    axes = [np.arange(a, b + 1e-9, step_m) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


@pytest.fixture(scope="module")
def setup():
    """Planner and a 5 x 5 x 18 cm box grasped 2.5 cm below its top and lifted 15 cm.

    The box is tall enough that the hand stays above the bin walls at the release, so the
    coarse hand capsule (25 cm long) does not keep it from going all the way down.
    """
    robot = load_robot()
    planner = PickPlanner(robot, PickConfig())
    target = _block([0.475, -0.025, 0.0], [0.525, 0.025, 0.18])
    T_grasp = np.eye(4)
    T_grasp[:3, :3] = HAND_DOWN
    T_grasp[:3, 3] = [0.5, 0.0, 0.155 + robot.spec.hand.tcp_offset_m]
    attached = attach(target, T_grasp, planner.config.attached_voxel_m)
    T_lift = T_grasp.copy()
    T_lift[2, 3] += 0.15
    lift_q = solve_ik_multi(robot, T_lift, seeds_toward(robot, T_lift[:3, 3]))
    return robot, planner, target, attached, lift_q


def _deposit(setup, contents: np.ndarray):
    robot, planner, target, attached, lift_q = setup
    scene = PickScene.build(
        {1: target, 2: contents}, 1, BIN, bin_spacing_m=0.01, contact_m=0.01, table_z_m=0.0
    )
    cfg = planner.config
    carry = CollisionScene(
        tree=scene.others_tree,
        margin_m=cfg.margin_m,
        table_z_m=0.0,
        finger_m=0.025,
        attached_hand_m=attached,
        attached_radius_m=cfg.attached_radius_m,
    )
    release = plan_deposit(
        robot,
        planner.collision,
        planner.cartesian,
        lift_q,
        attached,
        scene,
        carry,
        planner._deposit_limits,
    )
    return release, carry


def _released_bottom_z(setup, release) -> float:
    robot, planner, _, attached, _ = setup
    T = fk_hand(robot, release.q_lower_rad[-1])
    return float(T[2, 3] - attached[:, 2].max() - planner.config.attached_radius_m)


def test_release_goes_beside_contents_onto_the_floor(setup):
    """With a 10 cm block at the bin centre, the box goes onto the floor beside it, low."""
    robot, planner, _, attached, _ = setup
    contents = _block([0.31, -0.68, -0.12], [0.39, -0.60, -0.02])
    release, carry = _deposit(setup, contents)
    floor_z = BIN.centre_m[2]
    assert release.fill_z_m == pytest.approx(floor_z)
    bottom_z = _released_bottom_z(setup, release)
    assert bottom_z == pytest.approx(floor_z + planner.config.release_height_m, abs=0.01)
    T = fk_hand(robot, release.q_lower_rad[-1])
    footprint = attached @ T[:3, :3].T + T[:3, 3]
    gap = np.min(np.linalg.norm(footprint[:, None, :2] - contents[None, :, :2], axis=2))
    assert gap >= carry.margin_m + carry.attached_radius_m
    assert all(planner.collision.is_valid(q, carry) for q in release.q_lower_rad[:1])


def test_unreachable_least_filled_spot_is_skipped(setup):
    """The only empty floor is the bin's far corner, out of reach: the box goes on top."""
    contents = _block([0.19, -0.79, -0.12], [0.51, -0.49, -0.04])
    corner = (contents[:, 0] > 0.39) & (contents[:, 1] < -0.68)
    contents = contents[~corner]
    release, _ = _deposit(setup, contents)
    assert release.fill_z_m == pytest.approx(-0.04)
    assert not (release.spot_xy_m[0] > 0.39 and release.spot_xy_m[1] < -0.68)
    bottom_z = _released_bottom_z(setup, release)
    assert bottom_z == pytest.approx(-0.04 + setup[1].config.release_height_m, abs=0.01)


def test_full_bin_raises_with_every_try(setup):
    """A bin piled 70 cm above its walls has no reachable release; the evidence says so."""
    contents = _block([0.19, -0.79, -0.12], [0.51, -0.49, 0.78], step_m=0.03)
    with pytest.raises(PlanningFailed) as info:
        _deposit(setup, contents)
    tried = info.value.evidence["tried"]
    assert len(tried) == setup[1].config.max_place_tries
    assert all(t["place"] == "no IK" for t in tried)


def test_retreat_clears_the_released_top_even_without_lowering():
    """The open hand rises until its finger tips are the clearance above the object's top."""
    attached = np.array([[0.0, 0.0, 0.09], [0.0, 0.0, 0.2]])  # top 9 cm below the hand
    up = retreat_m(0.0, attached, 0.005, finger_tip_m=0.118, clearance_m=0.02)
    assert up == pytest.approx(0.118 - 0.085 + 0.02)
    assert retreat_m(0.2, attached, 0.005, 0.118, 0.02) == pytest.approx(0.2)


def test_deposit_limits_come_from_the_pick_config():
    """The planner hands its configured heights and search size to the deposition."""
    planner = PickPlanner(load_robot(), PickConfig(place_grid_n=5, max_place_tries=3))
    limits = planner._deposit_limits
    assert isinstance(limits, DepositLimits)
    assert (limits.grid_n, limits.max_tries) == (5, 3)
