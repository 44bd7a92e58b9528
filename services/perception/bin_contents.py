"""What lies in the deposit bin, from the depth image alone.

A segmentation of perception's own (`classical`, `remote`) cuts out what stands on the
table; the bin stands beside it, so the objects earlier steps put there are in no segment.
The deposit still has to avoid them: `bin_contents` returns the depth points inside the
bin's inner box, above its floor and inside its walls by `margin_m` (so that neither the
floor nor the walls count), thinned to one point per `voxel_m` voxel.
"""

from __future__ import annotations

import numpy as np

from protocol import messages as m
from services.perception.pointcloud import backproject

MAX_DEPTH_M = 3.0  # farther returns are background
ABOVE_WALLS_M = 0.25  # contents may stand this far above the walls' top [m]


def bin_contents(
    depth_m: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    bin_spec: m.BinSpec,
    voxel_m: float = 0.01,
    margin_m: float = 0.01,
) -> np.ndarray:
    """Nx3 float32 world points [m] seen inside the bin, one per `voxel_m` voxel.

    Args:
        depth_m: HxW depth along the optical axis [m]; 0 or beyond `MAX_DEPTH_M` = none.
        K: 3x3 pinhole intrinsics [px].
        T_world_camera: 4x4 pose of the camera's optical frame in the world [m].
        bin_spec: the bin: centre of its floor's top surface, inner size, wall height.
        voxel_m: the thinning voxel [m].
        margin_m: how far inside the walls and above the floor a point must lie [m].
    """
    valid = (depth_m > 0) & (depth_m < MAX_DEPTH_M)
    cam = backproject(np.where(valid, depth_m, 0.0), K)[valid]
    world = cam @ T_world_camera[:3, :3].T.astype(np.float32) + T_world_camera[:3, 3]
    cx, cy, floor_z = bin_spec.center_m
    half = np.asarray(bin_spec.inner_size_m, np.float32) / 2.0 - margin_m
    inside = (
        (np.abs(world[:, 0] - cx) <= half[0])
        & (np.abs(world[:, 1] - cy) <= half[1])
        & (world[:, 2] > floor_z + margin_m)
        & (world[:, 2] < floor_z + bin_spec.wall_height_m + ABOVE_WALLS_M)
    )
    points = world[inside]
    if len(points) == 0:
        return np.zeros((0, 3), np.float32)
    _, keep = np.unique(np.floor(points / voxel_m).astype(np.int64), axis=0, return_index=True)
    return points[np.sort(keep)].astype(np.float32)
