"""The arm's links at a grasp's IK configurations: clear of the table and of the objects.

`ArmTableCheck` keeps the arm's capsules above the table (the paper's "IK solution that is
collision-free with the tabletop"). `ArmClearance` is rule 5 of the validation: the paper
builds a "grasp blocked by" edge when "the robot configurations corresponding to IK
solutions of grasps of v1 result in collision with v2 (or its corresponding occlusion
volume)". The hand and fingers are checked with the finer box model of `validate.py`; here
the rest of the arm is: every capsule of `robot.capsules` (the capsule URDF that motion
planning uses too) outside `exempt_links`, placed by `pinocchio.updateGeometryPlacements`.

Obstacles are coal octrees, one per object's surface points (each point becomes the octree
cell of edge `point_cell_m` holding it) and one per occluder set of `OccludedRegions` (cells
are the voxels themselves: the centres are inserted relative to the grid origin with the
voxel edge as resolution). A link collides with an octree when it comes within `margin_m`
of an occupied cell (coal's `security_margin`).

For a grasp of object `g`:

- another object's points or a region not hiding `g` in collision name their ids as
  blockers (region rule as in `occluded.py`: a voxel hidden by `g` may be `g` itself);
- `g`'s own points in collision make the configuration unusable (the arm would push
  through the object it grasps); no exemption is needed for top grasps: the wrist's
  lowest capsule (link7) ends 2.3 cm above the palm face, which the hand test already
  keeps above every point between the fingers.

Link AABBs (from coal) against obstacle AABBs skip the octree query for far pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from services.grasp.occluded import OccludedRegions
from services.robot.model import RobotModel


@dataclass(frozen=True)
class ArmContact:
    """What the arm's links touch at one or more configurations.

    Attributes:
        own: whether some link touches the grasped object's own points.
        blocking_ids: the other objects whose points or regions some link touches.
        ik_dependent: whether a touching link is one that another IK solution of the same
            hand poses could move (any but the wrist link rigid with the hand); False means
            re-solving IK cannot clear these contacts.
    """

    own: bool
    blocking_ids: frozenset[int]
    ik_dependent: bool = False


class ArmTableCheck:
    """Lowest point of the arm's collision capsules (`robot.capsules`) above the table."""

    def __init__(self, robot: RobotModel, exempt_links: tuple[str, ...]) -> None:
        self.robot = robot
        self._data = robot.model.createData()
        kept = [
            g
            for g in robot.capsules.geometryObjects
            if robot.model.frames[g.parentFrame].name not in exempt_links
        ]
        self._joint = np.array([g.parentJoint for g in kept])
        self._p_joint = np.array([g.placement.translation for g in kept])  # centre in joint [m]
        self._axis_joint = np.array([g.placement.rotation[:, 2] for g in kept])
        self._radius = np.array([g.geometry.radius for g in kept])
        self._half_len = np.array([getattr(g.geometry, "halfLength", 0.0) for g in kept])
        self._is_cylinder = np.array([isinstance(g.geometry, coal.Cylinder) for g in kept])

    def lowest_z(self, arm_q: np.ndarray, finger_m: float) -> float:
        """World z of the lowest capsule point [m] at arm joints `arm_q` [rad]."""
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, self.robot.full_q(arm_q, finger_m))
        rot_z = np.array([data.oMi[j].rotation[2] for j in range(model.njoints)])  # (J, 3)
        trans_z = np.array([data.oMi[j].translation[2] for j in range(model.njoints)])
        centre_z = trans_z[self._joint] + np.einsum("ij,ij->i", rot_z[self._joint], self._p_joint)
        axis_z = np.abs(np.einsum("ij,ij->i", rot_z[self._joint], self._axis_joint))
        ring = np.where(
            self._is_cylinder, self._radius * np.sqrt(np.clip(1 - axis_z**2, 0, 1)), self._radius
        )
        return float(np.min(centre_z - self._half_len * axis_z - ring))


