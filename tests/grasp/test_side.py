"""Side grasps from the robot's side on single-view clouds."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from protocol.errors import ConfigError
from services.grasp.hand import HandModel
from services.grasp.side import SideConfig, side_candidates
from services.grasp.slab import HandReach, lowest_z

CONFIG = SideConfig()


@pytest.fixture(scope="module")
def reach(robot) -> HandReach:
    """Pad placement of the fully open Panda hand, swept 0.10 m back."""
    return HandReach.from_hand(HandModel.from_robot(robot, 0.08, 0.004, 0.10))


def _front_of_cylinder(radius_m: float, height_m: float, xy: tuple[float, float]) -> np.ndarray:
    """Surface points of an upright cylinder that face the scene camera [m]."""
    mesh = trimesh.creation.cylinder(radius=radius_m, height=height_m, sections=64)
    mesh.apply_translation((xy[0], xy[1], 0.5 * height_m))
    p, faces = trimesh.sample.sample_surface(mesh, 5000, seed=1)
    facing = np.einsum("ij,ij->i", mesh.face_normals[faces], [-0.25, 0.0, 0.9] - p) > 0.0
    return p[facing]


def test_cylinder_side_grasps_span_its_diameter(reach) -> None:
    """A 6 cm bottle body seen half: horizontal approaches, width 6 cm, pads at its front."""
    points = _front_of_cylinder(0.03, 0.20, (0.45, 0.2))
    to_camera = np.array([-0.25 - 0.45, -0.2])
    wall = points[points[:, 2] < 0.199, :2] - (0.45, 0.2)
    assert np.all(wall @ (to_camera / np.linalg.norm(to_camera)) > -2e-3)  # back half hidden
    candidates = side_candidates(points, table_z=0.0, reach=reach, config=CONFIG)
    assert 0 < len(candidates) <= CONFIG.max_candidates
    for c in candidates:
        R = c.T_world_hand[:3, :3]
        assert abs(R[2, 2]) < 1e-9 and abs(R[2, 1]) < 1e-9  # approach and closing horizontal
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert c.width_m == pytest.approx(0.06, abs=4e-3)
        mid = c.contacts_world.mean(axis=0)
        assert np.linalg.norm(mid[:2] - (0.45, 0.2)) < 0.02  # pads around the axis
        low = lowest_z(reach, R[:, 0], R[:, 1], R[:, 2], mid)
        assert low >= CONFIG.table_clearance_m
    radial = np.array([0.45, 0.2]) / np.linalg.norm([0.45, 0.2])
    for c in candidates:  # from the robot side: sampled yaws about the cloud centroid
        assert c.T_world_hand[:2, 2] @ radial >= np.cos(np.deg2rad(15.0))


def test_short_or_wide_objects_get_no_side_grasp(reach) -> None:
    """A 4 cm tall can leaves no room for the palm above the table; a 12 cm drum is too wide."""
    short = _front_of_cylinder(0.03, 0.04, (0.5, 0.0))
    assert side_candidates(short, table_z=0.0, reach=reach, config=CONFIG) == []
    wide = _front_of_cylinder(0.06, 0.20, (0.5, 0.0))
    assert side_candidates(wide, table_z=0.0, reach=reach, config=CONFIG) == []


def test_bad_config_raises() -> None:
    """Heights outside (0, 1) and yaws beyond 90 deg are rejected."""
    with pytest.raises(ConfigError):
        SideConfig(height_fractions=(1.2,))
    with pytest.raises(ConfigError):
        SideConfig(yaws_deg=(120.0,))
