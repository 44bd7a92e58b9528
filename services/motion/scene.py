"""Obstacles of a pick request: validated object clouds, the bin, and their KD-trees.

A request names every object's world-frame surface points, the table height and the
deposit bin; the pick planner checks different motions against different subsets (all
points, all but the target, all but the target's side contacts), each as one cKDTree.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest, NotFound
from services.motion.occluded import OccludedSpace, clear_near, reconstruct

# A candidate grasp: T_world_hand (4, 4), q_grasp (7,) [rad], q_pregrasp (7,) [rad] or None,
# gripper opening [m].
Grasp = tuple[np.ndarray, np.ndarray, np.ndarray | None, float]


@dataclass(frozen=True)
class BinBox:
    """An open-topped deposit bin, as obstacle walls and floor.

    Attributes:
        centre_m: centre of the inner floor surface in the world frame [m], (3,).
        inner_size_m: inner extent along world x and y [m], (2,).
        wall_height_m: wall height above the floor [m].
    """

    centre_m: np.ndarray
    inner_size_m: np.ndarray
    wall_height_m: float

    @classmethod
    def from_description(
        cls, centre: Iterable[float], size: Iterable[float], wall_height_m: float
    ) -> BinBox:
        """Validate a (centre (3,), inner size (2,) or (3,), wall height [m]) description."""
        centre_m = np.asarray(centre, float).reshape(-1)
        size_m = np.asarray(size, float).reshape(-1)
        if centre_m.shape != (3,) or size_m.shape not in ((2,), (3,)):
            raise InvalidRequest(
                "bin needs centre (3,) and inner size (2,) or (3,)",
                centre_shape=centre_m.shape,
                size_shape=size_m.shape,
            )
        if np.any(size_m[:2] <= 0.0) or wall_height_m <= 0.0:
            raise InvalidRequest("bin size and wall height must be > 0", size=size_m.tolist())
        return cls(centre_m, size_m[:2].copy(), float(wall_height_m))

    def inside_xy(self, points: np.ndarray) -> np.ndarray:
        """Boolean (N,) mask of the points [m], (N, 3), over the inner floor."""
        half = 0.5 * self.inner_size_m
        return np.all(np.abs(points[:, :2] - self.centre_m[:2]) <= half, axis=1)

    def surface_points(self, spacing_m: float = 0.01) -> np.ndarray:
        """Points on the four walls and the floor, at most `spacing_m` [m] apart, (N, 3)."""
        hx, hy = self.inner_size_m / 2.0
        cx, cy, z0 = self.centre_m
        xs = np.linspace(-hx, hx, int(np.ceil(2 * hx / spacing_m)) + 1)
        ys = np.linspace(-hy, hy, int(np.ceil(2 * hy / spacing_m)) + 1)
        zs = np.linspace(0.0, self.wall_height_m, int(np.ceil(self.wall_height_m / spacing_m)) + 1)
        walls = []
        for u, other, along_x in (
            (xs, hy, True),
            (xs, -hy, True),
            (ys, hx, False),
            (ys, -hx, False),
        ):
            uu, zz = np.meshgrid(u, zs)
            vv = np.full_like(uu, other)
            x, y = (uu, vv) if along_x else (vv, uu)
            walls.append(np.stack([x.ravel(), y.ravel(), zz.ravel()], axis=1))
        fx, fy = np.meshgrid(xs, ys)
        walls.append(np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], axis=1))
        return np.concatenate(walls) + np.array([cx, cy, z0])


@dataclass(frozen=True)
class PickScene:
    """The obstacle subsets one pick request is planned against.

    Attributes:
        target_m: the target's world-frame points [m], (N, 3).
        all_tree: every object's points plus the bin surfaces (approach).
        others_tree: every point except the target's (grasp line, deposition).
        lift_tree: `others_tree` less the neighbour points touching the target from the
            side or below, which the vertical lift separates from it (extraction).
        bin_box: the deposit bin.
        bin_contents_m: the non-target object points over the bin's inner floor [m],
            (K, 3): what a deposit must be released above.
        carry_tree: `others_tree` plus the occluded voxels outside the target's region,
            less those next to the rebuilt target (deposition).
        target_hull_m: the target rebuilt as the convex hull of its points and its nearby
            occlusion region, as hull surface points [m] (what the deposition carries).
    """

    target_m: np.ndarray
    all_tree: cKDTree | None
    others_tree: cKDTree | None
    lift_tree: cKDTree | None
    bin_box: BinBox | None
    bin_contents_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    carry_tree: cKDTree | None = None
    target_hull_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @classmethod
    def build(
        cls,
        points_by_id: dict[int, np.ndarray],
        object_id: int | None,
        bin_box: BinBox | None,
        *,
        bin_spacing_m: float,
        contact_m: float,
        table_z_m: float | None = None,
        column_step_m: float = 0.01,
        occluded: OccludedSpace | None = None,
        hull_reach_m: float = 0.05,
        hull_clear_m: float = 0.02,
    ) -> PickScene:
        """Validate the clouds and build the trees; `object_id` None means no target.

        With `table_z_m`, each cloud is extended into columns down to the table, and over
        the bin's inner floor down to that floor: one camera sees only an object's top and
        front, and what lies below a seen surface is that object (or what it rests on).

        With `occluded`, the voxels outside the target's region are obstacles of the
        approach (`all_tree`) and of the deposition (`carry_tree`, cleared within
        `hull_clear_m` [m] of the rebuilt target); the target is rebuilt from its points and
        its own region within `hull_reach_m` [m] (`occluded.reconstruct`).
        """
        space = occluded or OccludedSpace.none()
        clouds = checked_clouds(points_by_id)
        if table_z_m is not None:
            clouds = {k: _extrude(c, table_z_m, bin_box, column_step_m) for k, c in clouds.items()}
        if object_id is not None and object_id not in clouds:
            raise NotFound(
                "no points for the object to pick", object_id=object_id, known=sorted(clouds)
            )
        extra = [] if bin_box is None else [bin_box.surface_points(bin_spacing_m)]
        if object_id is None:
            tree = _tree([*clouds.values(), *extra])
            contents = _over_bin(list(clouds.values()), bin_box)
            return cls(np.zeros((0, 3)), tree, tree, tree, bin_box, contents, tree)
        target = clouds[object_id]
        others = [c for k, c in clouds.items() if k != object_id]
        hull = target
        if len(space.obstacles_m) or len(space.own_m):
            hull = reconstruct(target, space.own_m, hull_reach_m, column_step_m)
        return cls(
            target,
            _tree([*others, target, *extra, space.obstacles_m]),
            _tree([*others, *extra]),
            _tree([*_apart_from(others, target, contact_m), *extra]),
            bin_box,
            _over_bin(others, bin_box),
            _tree([*others, *extra, clear_near(space.obstacles_m, hull, hull_clear_m)]),
            hull,
        )


def _over_bin(clouds: list[np.ndarray], bin_box: BinBox | None) -> np.ndarray:
    """The points of `clouds` over the bin's inner floor [m], (K, 3)."""
    if bin_box is None or not clouds:
        return np.zeros((0, 3))
    points = np.vstack(clouds)
    return points[bin_box.inside_xy(points)]


