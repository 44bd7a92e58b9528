"""Back-projection, normals and per-object clouds."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import InvalidRequest
from services.perception.pointcloud import (
    CloudConfig,
    backproject,
    object_clouds,
    organized_normals,
)

K = np.array([[500.0, 0.0, 31.5], [0.0, 500.0, 23.5], [0.0, 0.0, 1.0]])


def looking_down(height_m: float) -> np.ndarray:
    """T_world_camera of a camera `height_m` above the origin looking straight down."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # x right, y down in the image, z into the table
    T[2, 3] = height_m
    return T


def test_backprojection_inverts_the_pinhole_model():
    """A pixel (u, v) at depth z maps to ((u - cx) z / fx, (v - cy) z / fy, z)."""
    depth = np.full((48, 64), 2.0, np.float32)
    pts = backproject(depth, K)
    assert pts[23, 31] == pytest.approx([-0.5 * 2 / 500, -0.5 * 2 / 500, 2.0])
    assert pts[0, 0] == pytest.approx([-31.5 * 2 / 500, -23.5 * 2 / 500, 2.0])


def normals_by_cross_product(points_cam: np.ndarray) -> np.ndarray:
    """Reference: the normals as first written, with `np.cross` on interleaved xyz."""
    dx = np.zeros_like(points_cam)
    dy = np.zeros_like(points_cam)
    dx[:, 1:-1] = points_cam[:, 2:] - points_cam[:, :-2]
    dy[1:-1, :] = points_cam[2:, :] - points_cam[:-2, :]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 1e-12)
    n[np.sum(n * points_cam, axis=-1) > 0] *= -1.0
    return n


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_normals_are_the_cross_product_to_the_bit(dtype):
    """The per-component normals equal the np.cross formulation bit for bit (sign bits
    too), on a depth image with holes and edges and on random points with zeros, of heights
    that fill the row blocks exactly, partly, or not once."""
    rng = np.random.default_rng(3)
    depth = np.full((48, 64), 1.0)
    depth[10:30, 20:40] = 0.9 + 0.01 * rng.random((20, 20))  # a rough box top
    depth[rng.random(depth.shape) < 0.1] = 0.0  # holes
    clouds = [backproject(depth, K)]  # 48 rows: a block of 32 and a partial one
    for shape in [(17, 23, 3), (1, 5, 3), (2, 7, 3), (33, 9, 3), (64, 6, 3)]:
        clouds.append(rng.normal(size=shape))
        clouds[-1][rng.random(shape[:2]) < 0.3] = 0.0
    for points in clouds:
        points = points.astype(dtype)
        got, want = organized_normals(points), normals_by_cross_product(points)
        assert got.dtype == want.dtype and got.flags.c_contiguous
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    big = organized_normals(clouds[0].astype(dtype))
    assert np.count_nonzero(np.linalg.norm(big, axis=-1) > 0.5) > 0.5 * big[..., 0].size


def test_box_top_becomes_a_world_cloud_with_upward_normals():
    """A raised square seen from above gives points at its height with normals +z."""
    depth = np.full((48, 64), 1.0, np.float32)  # table at z = 0 under a camera at z = 1
    seg = np.zeros((48, 64), np.int32)
    seg[10:30, 20:40] = 4
    depth[10:30, 20:40] = 0.9  # box top at z = 0.1
    clouds = object_clouds(depth, seg, K, looking_down(1.0), CloudConfig(voxel_m=0.0))
    (box,) = clouds
    assert box.object_id == 4 and box.pixel_count == 400
    assert box.bbox_px == (20, 10, 39, 29)
    assert np.allclose(box.points_world[:, 2], 0.1, atol=1e-5)
    assert np.all(box.normals_world[:, 2] > 0.99)


def test_voxel_downsampling_thins_the_cloud():
    """A 4 mm voxel grid keeps fewer points than there are pixels, all from the object."""
    depth = np.full((48, 64), 0.5, np.float32)
    seg = np.full((48, 64), 2, np.int32)
    dense = object_clouds(depth, seg, K, looking_down(0.5), CloudConfig(voxel_m=0.0))[0]
    sparse = object_clouds(depth, seg, K, looking_down(0.5), CloudConfig(voxel_m=0.004))[0]
    assert 0 < len(sparse.points_world) < len(dense.points_world)


def test_mismatched_images_are_rejected():
    """Depth and segmentation of different sizes raise InvalidRequest."""
    with pytest.raises(InvalidRequest):
        object_clouds(np.ones((4, 4), np.float32), np.zeros((4, 5), np.int32), K,
                      np.eye(4), CloudConfig())  # fmt: skip
