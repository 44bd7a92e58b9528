"""Mask boundaries: which pairs touch, their sides' pixels, depths, normals and gaps."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError, InvalidRequest
from services.perception.boundaries import BoundaryConfig, mask_boundaries
from services.robot.model import load_robot
from services.sim.camera import Frame
from services.sim.simulator import OBSERVE_Q, Simulator
from tests.perception.test_occlusion import BACK, FRONT, K_DOWN, box_pair_scene
from tests.perception.test_pointcloud import looking_down


def two_squares(gap_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Depth [m] and labels: square 3 at z = 0.2 m, `gap_px` columns of table, square 7 at 0.1."""
    depth = np.full((128, 128), 1.0, np.float32)
    labels = np.zeros((128, 128), np.int32)
    labels[40:60, 10:30], depth[40:60, 10:30] = 3, 0.8
    start = 30 + gap_px
    labels[40:60, start : start + 20], depth[40:60, start : start + 20] = 7, 0.9
    return depth, labels


def boundaries(depth, labels, **config):
    return mask_boundaries(depth, labels, K_DOWN, looking_down(1.0), BoundaryConfig(**config))


def test_adjacent_squares_share_a_boundary_of_the_covered_columns():
    """With 4 px dilation and a 2 px gap, each side is the 2 columns nearest the other."""
    (b,) = boundaries(*two_squares(gap_px=2))
    assert (b.a.object_id, b.b.object_id) == (3, 7)
    assert b.a.pixel_count == b.b.pixel_count == 2 * 20
    assert b.a.mean_depth_m == pytest.approx(0.8) and b.b.mean_depth_m == pytest.approx(0.9)
    assert np.allclose(b.a.normal_z, 1.0, atol=1e-5) and np.allclose(b.b.normal_z, 1.0, atol=1e-5)
    assert np.allclose(b.a.dz_m, 0.1, atol=1e-5) and np.allclose(b.b.dz_m, -0.1, atol=1e-5)
    assert np.all(b.a.gap_m >= 0.1 - 1e-6) and np.all(b.a.gap_m < 0.11)


def test_masks_farther_apart_than_the_dilation_have_no_boundary():
    """Edge columns 9 px apart: no boundary at 4 px dilation; one column a side at 9 px."""
    depth, labels = two_squares(gap_px=8)
    assert boundaries(depth, labels) == []
    (b,) = boundaries(depth, labels, dilation_px=9)
    assert b.a.pixel_count == b.b.pixel_count == 20


def test_boundaries_are_sorted_by_pair():
    """Three mutually touching objects give (1, 3), (1, 7), (3, 7) in that order."""
    depth, labels = two_squares(gap_px=0)
    labels[60:64, 10:50], depth[60:64, 10:50] = 1, 0.85
    pairs = [(b.a.object_id, b.b.object_id) for b in boundaries(depth, labels)]
    assert pairs == [(1, 3), (1, 7), (3, 7)]


def test_a_pixel_without_same_surface_neighbours_has_no_normal():
    """A one-pixel-wide strip beside another object gets normal_z = 0 (no row tangent)."""
    depth, labels = two_squares(gap_px=1)
    labels[:, 30], depth[:, 30] = 0, 1.0
    labels[40:60, 30], depth[40:60, 30] = 9, 0.95  # a 1 px strip between the squares
    strip = next(b for b in boundaries(depth, labels) if b.b.object_id == 9)
    assert strip.b.pixel_count == 20 and np.all(strip.b.normal_z == 0.0)


def test_bad_inputs_raise_torc_errors():
    """Images of different sizes raise InvalidRequest; a zero dilation raises ConfigError."""
    with pytest.raises(InvalidRequest):
        mask_boundaries(np.ones((4, 4)), np.zeros((4, 5), np.int32), K_DOWN, np.eye(4))
    with pytest.raises(ConfigError):
        BoundaryConfig(dilation_px=0)


@pytest.fixture(scope="module")
def render() -> Frame:
    sim = Simulator(box_pair_scene(), load_robot())
    sim.reset(OBSERVE_Q)
    return sim.render()


def test_front_box_is_nearer_along_the_shared_boundary(render):
    """In MuJoCo, the box standing in front has the smaller mean boundary depth."""
    found = mask_boundaries(render.depth_m, render.segmentation, render.K, render.T_world_camera)
    pair = next(b for b in found if (b.a.object_id, b.b.object_id) == (FRONT, BACK))
    assert pair.a.pixel_count > 20 and pair.b.pixel_count > 20
    assert pair.a.mean_depth_m < pair.b.mean_depth_m - 0.03