def _extrude(
    points: np.ndarray, table_z_m: float, bin_box: BinBox | None, step_m: float
) -> np.ndarray:
    """`extrude_to` the table, and the points over the bin's inner floor to that floor."""
    if bin_box is None:
        return extrude_to(points, table_z_m, step_m)
    inside = bin_box.inside_xy(points)
    if not inside.any():
        return extrude_to(points, table_z_m, step_m)
    return np.vstack(
        [
            extrude_to(points[~inside], table_z_m, step_m),
            extrude_to(points[inside], float(bin_box.centre_m[2]), step_m),
        ]
    )


def checked_clouds(points_by_id: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """Each object's points as a float (N, 3) array, or InvalidRequest naming the object."""
    clouds = {}
    for key, points in points_by_id.items():
        array = np.asarray(points, float)
        if array.ndim != 2 or array.shape[1] != 3 or not np.all(np.isfinite(array)):
            raise InvalidRequest(
                "points must be finite (N, 3) arrays [m]", object_id=key, shape=array.shape
            )
        clouds[int(key)] = array
    return clouds


def attach(points_world: np.ndarray, T_world_hand: np.ndarray, voxel_m: float) -> np.ndarray:
    """Target points in the hand frame [m], thinned to one per `voxel_m` voxel, (M, 3)."""
    rot, trans = T_world_hand[:3, :3], T_world_hand[:3, 3]
    hand = (points_world - trans) @ rot
    _, keep = np.unique(np.floor(hand / voxel_m).astype(np.int64), axis=0, return_index=True)
    return hand[np.sort(keep)]


def _tree(clouds: list[np.ndarray]) -> cKDTree | None:
    """One cKDTree over the non-empty `clouds`, or None. Sliding-midpoint splits without
    compact nodes build in half the time and answer queries as fast (same answers)."""
    clouds = [c for c in clouds if len(c)]
    if not clouds:
        return None
    return cKDTree(np.concatenate(clouds), balanced_tree=False, compact_nodes=False)


def _apart_from(clouds: list[np.ndarray], target: np.ndarray, contact_m: float) -> list[np.ndarray]:
    """`clouds` without the points touching `target` from the side or below."""
    tree, top_z = cKDTree(target), float(target[:, 2].max())
    kept = []
    for cloud in clouds:
        touching = np.isfinite(tree.query(cloud, k=1, distance_upper_bound=contact_m)[0])
        kept.append(cloud[~(touching & (cloud[:, 2] <= top_z))])
    return kept


def checked_grasp(grasp: Grasp) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, float]:
    """(T_world_hand (4, 4), q_grasp (7,) [rad], q_pregrasp (7,) or None, width [m])."""
    T, q_grasp, q_pre, width_m = grasp
    T = np.asarray(T, float)
    q_grasp = np.asarray(q_grasp, float).reshape(-1)
    if T.shape != (4, 4) or q_grasp.shape != (7,):
        raise InvalidRequest(
            "a grasp needs T_world_hand (4, 4) and q_grasp (7,)",
            T_shape=T.shape,
            q_shape=q_grasp.shape,
        )
    q_pre = None if q_pre is None else np.asarray(q_pre, float).reshape(7)
    return T, q_grasp, q_pre, float(width_m)