class ArmClearance:
    """Collision tests of the arm's capsule links against the scene's objects and regions.

    Args:
        robot: the shared robot model.
        points_by_id: (N, 3) surface points per object id, world frame [m].
        regions: the occluded voxels by occluder set.
        margin_m: clearance required between a link and an occupied cell [m].
        point_cell_m: octree cell edge for surface points [m].
        exempt_links: links not checked here.
    """

    def __init__(
        self,
        robot: RobotModel,
        points_by_id: dict[int, np.ndarray],
        regions: OccludedRegions,
        margin_m: float,
        point_cell_m: float,
        exempt_links: tuple[str, ...],
    ) -> None:
        self.robot = robot
        self._data = robot.model.createData()
        self._geom_data = pin.GeometryData(robot.capsules)
        # One coal capsule per cylinder of the capsule URDF: its two end spheres (same
        # radius, at the cylinder's ends) make it a capsule, as in `robot/collision.py`.
        self._index = [
            i
            for i, g in enumerate(robot.capsules.geometryObjects)
            if isinstance(g.geometry, coal.Cylinder)
            and robot.model.frames[g.parentFrame].name not in exempt_links
        ]
        self._links = [
            coal.CollisionObject(self._capsule(robot.capsules.geometryObjects[i].geometry))
            for i in self._index
        ]
        # Links on the hand's joint (link7) sit where the hand pose puts them, whatever
        # the IK solution; each obstacle is tested against the others first.
        hand_joint = robot.model.frames[robot.frame_id(robot.spec.hand_frame)].parentJoint
        self._rigid = np.array(
            [robot.capsules.geometryObjects[i].parentJoint == hand_joint for i in self._index]
        )
        self._request = coal.CollisionRequest()
        self._request.security_margin = margin_m
        self._margin_m = margin_m
        # Obstacle octrees: the ids each stands for, the object owning a point octree
        # (None for a region), the coal object and its (G, 3) AABB corners [m].
        self._ids: list[frozenset[int]] = []
        self._owner: list[int | None] = []
        self._objects: list[coal.CollisionObject] = []
        boxes: list[tuple[np.ndarray, np.ndarray]] = []
        for oid in sorted(points_by_id):
            points = np.asarray(points_by_id[oid], float).reshape(-1, 3)
            if len(points):
                boxes.append(
                    self._add(frozenset({int(oid)}), int(oid), points, np.zeros(3), point_cell_m)
                )
        for ids, centres in zip(regions.sets, regions.centres_m, strict=True):
            boxes.append(self._add(ids, None, centres, regions.origin_m, regions.voxel_m))
        self._lo = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self._hi = np.array([b[1] for b in boxes]).reshape(-1, 3)
        self._for_object: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @staticmethod
    def _capsule(cylinder: coal.Cylinder) -> coal.Capsule:
        """The capsule of a URDF cylinder and its end spheres."""
        return coal.Capsule(cylinder.radius, 2.0 * cylinder.halfLength)

    def _add(
        self,
        ids: frozenset[int],
        owner: int | None,
        points: np.ndarray,
        anchor: np.ndarray,
        cell_m: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Register the octree of `points` [m], built relative to `anchor` [m]; its AABB."""
        tree = coal.makeOctree(np.ascontiguousarray(points - anchor), cell_m)
        self._objects.append(coal.CollisionObject(tree, coal.Transform3s(np.eye(3), anchor)))
        self._ids.append(ids)
        self._owner.append(owner)
        # Cells hold their points; a cell reaches at most one edge beyond its point.
        return points.min(axis=0) - cell_m, points.max(axis=0) + cell_m

    def _relevant(self, oid: int) -> tuple[np.ndarray, np.ndarray]:
        """(G,) masks of the obstacles that block a grasp of `oid` and of its own points."""
        if oid not in self._for_object:
            own = np.array([owner == oid for owner in self._owner], bool)
            other = np.array([oid not in ids for ids in self._ids], bool)
            self._for_object[oid] = (other, own)
        return self._for_object[oid]

    def _place(self, arm_q: np.ndarray, finger_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Move the link objects to `arm_q` [rad]; their (L, 3) AABB corners [m]."""
        model = self.robot.model
        q = self.robot.full_q(arm_q, finger_m)
        pin.forwardKinematics(model, self._data, q)
        pin.updateGeometryPlacements(model, self._data, self.robot.capsules, self._geom_data)
        lo, hi = np.empty((len(self._links), 3)), np.empty((len(self._links), 3))
        for k, (i, obj) in enumerate(zip(self._index, self._links, strict=True)):
            obj.setTransform(self._geom_data.oMg[i])
            obj.computeAABB()
            box = obj.getAABB()
            lo[k], hi[k] = box.min_, box.max_
        return lo - self._margin_m, hi + self._margin_m

    def _touching(self, links: np.ndarray, g: int) -> int | None:
        """The first link of `links` (IK-dependent ones first) colliding with obstacle `g`."""
        for k in sorted(links, key=lambda k: self._rigid[k]):
            result = coal.CollisionResult()
            if coal.collide(self._links[k], self._objects[g], self._request, result):
                return int(k)
        return None

    def check(self, oid: int, arm_qs: list[np.ndarray], finger_m: float) -> ArmContact:
        """What the links touch at each configuration of `arm_qs`, for a grasp of `oid`.

        Args:
            oid: the grasped object.
            arm_qs: arm configurations (7 joints [rad]), e.g. grasp and pre-grasp.
            finger_m: opening of each finger joint [m].

        Returns:
            Whether the own points are touched (checking stops there) and the blockers.
        """
        other, own = self._relevant(oid)
        found: set[int] = set()
        dependent = False
        for arm_q in arm_qs:
            lo, hi = self._place(np.asarray(arm_q, float), finger_m)
            near = np.all((lo[:, None] <= self._hi[None]) & (hi[:, None] >= self._lo[None]), axis=2)
            for g in map(int, np.nonzero(near.any(axis=0) & (other | own))[0]):
                if other[g] and self._ids[g] <= found:
                    continue
                k = self._touching(np.nonzero(near[:, g])[0], g)
                if k is None:
                    continue
                dependent |= not self._rigid[k]
                if own[g]:
                    return ArmContact(True, frozenset(found), dependent)
                found |= self._ids[g]
        return ArmContact(False, frozenset(found), dependent)
