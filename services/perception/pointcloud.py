"""Back-projection of a depth image to world-frame points with normals, per instance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from protocol.errors import InvalidRequest
from services.common.visibility import SEEN_MIN_PIXELS


@dataclass(frozen=True)
class CloudConfig:
    """Point-cloud extraction settings.

    Attributes:
        max_depth_m: returns beyond this are background [m].
        voxel_m: voxel size of the per-object downsampling [m]; 0 keeps every pixel.
        min_pixels_visible: an object with fewer mask pixels in a 640x480 image counts as
            not seen (`services.common.visibility`; scaled with the image area).
        erode_px: mask erosion before back-projection, to drop mixed-depth edge pixels.
    """

    max_depth_m: float = 3.0
    voxel_m: float = 0.004
    min_pixels_visible: int = SEEN_MIN_PIXELS
    erode_px: int = 1

    def __post_init__(self) -> None:
        if self.max_depth_m <= 0 or self.voxel_m < 0 or self.min_pixels_visible < 1:
            raise InvalidRequest("CloudConfig values out of range", config=repr(self))


def backproject(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """HxWx3 points in the camera optical frame [m] (OpenCV: x right, y down, z forward)."""
    h, w = depth_m.shape
    u = np.arange(w, dtype=np.float32)[None, :]
    v = np.arange(h, dtype=np.float32)[:, None]
    z = depth_m.astype(np.float32)
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=-1)


NORMAL_ROWS = 32  # image rows per block of `organized_normals` (its scratch: ~0.5 MB arrays)


def organized_normals(points_cam: np.ndarray) -> np.ndarray:
    """HxWx3 unit normals from the cross product of neighbouring points, facing the camera.

    Central differences over the organized cloud; pixels without two valid neighbours
    get a zero normal.

    The arithmetic is `np.cross` of the x and y differences, divided by its
    `np.linalg.norm`, negated where it faces away from the camera, operation for operation
    (the same values to the bit; `tests/perception/test_pointcloud.py`). It runs on
    `NORMAL_ROWS` rows at a time, one contiguous array per component: the scratch stays in
    the cache and in the heap, where whole-image temporaries (some 50 MB) were fresh pages
    faulted in at every request once the heap is given back (`services/common/heap.py`).
    """
    h, w, _ = points_cam.shape
    out = np.empty((h, w, 3), points_cam.dtype)
    for r0 in range(0, h, NORMAL_ROWS):
        r1 = min(r0 + NORMAL_ROWS, h)
        out[r0:r1] = _normals_of_rows(points_cam, r0, r1)
    return out


def _normals_of_rows(points_cam: np.ndarray, r0: int, r1: int) -> np.ndarray:
    """`organized_normals` of rows r0 .. r1 - 1, (r1 - r0, W, 3)."""
    h = points_cam.shape[0]
    a = max(r0 - 1, 0)  # the block with its neighbour rows: (3, rows, W), one per component
    ext = np.ascontiguousarray(np.moveaxis(points_cam[a : min(r1 + 1, h)], -1, 0))
    p = ext[:, r0 - a : r1 - a]
    dx = np.zeros_like(p)
    dy = np.zeros_like(p)
    np.subtract(p[:, :, 2:], p[:, :, :-2], out=dx[:, :, 1:-1])
    lo, hi = max(r0, 1), min(r1, h - 1)  # rows with a row above and below in the image
    if hi > lo:
        below, above = ext[:, lo + 1 - a : hi + 1 - a], ext[:, lo - 1 - a : hi - 1 - a]
        np.subtract(below, above, out=dy[:, lo - r0 : hi - r0])
    n = np.empty_like(p)
    tmp = np.empty(p.shape[1:], p.dtype)
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):  # n_i = dx_j dy_k - dx_k dy_j
        np.multiply(dx[j], dy[k], out=n[i])
        n[i] -= np.multiply(dx[k], dy[j], out=tmp)
    squares = np.multiply(n, n, out=dx)
    norm = np.sqrt(squares[0] + squares[1] + squares[2])
    unit = np.divide(n, norm, out=np.zeros_like(n), where=norm > 1e-12)
    along = np.multiply(unit, p, out=dy)
    facing = (along[0] + along[1] + along[2]) > 0  # normal points away from the camera
    np.negative(unit, out=unit, where=facing)
    return np.moveaxis(unit, 0, -1)


def _erode(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    out = mask.copy()
    for _ in range(px):
        inner = out.copy()
        inner[1:, :] &= out[:-1, :]
        inner[:-1, :] &= out[1:, :]
        inner[:, 1:] &= out[:, :-1]
        inner[:, :-1] &= out[:, 1:]
        out = inner
    return out


def voxel_downsample(points: np.ndarray, normals: np.ndarray, voxel_m: float):
    """One point (the first) per occupied voxel of size `voxel_m` [m]."""
    if voxel_m <= 0 or len(points) == 0:
        return points, normals
    cells = np.floor(points / voxel_m).astype(np.int64)
    _, keep = np.unique(cells, axis=0, return_index=True)
    keep.sort()
    return points[keep], normals[keep]


@dataclass(frozen=True)
class ObjectCloud:
    """Points of one instance in the world frame."""

    object_id: int
    pixel_count: int
    bbox_px: tuple[int, int, int, int]
    points_world: np.ndarray
    normals_world: np.ndarray


def object_clouds(
    depth_m: np.ndarray,
    segmentation: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    config: CloudConfig,
) -> list[ObjectCloud]:
    """Per-instance world-frame clouds from one depth image and its instance labels.

    Raises:
        InvalidRequest: the depth and segmentation images differ in size.
    """
    if depth_m.shape != segmentation.shape:
        raise InvalidRequest(
            "depth and segmentation differ in size",
            depth_shape=depth_m.shape,
            segmentation_shape=segmentation.shape,
        )
    valid = (depth_m > 0) & (depth_m < config.max_depth_m)
    pts_cam = backproject(np.where(valid, depth_m, 0.0), K)
    nrm_cam = organized_normals(pts_cam)
    well_posed = valid & (np.einsum("ijk,ijk->ij", nrm_cam, nrm_cam) > 0.25)  # |n| > 0.5
    R, t = T_world_camera[:3, :3].astype(np.float32), T_world_camera[:3, 3].astype(np.float32)
    labels = np.where(segmentation > 0, segmentation, 0)
    boxes = ndimage.find_objects(labels)
    height, width = segmentation.shape
    clouds = []
    for oid in np.unique(labels):
        if oid <= 0:
            continue
        rows, cols = boxes[oid - 1]
        # The box grown by one pixel (the mask's outside ring) erodes like the whole image.
        crop = (
            slice(max(rows.start - 1, 0), min(rows.stop + 1, height)),
            slice(max(cols.start - 1, 0), min(cols.stop + 1, width)),
        )
        mask = labels[crop] == oid
        bbox = (cols.start, rows.start, cols.stop - 1, rows.stop - 1)
        core = _erode(mask, config.erode_px) & well_posed[crop]
        if not core.any():
            core = mask & valid[crop]
        p = pts_cam[crop][core] @ R.T + t
        n = nrm_cam[crop][core] @ R.T
        p, n = voxel_downsample(p, n, config.voxel_m)
        clouds.append(
            ObjectCloud(int(oid), int(mask.sum()), bbox, p.astype(np.float32), n.astype(np.float32))
        )
    return clouds
