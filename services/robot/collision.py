"""Capsule collision model of the Panda against point clouds, the table, a bin and itself.

The coarse capsule URDF (`RobotModel.capsules`) gives each link a cylinder capped by two
spheres; here every cylinder becomes a world-frame segment `a -> b` with a radius. Many
configurations are checked at once (`valid_mask`): one batched FK (`ChainFK`), then
vectorised numpy tests, each on the configurations still valid.

Obstacle points live in a scipy `cKDTree`. Against them each capsule axis is cut into
pieces at most `PIECE_M` long; a piece whose two end points are far enough from every
obstacle point by a conservative `DistanceBound` is clear, and only the pieces the bound
cannot clear are measured exactly against the points near them. The answer is the exact
test's: the bound only decides where the exact distances need to be taken. A grasped
object travels as points in the `panda_hand` frame, small spheres that move with the hand,
tested the same way.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass

import coal
import numpy as np
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest
from services.robot.attached import AttachedClusters
from services.robot.capsule_pieces import CapsulePieces
from services.robot.chain_fk import ChainFK
from services.robot.distance_bound import DistanceBound
from services.robot.model import RobotModel
from services.robot.segments import capsule_clearance, segment_distances
from services.robot.self_pairs import SelfPairs

__all__ = ["BASE_LINKS", "FINGER_LINKS", "CollisionScene", "RobotCollision", "segment_distances"]

FINGER_LINKS = frozenset({"panda_leftfinger", "panda_rightfinger"})
# link0 stands on the pedestal and link1 is a vertical column over the base axis: both
# reach down to z = 0 in every configuration, so the table test leaves them out.
BASE_LINKS = frozenset({"panda_link0", "panda_link1"})
# Capsule axes are cut into pieces at most this long (and one radius) for the bound test.
PIECE_M = 0.04
# Grid of the distance bound: its values are exact at cell centres, so a bound is at most
# a cell diagonal (1.7 cm) low; 1 cm cells keep the KD-tree work to a few ms per scene.
BOUND_CELL_M = 0.01
# Distances the bound resolves [m]: the widest capsule (9 cm) plus the 1 cm margin and the
# piece allowance, with room; larger clearances are always measured exactly.
BOUND_REACH_M = 0.12
# Coarse grid of the distance bound: settles the samples a few cm from everything (most of
# the arm, most of the time) with 64x fewer KD-tree queries than the fine grid.
BOUND_COARSE_CELL_M = 0.04
# Grouping of a grasped object's points: a 4 cm cell bounds a cluster within 3.5 cm.
ATTACHED_CLUSTER_M = 0.04
_MAX_CACHED = 8  # distance bounds (one per obstacle tree: a pick plans against four) kept


@dataclass(frozen=True)
class CollisionScene:
    """Everything one planning query checks a configuration against.

    Attributes:
        tree: world-frame obstacle points [m] (scene clouds, bin surfaces), or None.
        margin_m: required clearance between any capsule and any obstacle point [m].
        table_z_m: table top height [m]; None skips the table test.
        table_margin_m: required clearance of every non-base capsule above the table [m].
        self_margin_m: required clearance between self-collision pairs [m].
        finger_m: opening of each finger joint [m] (0.04 = fully open).
        exclude_links: links left out of the point and table tests (e.g. FINGER_LINKS).
        attached_hand_m: grasped object as points in the `panda_hand` frame [m], (M, 3).
        attached_radius_m: radius of the sphere around each attached point [m].
        attached_vs_table: whether the attached object is also kept above the table.
    """

    tree: cKDTree | None
    margin_m: float = 0.01
    table_z_m: float | None = 0.0
    table_margin_m: float = 0.01
    self_margin_m: float = 0.005
    finger_m: float = 0.04
    exclude_links: frozenset[str] = frozenset()
    attached_hand_m: np.ndarray | None = None
    attached_radius_m: float = 0.005
    attached_vs_table: bool = True


class RobotCollision:
    """World-frame capsules of the Panda and the distance tests built on them.

    Args:
        robot: the shared robot model; its `capsules` geometry defines the shapes.

    Attributes:
        radius_m: capsule radii [m], (K,).
        capsule_links: the link of each capsule, (K,).
        finger_tip_m: how far the finger capsules reach along hand z (the approach axis)
            from the `panda_hand` origin, their radius included [m].
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self._model = robot.model
        self._chain = ChainFK(robot.model)
        hand = self._model.frames[robot.frame_id(robot.spec.hand_frame)]
        self._hand_joint, self._hand_placement = hand.parentJoint, hand.placement.homogeneous
        joints, a_local, b_local, radii, links = [], [], [], [], []
        for geom in robot.capsules.geometryObjects:
            if not isinstance(geom.geometry, coal.Cylinder):
                continue  # the two end spheres of each capsule are implied by the cylinder
            half = geom.geometry.halfLength
            joints.append(geom.parentJoint)
            a_local.append(geom.placement.act(np.array([0.0, 0.0, -half])))
            b_local.append(geom.placement.act(np.array([0.0, 0.0, half])))
            radii.append(geom.geometry.radius)
            links.append(self._model.frames[geom.parentFrame].name)
        self._joint_idx = np.array(joints)
        self._a_local = np.array(a_local)
        self._b_local = np.array(b_local)
        self.radius_m = np.array(radii)
        self.capsule_links: tuple[str, ...] = tuple(links)
        self._base_mask = np.isin(links, list(BASE_LINKS))
        length_m = np.linalg.norm(self._b_local - self._a_local, axis=1)
        self._pieces = CapsulePieces(length_m, self.radius_m, PIECE_M)
        self._ends = np.concatenate([self._joint_idx, self._joint_idx])
        self._ends_local = np.concatenate([self._a_local, self._b_local])
        self._pairs = SelfPairs(links, self.radius_m, length_m)
        self._bounds: OrderedDict[int, tuple[cKDTree, DistanceBound]] = OrderedDict()
        self._clusters: OrderedDict[int, tuple[np.ndarray, AttachedClusters]] = OrderedDict()
        self._masks: dict[frozenset[str], np.ndarray] = {}
        # Reach of the finger capsules along hand z (approach), from one FK at home.
        a_w, b_w, hand_T = self._fk(np.asarray(robot.spec.home_q, float), 0.04)
        fingers = np.isin(links, list(FINGER_LINKS))
        ends = np.concatenate([a_w[fingers], b_w[fingers]]) - hand_T[:3, 3]
        self.finger_tip_m = float(np.max(ends @ hand_T[:3, 2]) + np.max(self.radius_m[fingers]))

    def link_mask(self, links: Iterable[str]) -> np.ndarray:
        """Boolean (K,) mask of the capsules that belong to `links`."""
        links = frozenset(links)
        if links not in self._masks:
            unknown = links - set(self.capsule_links)
            if unknown:
                raise InvalidRequest(
                    "unknown link names",
                    unknown=sorted(unknown),
                    valid=sorted(set(self.capsule_links)),
                )
            self._masks[links] = np.isin(self.capsule_links, list(links))
        return self._masks[links]

    def _world(
        self, arm_q: np.ndarray, finger_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Capsule starts and ends (N, K, 3) and T_world_hand (N, 4, 4) of N configurations."""
        arm_q = np.asarray(arm_q, float).reshape(-1, 7)
        q = np.empty((len(arm_q), self._model.nq))
        q[:, :7], q[:, 7:] = arm_q, finger_m
        placements = self._chain.placements(q)
        ends = np.einsum("nkij,kj->nki", placements[:, self._ends, :3, :3], self._ends_local)
        ends += placements[:, self._ends, :3][..., 3]
        hand = placements[:, self._hand_joint] @ self._hand_placement
        k = len(self.radius_m)
        return ends[:, :k], ends[:, k:], hand

    def _fk(self, arm_q: np.ndarray, finger_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Capsule end points (K, 3), (K, 3) and T_world_hand (4, 4) of one configuration."""
        a, b, hand = self._world(arm_q, finger_m)
        return a[0], b[0], hand[0]

    def capsules_world(
        self, arm_q: np.ndarray, finger_m: float = 0.04
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame capsules of the arm at `arm_q` [rad].

        Returns:
            Segment starts (K, 3) [m], segment ends (K, 3) [m], radii (K,) [m].
        """
        a, b, _ = self._fk(arm_q, finger_m)
        return a, b, self.radius_m.copy()

    def clearance_to_points(
        self,
        arm_q: np.ndarray,
        tree_or_points: cKDTree | np.ndarray,
        finger_m: float = 0.04,
        exclude_links: Iterable[str] = (),
        search_m: float = 0.10,
    ) -> float:
        """Smallest capsule-surface-to-point distance [m] (negative = penetration).

        Args:
            arm_q: arm joint angles [rad], (7,).
            tree_or_points: obstacle points [m] as a cKDTree or an (N, 3) array.
            finger_m: finger joint opening [m].
            exclude_links: links left out (e.g. the fingers touching a target).
            search_m: clearances above this [m] are reported as `search_m`.
        """
        tree = tree_or_points if isinstance(tree_or_points, cKDTree) else cKDTree(tree_or_points)
        a, b, _ = self._fk(arm_q, finger_m)
        keep = ~self.link_mask(exclude_links)
        return capsule_clearance(tree, a[keep], b[keep], self.radius_m[keep], search_m)

    def clear_of_table(
        self, arm_q: np.ndarray, table_z: float, margin_m: float, finger_m: float = 0.04
    ) -> bool:
        """Whether every capsule except the base ones stays `margin_m` [m] above `table_z` [m]."""
        a, b, _ = self._world(arm_q, finger_m)
        return bool(self._table_clear(a, b, ~self._base_mask, table_z, margin_m)[0])

    def self_clearance(self, arm_q: np.ndarray, finger_m: float = 0.04) -> float:
        """Smallest surface distance [m] over the checked self-collision pairs."""
        a, b, _ = self._fk(arm_q, finger_m)
        return float(np.min(self._pairs.gaps(a, b)))

    def _table_clear(self, a, b, keep: np.ndarray, table_z: float, margin_m: float) -> np.ndarray:
        """(N,) whether the lowest point of each kept capsule is above `table_z + margin_m`."""
        lowest = np.minimum(a[:, keep, 2], b[:, keep, 2]) - self.radius_m[keep]
        return np.all(lowest >= table_z + margin_m, axis=1)

    def _bound(self, tree: cKDTree) -> DistanceBound:
        """The distance bound of `tree`, made on first use and kept for the next checks."""
        return _cached(
            self._bounds,
            tree,
            lambda: DistanceBound(tree, BOUND_CELL_M, BOUND_REACH_M, BOUND_COARSE_CELL_M),
        )

    def is_valid(self, arm_q: np.ndarray, scene: CollisionScene) -> bool:
        """Whether `arm_q` [rad] keeps every clearance that `scene` asks for."""
        return bool(self.valid_mask(np.asarray(arm_q, float)[None, :], scene)[0])

    def all_valid(self, arm_q: np.ndarray, scene: CollisionScene) -> bool:
        """Whether every row of `arm_q` (N, 7) [rad] is valid; about 16 rows spread over
        the whole are checked first, so that a blocked line is rejected cheaply."""
        arm_q = np.asarray(arm_q, float).reshape(-1, 7)
        coarse = np.zeros(len(arm_q), bool)
        coarse[:: max(1, len(arm_q) // 16)] = True
        return bool(
            self.valid_mask(arm_q[coarse], scene).all()
            and self.valid_mask(arm_q[~coarse], scene).all()
        )

    def first_invalid(
        self, arm_q: np.ndarray, scene: CollisionScene, chunk: int = 64
    ) -> int | None:
        """Index of the first invalid row of `arm_q` (N, 7) [rad], or None if all are valid."""
        arm_q = np.asarray(arm_q, float).reshape(-1, 7)
        for start in range(0, len(arm_q), chunk):
            bad = np.flatnonzero(~self.valid_mask(arm_q[start : start + chunk], scene))
            if len(bad):
                return start + int(bad[0])
        return None

    def valid_mask(self, arm_q: np.ndarray, scene: CollisionScene) -> np.ndarray:
        """(N,) whether each row of `arm_q` (N, 7) [rad] keeps every clearance of `scene`."""
        if len(arm_q) == 0:
            return np.ones(0, bool)
        a, b, hand = self._world(arm_q, scene.finger_m)
        ok = self._pairs.clear(a, b, scene.self_margin_m)
        keep = ~self.link_mask(scene.exclude_links)
        if scene.table_z_m is not None:
            ok &= self._table_clear(
                a, b, keep & ~self._base_mask, scene.table_z_m, scene.table_margin_m
            )
        attached = scene.attached_hand_m
        if attached is not None and scene.attached_vs_table and scene.table_z_m is not None:
            # Lowest attached point: hand z plus the lowest of its hand-frame offsets.
            z = hand[:, 2, 3] + np.min(hand[:, 2, :3] @ attached.T, axis=1)
            ok &= z - scene.attached_radius_m >= scene.table_z_m + scene.table_margin_m
        if scene.tree is None or not ok.any():
            return ok
        rows = np.flatnonzero(ok)
        bound = self._bound(scene.tree)
        ok[rows] = self._pieces.clear(bound, a[rows], b[rows], keep, scene.margin_m)
        if attached is not None and ok.any():
            rows = np.flatnonzero(ok)
            clusters = _cached(
                self._clusters, attached, lambda: AttachedClusters(attached, ATTACHED_CLUSTER_M)
            )
            reach = scene.attached_radius_m + scene.margin_m
            ok[rows] = clusters.clear(bound, hand[rows], reach)
        return ok

    def diagnose(self, arm_q: np.ndarray, scene: CollisionScene) -> dict[str, float]:
        """Each clearance [m] that `is_valid` tests, for error evidence (> 0 means clear)."""
        a, b, hand = self._fk(arm_q, scene.finger_m)
        report = {"self_m": float(np.min(self._pairs.gaps(a, b)))}
        keep = ~self.link_mask(scene.exclude_links)
        if scene.table_z_m is not None:
            kept = keep & ~self._base_mask
            lowest = np.minimum(a[kept, 2], b[kept, 2]) - self.radius_m[kept]
            report["table_m"] = float(lowest.min() - scene.table_z_m)
        if scene.tree is not None:
            report["points_m"] = capsule_clearance(
                scene.tree, a[keep], b[keep], self.radius_m[keep], 0.1
            )
        if scene.attached_hand_m is not None:
            attached = scene.attached_hand_m @ hand[:3, :3].T + hand[:3, 3]
            if scene.tree is not None:
                dist, _ = scene.tree.query(attached, k=1)
                report["attached_points_m"] = float(dist.min() - scene.attached_radius_m)
            if scene.table_z_m is not None:
                report["attached_table_m"] = float(attached[:, 2].min() - scene.table_z_m)
        return {k: round(v, 4) for k, v in report.items()}


def _cached(cache: OrderedDict, key_object, make):
    """`make()` for `key_object`, kept in `cache` (least recently used out past
    `_MAX_CACHED`); the cache holds the object itself, so its id cannot be reused."""
    key = id(key_object)
    if key in cache:
        cache.move_to_end(key)
    else:
        cache[key] = (key_object, make())
        if len(cache) > _MAX_CACHED:
            cache.popitem(last=False)
    return cache[key][1]