def bin_from_description(description: tuple | BinBox | None) -> BinBox | None:
    """The bin from a (centre (3,), inner size (2,) or (3,), wall height) description [m]."""
    if description is None or isinstance(description, BinBox):
        return description
    centre, size, wall_height_m = description
    return BinBox.from_description(centre, size, wall_height_m)


def extrude_to(points: np.ndarray, floor_z_m: float, step_m: float) -> np.ndarray:
    """`points` plus, for each `step_m` cell of the xy plane, a column of points from the
    cell's highest point down to `floor_z_m` [m], spaced `step_m`."""
    above = points[points[:, 2] > floor_z_m + step_m]
    if len(above) == 0:
        return points
    cells = np.floor(above[:, :2] / step_m).astype(np.int64)
    order = np.lexsort((-above[:, 2], cells[:, 1], cells[:, 0]))
    cells, tops = cells[order], above[order]
    first = np.ones(len(cells), bool)
    first[1:] = np.any(cells[1:] != cells[:-1], axis=1)
    cells, tops = cells[first], tops[first]
    n = np.floor((tops[:, 2] - floor_z_m) / step_m).astype(np.int64)
    idx = np.repeat(np.arange(len(tops)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    column = tops[idx].copy()
    column[:, 2] = tops[idx, 2] - (k + 1) * step_m
    return np.vstack([points, column])


def neighbour_top_z(target: np.ndarray, tree: cKDTree | None, reach_m: float) -> float | None:
    """Highest obstacle point within `reach_m` [m] horizontally of any target point [m].

    What a vertical lift must clear before the target can move sideways: the tops of the
    neighbours beside it (and anything above it). None when nothing is that close.

    Args:
        target: the target's world-frame points [m], (N, 3).
        tree: obstacle points [m] (the target's own points left out), or None.
        reach_m: horizontal distance that counts as beside [m].
    """
    if tree is None or len(target) == 0:
        return None
    points = tree.data
    lo, hi = target[:, :2].min(axis=0) - reach_m, target[:, :2].max(axis=0) + reach_m
    boxed = points[np.all((points[:, :2] >= lo) & (points[:, :2] <= hi), axis=1)]
    if len(boxed) == 0:
        return None
    dist, _ = cKDTree(target[:, :2]).query(boxed[:, :2], k=1, distance_upper_bound=reach_m)
    beside = boxed[np.isfinite(dist)]
    return float(beside[:, 2].max()) if len(beside) else None
