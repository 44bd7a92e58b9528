"""Capsule collision model of the Panda against point clouds, the table, a bin and itself.

The coarse capsule URDF (`RobotModel.capsules`) gives each link a cylinder capped by two
spheres; here every cylinder becomes a world-frame segment `a -> b` with a radius, so a
configuration is checked with one Pinocchio FK and a few vectorised numpy operations.
Obstacle points live in a scipy `cKDTree`; a grasped object travels as points in the
`panda_hand` frame, checked as small spheres that move with the hand.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest
from services.robot.model import RobotModel

FINGER_LINKS = frozenset({"panda_leftfinger", "panda_rightfinger"})
# link0 stands on the pedestal and link1 is a vertical column over the base axis: both
# reach down to z = 0 in every configuration, so the table test leaves them out.
BASE_LINKS = frozenset({"panda_link0", "panda_link1"})
# Self-collision pairs (checked at home and over 3000 random configurations): the distal
# links (forearm, wrist, hand, fingers) against the proximal ones (base, shoulder, upper
# arm), and the hand and fingers against the forearm. Adjacent links overlap by design and
# are never compared; link3-link5 is left out because the coarse elbow capsules overlap
# at strongly bent but physically valid elbows; link4 cannot reach link0-link2.
_HAND = ("panda_hand", *sorted(FINGER_LINKS))
_SELF_PAIRS = (
    (
        ("panda_link5", "panda_link6", "panda_link7", *_HAND),
        ("panda_link0", "panda_link1", "panda_link2"),
    ),
    (("panda_link6", "panda_link7", *_HAND), ("panda_link3",)),
    (_HAND, ("panda_link5",)),
)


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
        self._data = robot.model.createData()
        self._hand_fid = robot.frame_id(robot.spec.hand_frame)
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
        pairs = [
            (i, j)
            for distal, proximal in _SELF_PAIRS
            for i, li in enumerate(links)
            for j, lj in enumerate(links)
            if li in distal and lj in proximal
        ]
        self._pair_i = np.array([p[0] for p in pairs])
        self._pair_j = np.array([p[1] for p in pairs])
        self._pair_gap_m = self.radius_m[self._pair_i] + self.radius_m[self._pair_j]
        half_length = 0.5 * np.linalg.norm(self._b_local - self._a_local, axis=1)
        self._pair_bound_m = (
            self._pair_gap_m + half_length[self._pair_i] + half_length[self._pair_j]
        )
        # Reach of the finger capsules along hand z (approach), from one FK at home.
        a_w, b_w, hand = self._fk(np.asarray(robot.spec.home_q, float), 0.04)
        fingers = np.isin(links, list(FINGER_LINKS))
        ends = np.concatenate([a_w[fingers], b_w[fingers]]) - hand[:3, 3]
        self.finger_tip_m = float(np.max(ends @ hand[:3, 2]) + np.max(self.radius_m[fingers]))

    def link_mask(self, links: Iterable[str]) -> np.ndarray:
        """Boolean (K,) mask of the capsules that belong to `links`."""
        links = set(links)
        unknown = links - set(self.capsule_links)
        if unknown:
            raise InvalidRequest(
                "unknown link names", unknown=sorted(unknown), valid=sorted(set(self.capsule_links))
            )
        return np.isin(self.capsule_links, list(links))

    def _fk(self, arm_q: np.ndarray, finger_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Capsule end points (K, 3), (K, 3) and T_world_hand (4, 4), from one FK."""
        q = np.concatenate([np.asarray(arm_q, float), [finger_m, finger_m]])
        pin.forwardKinematics(self._model, self._data, q)
        homog = np.array([m.homogeneous for m in self._data.oMi])
        rot, trans = homog[self._joint_idx, :3, :3], homog[self._joint_idx, :3, 3]
        a = np.einsum("kij,kj->ki", rot, self._a_local) + trans
        b = np.einsum("kij,kj->ki", rot, self._b_local) + trans
        hand = pin.updateFramePlacement(self._model, self._data, self._hand_fid).homogeneous
        return a, b, hand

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
        keep = ~self.link_mask(exclude_links) if exclude_links else np.ones(len(a), bool)
        return min(search_m, _clearance(tree, a[keep], b[keep], self.radius_m[keep], search_m))

    def clear_of_table(
        self, arm_q: np.ndarray, table_z: float, margin_m: float, finger_m: float = 0.04
    ) -> bool:
        """Whether every capsule except the base ones stays `margin_m` [m] above `table_z` [m]."""
        a, b, _ = self._fk(arm_q, finger_m)
        return _table_clear(a, b, self.radius_m, ~self._base_mask, table_z, margin_m)

    def self_clearance(self, arm_q: np.ndarray, finger_m: float = 0.04) -> float:
        """Smallest surface distance [m] over the checked self-collision pairs."""
        a, b, _ = self._fk(arm_q, finger_m)
        return float(np.min(self._pair_distances(a, b)))

    def _pair_distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        i, j = self._pair_i, self._pair_j
        return segment_distances(a[i], b[i], a[j], b[j]) - self._pair_gap_m

    def _self_clear(self, a: np.ndarray, b: np.ndarray, margin_m: float) -> bool:
        """Whether every self pair keeps `margin_m` [m]; bounding spheres settle most pairs."""
        centre, i, j = 0.5 * (a + b), self._pair_i, self._pair_j
        bound = np.linalg.norm(centre[i] - centre[j], axis=1) - self._pair_bound_m
        near = bound < margin_m
        if not near.any():
            return True
        i, j = i[near], j[near]
        gap = segment_distances(a[i], b[i], a[j], b[j]) - self._pair_gap_m[near]
        return bool(np.all(gap >= margin_m))

    def is_valid(self, arm_q: np.ndarray, scene: CollisionScene) -> bool:
        """Whether `arm_q` [rad] keeps every clearance that `scene` asks for."""
        a, b, hand = self._fk(arm_q, scene.finger_m)
        if not self._self_clear(a, b, scene.self_margin_m):
            return False
        keep = ~self.link_mask(scene.exclude_links) if scene.exclude_links else None
        if scene.table_z_m is not None:
            table_keep = ~self._base_mask if keep is None else (~self._base_mask & keep)
            if not _table_clear(
                a, b, self.radius_m, table_keep, scene.table_z_m, scene.table_margin_m
            ):
                return False
        attached = None
        if scene.attached_hand_m is not None:
            attached = scene.attached_hand_m @ hand[:3, :3].T + hand[:3, 3]
            if scene.attached_vs_table and scene.table_z_m is not None:
                lowest = attached[:, 2].min() - scene.attached_radius_m
                if lowest < scene.table_z_m + scene.table_margin_m:
                    return False
        if scene.tree is None:
            return True
        if keep is not None:
            a, b, radius = a[keep], b[keep], self.radius_m[keep]
        else:
            radius = self.radius_m
        if _clearance(scene.tree, a, b, radius, scene.margin_m) < scene.margin_m:
            return False
        if attached is not None:
            reach = scene.attached_radius_m + scene.margin_m
            dist, _ = scene.tree.query(attached, k=1, distance_upper_bound=reach)
            if np.isfinite(dist).any():
                return False
        return True

    def diagnose(self, arm_q: np.ndarray, scene: CollisionScene) -> dict[str, float]:
        """Each clearance [m] that `is_valid` tests, for error evidence (> 0 means clear)."""
        a, b, hand = self._fk(arm_q, scene.finger_m)
        report = {"self_m": float(np.min(self._pair_distances(a, b)))}
        keep = (
            ~self.link_mask(scene.exclude_links) if scene.exclude_links else np.ones(len(a), bool)
        )
        if scene.table_z_m is not None:
            kept = keep & ~self._base_mask
            lowest = np.minimum(a[kept, 2], b[kept, 2]) - self.radius_m[kept]
            report["table_m"] = float(lowest.min() - scene.table_z_m)
        if scene.tree is not None:
            report["points_m"] = _clearance(scene.tree, a[keep], b[keep], self.radius_m[keep], 0.1)
        if scene.attached_hand_m is not None:
            attached = scene.attached_hand_m @ hand[:3, :3].T + hand[:3, 3]
            if scene.tree is not None:
                dist, _ = scene.tree.query(attached, k=1)
                report["attached_points_m"] = float(dist.min() - scene.attached_radius_m)
            if scene.table_z_m is not None:
                report["attached_table_m"] = float(attached[:, 2].min() - scene.table_z_m)
        return {k: round(v, 4) for k, v in report.items()}


