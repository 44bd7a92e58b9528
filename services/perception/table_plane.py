"""The table top: a RANSAC plane fit on an RGB-D frame, and the table's image footprint.

numpy does the RANSAC (every hypothesis scored in one matrix product), OpenCV the connected
table region, its convex hull and the filled polygon.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from protocol.errors import InvalidRequest
from services.perception.pointcloud import organized_normals

FIT_STRIDE_PX = 4  # the table fit sees a 160x120 grid of a 640x480 frame


@dataclass(frozen=True)
class TableConfig:
    """How the table plane is found.

    Attributes:
        tolerance_m: a point this close to the table plane is table [m].
        up_tolerance_deg: the normal of a table point is within this of the table's [deg].
        max_tilt_deg: the table's normal is within this of world +z [deg].
        min_area_m2: the table's visible top covers at least this [m^2].
        ransac_iterations: plane hypotheses tried.
        ransac_points: points sampled for scoring the hypotheses.
        seed: seed of the RANSAC sampling (the same frame gives the same plane).
    """

    tolerance_m: float = 0.006
    up_tolerance_deg: float = 20.0
    max_tilt_deg: float = 5.0
    min_area_m2: float = 0.1
    ransac_iterations: int = 256
    ransac_points: int = 4096
    seed: int = 0

    def __post_init__(self) -> None:
        if (
            self.tolerance_m <= 0
            or not 0 < self.up_tolerance_deg < 90
            or not 0 < self.max_tilt_deg < 90
            or self.min_area_m2 <= 0
            or self.ransac_iterations < 1
            or self.ransac_points < 3
        ):
            raise InvalidRequest("TableConfig values out of range", config=repr(self))


@dataclass(frozen=True)
class TablePlane:
    """The table top as a plane n . p = offset in the world frame.

    Attributes:
        normal: unit normal, pointing up (world z > 0).
        offset_m: n . p of points on the plane [m].
    """

    normal: np.ndarray
    offset_m: float

    def height(self, points_world: np.ndarray) -> np.ndarray:
        """Signed distance above the plane of `...x3` points [m]."""
        return points_world @ self.normal.astype(np.float32) - np.float32(self.offset_m)


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """NxM dot products of the rows of Nx3 `a` with the rows of Mx3 `b`."""
    return a[:, :1] * b[:, 0] + a[:, 1:2] * b[:, 1] + a[:, 2:] * b[:, 2]


def fit_table_plane(
    points_world: np.ndarray,
    normals_world: np.ndarray,
    areas_m2: np.ndarray,
    config: TableConfig,
) -> TablePlane:
    """RANSAC plane of the table, refined by least squares.

    Of the near-horizontal planes through three sampled points, the table is the highest
    whose inliers cover at least `min_area_m2`: the floor around the table is lower,
    box tops and a link of the arm near the camera (many pixels, little area) are smaller.
    An inlier lies within `tolerance_m` of the plane with its normal within
    `up_tolerance_deg` of the plane's.

    Args:
        points_world: Nx3 valid points [m] (a sample of the frame's is enough).
        normals_world: Nx3 their unit normals.
        areas_m2: N surface areas the points stand for [m^2].
        config: tolerances and sampling.

    Raises:
        InvalidRequest: no near-horizontal plane through the points: no table in view.
    """
    cos_up = np.cos(np.deg2rad(config.up_tolerance_deg))
    up = normals_world[:, 2] > cos_up  # world z is up
    pts, nrm = points_world[up].astype(np.float64), normals_world[up].astype(np.float64)
    area = areas_m2[up].astype(np.float64)
    if len(pts) < 3:
        raise InvalidRequest(
            "no upward-facing surface in view to fit the table to",
            up_tolerance_deg=config.up_tolerance_deg,
        )
    rng = np.random.default_rng(config.seed)
    cos_tilt = np.cos(np.deg2rad(config.max_tilt_deg))
    level_pts = pts[nrm[:, 2] > cos_tilt]  # hypotheses from points of a level surface
    seeds = level_pts if len(level_pts) >= 3 else pts
    tri = seeds[rng.integers(len(seeds), size=(config.ransac_iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 1e-12)
    normals *= np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    offsets = np.einsum("ij,ij->i", normals, tri[:, 0])
    scored = rng.choice(len(pts), min(config.ransac_points, len(pts)), replace=False)
    # Scored by broadcasting, not matrix products: OpenBLAS threads fight over busy cores.
    pn = _dot3(pts[scored].astype(np.float32), normals.astype(np.float32))
    nn = _dot3(nrm[scored].astype(np.float32), normals.astype(np.float32))
    near = (np.abs(pn - offsets.astype(np.float32)) < config.tolerance_m) & (nn > cos_up)
    weights = area[scored].astype(np.float32)[:, None]
    covered = np.where(near, weights, 0).sum(axis=0) * (len(pts) / len(scored))
    # Planes compare by the mean height of what they cover: offsets of tilted planes are no
    # heights (one crossing the floor far away can have a large one).
    lifted = np.where(near, weights * pts[scored, 2:3].astype(np.float32), 0).sum(axis=0)
    heights = lifted * (len(pts) / len(scored)) / np.maximum(covered, 1e-12)
    level = normals[:, 2] > cos_tilt
    strong = (covered >= config.min_area_m2) & level
    if not strong.any():
        raise InvalidRequest(
            "no horizontal plane in view is large enough for a table",
            largest_m2=round(float(covered.max()), 4), min_area_m2=config.min_area_m2,
        )  # fmt: skip
    best = int(np.argmax(np.where(strong, heights, -np.inf)))
    inliers = np.abs(pts @ normals[best] - offsets[best]) < config.tolerance_m
    inliers &= nrm @ normals[best] > cos_up
    centre = pts[inliers].mean(axis=0)
    normal = np.linalg.svd(pts[inliers] - centre, full_matrices=False)[2][2]
    normal *= np.sign(normal[2])
    return TablePlane(normal, float(normal @ centre))


def fit_frame(
    depth_m: np.ndarray,
    valid: np.ndarray,
    rays: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    config: TableConfig,
) -> TablePlane:
    """`fit_table_plane` on every `FIT_STRIDE_PX`-th pixel of a frame.

    Args:
        depth_m: HxW depth [m].
        valid: HxW pixels with a usable return.
        rays: HxWx3 camera rays with z = 1 (a pixel's point is its ray times its depth).
        K: 3x3 intrinsics [px].
        T_world_camera: 4x4 camera pose in the world [m].
        config: fit settings.
    """
    coarse = (slice(None, None, FIT_STRIDE_PX), slice(None, None, FIT_STRIDE_PX))
    ok = valid[coarse]
    pts = rays[coarse] * depth_m[coarse][..., None]
    pts, nrm = pts[ok], organized_normals(pts)[ok]  # normals across the stride: steadier
    # A pixel's footprint: (z / f)^2 per pixel, over the cosine of the viewing angle.
    slant = np.abs(np.einsum("ij,ij->i", nrm, pts)) / np.linalg.norm(pts, axis=1)
    areas = (pts[:, 2] * FIT_STRIDE_PX) ** 2 / (K[0, 0] * K[1, 1]) / np.maximum(slant, 0.2)
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    return fit_table_plane(pts @ R.T + t, nrm @ R.T, areas, config)


def footprint(table: np.ndarray) -> np.ndarray:
    """HxW uint8: 1 inside the convex hull of the largest connected table region.

    The plane's image is a homography of it, so this hull is the image of the table's
    convex footprint; the bin and the floor beside the table lie outside it.
    """
    count, regions, stats, _ = cv2.connectedComponentsWithStats(
        table.astype(np.uint8), connectivity=8
    )
    inside = np.zeros(table.shape, np.uint8)
    if count < 2:
        return inside
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    contours, _ = cv2.findContours(
        (regions == largest).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    cv2.fillConvexPoly(inside, cv2.convexHull(np.concatenate(contours)), 1)
    return inside
