"""Unseen space in motion planning: occluded voxels as obstacles, the grasped object rebuilt.

Following the paper's motion planning: the approach and the deposition avoid the occlusion
volume as well as the surface points; after the extraction the grasped object travels as the
convex hull of its segmented points and its own occlusion region, and the occluded space
next to that hull is cleared so the deposition can start where the object stood.

A voxel hidden by the grasped object (its set contains the object, maybe with others) is its
own region and never an obstacle of its pick, as in grasp validation: it may be the
object's hidden back. A voxel hidden only by the background (its set is empty: behind the
bin, or behind the arm where it shows at the image edge) is no obstacle either: no seen
object can hide anything there, and the arm's own shadow would put its start in collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError, cKDTree

from protocol import messages as m

_EMPTY = np.zeros((0, 3))


@dataclass(frozen=True)
class OccludedSpace:
    """The occluded voxels of one pick, split by whose region they are.

    Attributes:
        obstacles_m: centres of the voxels other objects occlude, outside the picked object's
            region [m], (M, 3).
        own_m: centres of the voxels the picked object occludes [m], (K, 3).
        voxel_m: voxel edge [m].
    """

    obstacles_m: np.ndarray
    own_m: np.ndarray
    voxel_m: float

    @classmethod
    def none(cls) -> OccludedSpace:
        """No occlusion volume: nothing unseen is an obstacle."""
        return cls(_EMPTY, _EMPTY, 0.0)

    @classmethod
    def of(cls, volume: m.OcclusionVolume | None, object_id: int | None) -> OccludedSpace:
        """Split `volume` for a pick of `object_id` (None: a plain move, all are obstacles)."""
        if volume is None:
            return cls.none()
        centres, rows = volume.occluded_voxels()
        if len(centres) == 0:
            return cls(_EMPTY, _EMPTY, volume.voxel_m)
        own_row = np.array([object_id in s for s in volume.occluder_sets], bool)
        own = own_row[rows] if object_id is not None else np.zeros(len(rows), bool)
        by_object = np.array([len(s) > 0 for s in volume.occluder_sets], bool)[rows]
        return cls(centres[by_object & ~own], centres[own], volume.voxel_m)


def reconstruct(
    points_m: np.ndarray, own_region_m: np.ndarray, reach_m: float, spacing_m: float
) -> np.ndarray:
    """Surface points of the convex hull of an object's points and its nearby own region.

    Only own-region voxels within `reach_m` [m] of the object's points join the hull: a long
    shadow cast over the table behind the object is not the object.

    Args:
        points_m: the object's (extruded) surface points [m], (N, 3).
        own_region_m: centres of the voxels it occludes [m], (K, 3).
        reach_m: how far behind its seen surface the object may extend [m].
        spacing_m: surface sampling of the hull [m].

    Returns:
        (M, 3) points on the hull surface and its vertices [m]; `points_m` itself when the
        hull is degenerate (flat or too few points).
    """
    near = own_region_m
    if len(near) and len(points_m):
        dist, _ = cKDTree(points_m).query(near, k=1, distance_upper_bound=reach_m)
        near = near[np.isfinite(dist)]
    cloud = np.vstack([points_m, near]) if len(near) else points_m
    try:
        hull = ConvexHull(cloud)
    except (QhullError, ValueError):
        return points_m
    mesh = trimesh.Trimesh(cloud[hull.vertices], None, process=False).convex_hull
    count = int(np.ceil(mesh.area / spacing_m**2))
    samples, _ = trimesh.sample.sample_surface(mesh, max(count, 1), seed=0)
    return np.vstack([mesh.vertices, samples])


def clear_near(obstacles_m: np.ndarray, body_m: np.ndarray, clear_m: float) -> np.ndarray:
    """`obstacles_m` without the points within `clear_m` [m] of `body_m` (both (N, 3))."""
    if len(obstacles_m) == 0 or len(body_m) == 0 or clear_m <= 0:
        return obstacles_m
    dist, _ = cKDTree(body_m).query(obstacles_m, k=1, distance_upper_bound=clear_m)
    return obstacles_m[~np.isfinite(dist)]