def _table_clear(a, b, radius, keep, table_z: float, margin_m: float) -> bool:
    """Whether the lowest point of each kept capsule is above `table_z + margin_m` [m]."""
    lowest = np.minimum(a[keep, 2], b[keep, 2]) - radius[keep]
    return bool(np.all(lowest >= table_z + margin_m))


def _clearance(tree: cKDTree, a: np.ndarray, b: np.ndarray, radius: np.ndarray, search_m: float):
    """Min over capsules of point-to-segment distance minus radius [m], capped at `search_m`."""
    centre = 0.5 * (a + b)
    reach = 0.5 * np.linalg.norm(b - a, axis=1) + radius + search_m
    candidates = tree.query_ball_point(centre, reach)
    counts = np.array([len(c) for c in candidates])
    if counts.sum() == 0:
        return search_m
    idx = np.concatenate([np.asarray(c, dtype=np.intp) for c in candidates])
    owner = np.repeat(np.arange(len(a)), counts)
    pts = tree.data[idx]
    d = b[owner] - a[owner]
    t = np.einsum("ij,ij->i", pts - a[owner], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    closest = a[owner] + np.clip(t, 0.0, 1.0)[:, None] * d
    gap = np.linalg.norm(pts - closest, axis=1) - radius[owner]
    return float(min(search_m, gap.min()))


def segment_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray):
    """Closest distances [m] between segments p1->q1 and p2->q2, row by row, (P,).

    Vectorised form of the clamped closest-point computation (Ericson, Real-Time
    Collision Detection, 5.1.9), robust to degenerate and parallel segments.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    s = np.where(t < 0.0, np.clip(-c / np.maximum(a, eps), 0.0, 1.0), s)
    s = np.where(t > 1.0, np.clip((b - c) / np.maximum(a, eps), 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    point2 = e <= eps  # second segment degenerates to a point
    s = np.where(point2, np.clip(-c / np.maximum(a, eps), 0.0, 1.0), s)
    t = np.where(point2, 0.0, t)
    point1 = a <= eps  # first segment degenerates to a point
    s = np.where(point1, 0.0, s)
    t = np.where(point1, np.clip(f / np.maximum(e, eps), 0.0, 1.0), t)
    return np.linalg.norm((p1 + d1 * s[:, None]) - (p2 + d2 * t[:, None]), axis=1)
