"""Top-down footprint candidates on single-view clouds (top and camera-facing faces only)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from protocol.errors import ConfigError
from services.grasp.footprint import FootprintConfig, footprint_candidates
from services.grasp.hand import HandModel
from services.grasp.slab import HandReach, lowest_z

CONFIG = FootprintConfig()


@pytest.fixture(scope="module")
def reach(robot) -> HandReach:
    """Pad placement of the fully open Panda hand, swept 0.10 m back."""
    return HandReach.from_hand(HandModel.from_robot(robot, 0.08, 0.004, 0.10))


def _one(make_single_view, extents, centre):
    points, _ = make_single_view([(extents, centre)])
    return points[1]


def _one_with_normals(make_single_view, extents, centre):
    points, normals = make_single_view([(extents, centre)])
    return points[1], normals[1]


def test_single_view_box_gets_top_down_grasps_across_its_narrow_side(
    make_single_view, reach
) -> None:
    """A 5 x 8 x 12 cm box seen from behind the robot: the best grasp closes along x, 5 cm."""
    points, normals = _one_with_normals(make_single_view, (0.05, 0.08, 0.12), (0.5, 0.1, 0.06))
    assert np.all(normals @ (1.0, 0.0, 0.0) < 0.5)  # back face hidden
    assert np.all(normals @ (0.0, 1.0, 0.0) < 0.5)  # far side face hidden
    candidates = footprint_candidates(points, table_z=0.0, reach=reach, config=CONFIG)
    assert 0 < len(candidates) <= CONFIG.max_candidates
    best = candidates[0]
    R = best.T_world_hand[:3, :3]
    assert R[2, 2] == pytest.approx(-1.0)  # straight down
    assert abs(R[0, 1]) == pytest.approx(1.0)  # closing along world x
    assert best.width_m == pytest.approx(0.05, abs=3e-3)
    mid = best.contacts_world.mean(axis=0)
    assert mid[2] == pytest.approx(0.12 - CONFIG.pad_depth_m, abs=1e-3)  # pads 2.5 cm down
    np.testing.assert_allclose(mid[:2], (0.5, 0.1), atol=5e-3)
    scores = [c.score for c in candidates]
    assert scores == sorted(scores, reverse=True) and all(0.0 <= s <= 1.0 for s in scores)
    for c in candidates:
        R = c.T_world_hand[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert R[2, 2] <= -np.cos(np.deg2rad(30.0)) + 1e-9  # at most 30 deg from vertical
        assert c.width_m <= CONFIG.max_width_m


def test_long_box_gets_off_centre_grasps(make_single_view, reach) -> None:
    """A 4 x 15 cm top gets grasp centres along its length, not only at its middle."""
    points = _one(make_single_view, (0.04, 0.15, 0.10), (0.5, 0.0, 0.05))
    candidates = footprint_candidates(points, table_z=0.0, reach=reach, config=CONFIG)
    ys = np.array([c.contacts_world.mean(axis=0)[1] for c in candidates])
    assert ys.min() < -0.03 and ys.max() > 0.03


def test_too_wide_box_has_no_footprint_candidate(make_single_view, reach) -> None:
    """A 12 x 12 cm top spans more than the 7.2 cm limit along every yaw, corners too."""
    points = _one(make_single_view, (0.12, 0.12, 0.12), (0.5, 0.0, 0.06))
    assert footprint_candidates(points, table_z=0.0, reach=reach, config=CONFIG) == []


def test_short_box_pads_are_pulled_up_above_the_table(make_single_view, reach) -> None:
    """On a 3 cm tall box every swept hand stays 6 mm above the table, pads still on the box."""
    points = _one(make_single_view, (0.04, 0.04, 0.03), (0.5, 0.0, 0.015))
    candidates = footprint_candidates(points, table_z=0.0, reach=reach, config=CONFIG)
    assert candidates
    for c in candidates:
        R = c.T_world_hand[:3, :3]
        mid = c.contacts_world.mean(axis=0)
        low = lowest_z(reach, R[:, 0], R[:, 1], R[:, 2], mid)
        assert low >= CONFIG.table_clearance_m - 1e-9
        assert mid[2] < 0.03 - CONFIG.pad_depth_m * np.cos(np.deg2rad(30.0)) + 1e-9 or (
            mid[2] <= 0.03 - CONFIG.min_pad_depth_m * 0.8
        )


def test_mug_rim_gives_wall_grasps(make_single_view, reach) -> None:
    """An 8 cm mug (5 mm wall) is too wide across; its rim gives grasps across one wall."""
    mesh = trimesh.creation.annulus(r_min=0.035, r_max=0.04, height=0.095)
    mesh.apply_translation((0.45, -0.19, 0.0475))
    p, faces = trimesh.sample.sample_surface(mesh, 6000, seed=3)
    facing = np.einsum("ij,ij->i", mesh.face_normals[faces], [-0.25, 0.0, 0.9] - p) > 0.0
    candidates = footprint_candidates(p[facing], table_z=0.0, reach=reach, config=CONFIG)
    assert candidates
    for c in candidates:
        assert c.width_m < 0.012  # one wall, never the 8 cm body
        r = np.linalg.norm(c.contacts_world.mean(axis=0)[:2] - (0.45, -0.19))
        assert r == pytest.approx(0.0375, abs=6e-3)


def test_same_cloud_same_candidates(make_single_view, reach) -> None:
    """Generation draws no random numbers: the same cloud gives the same candidates."""
    points = _one(make_single_view, (0.05, 0.05, 0.10), (0.55, -0.1, 0.05))
    a = footprint_candidates(points, table_z=0.0, reach=reach, config=CONFIG)
    b = footprint_candidates(points, table_z=0.0, reach=reach, config=CONFIG)
    assert all(np.array_equal(x.T_world_hand, y.T_world_hand) for x, y in zip(a, b, strict=True))


def test_bad_config_raises() -> None:
    """Tilts of 80 deg or more, inverted width bounds and zero pad depth are rejected."""
    with pytest.raises(ConfigError):
        FootprintConfig(tilts_deg=(0.0, 85.0))
    with pytest.raises(ConfigError):
        FootprintConfig(min_width_m=0.08)
    with pytest.raises(ConfigError):
        FootprintConfig(min_pad_depth_m=0.0)
