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

Link AABBs against obstacle AABBs skip the octree query for far pairs. A link's box is its
capsule's exact box, computed from the joint placements; coal's own capsule AABB (the box
of a rotated bounding box) is looser, so fewer pairs reach coal, with the same contacts.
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
        self._joints = sorted({g.parentJoint for g in kept})  # the joints carrying them
        self._row = np.array([self._joints.index(g.parentJoint) for g in kept])
        self._p_joint = np.array([g.placement.translation for g in kept])  # centre in joint [m]
        self._axis_joint = np.array([g.placement.rotation[:, 2] for g in kept])
        self._radius = np.array([g.geometry.radius for g in kept])
        self._half_len = np.array([getattr(g.geometry, "halfLength", 0.0) for g in kept])
        self._is_cylinder = np.array([isinstance(g.geometry, coal.Cylinder) for g in kept])

    def lowest_z(self, arm_q: np.ndarray, finger_m: float) -> float:
        """World z of the lowest capsule point [m] at arm joints `arm_q` [rad]."""
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, self.robot.full_q(arm_q, finger_m))
        oMi = data.oMi
        z_rows = np.array([oMi[j].homogeneous[2] for j in self._joints])  # world z rows (J, 4)
        rot_z = np.ascontiguousarray(z_rows[self._row, :3])  # (capsules, 3)
        centre_z = z_rows[self._row, 3] + np.einsum("ij,ij->i", rot_z, self._p_joint)
        axis_z = np.abs(np.einsum("ij,ij->i", rot_z, self._axis_joint))
        sin_sq = np.minimum(np.maximum(1.0 - axis_z * axis_z, 0.0), 1.0)  # sin^2 of the tilt
        ring = np.where(self._is_cylinder, self._radius * np.sqrt(sin_sq), self._radius)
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
        self._order = sorted(range(len(self._index)), key=lambda k: self._rigid[k])
        # Each capsule in its joint's frame: centre, axis [m] and half extents along it [m].
        capsules = [robot.capsules.geometryObjects[i] for i in self._index]
        self._joints = sorted({g.parentJoint for g in capsules})
        self._row = np.array([self._joints.index(g.parentJoint) for g in capsules])
        self._p_joint = np.array([g.placement.translation for g in capsules])
        self._axis_joint = np.array([g.placement.rotation[:, 2] for g in capsules])
        self._half_len = np.array([g.geometry.halfLength for g in capsules])
        self._radius = np.array([g.geometry.radius for g in capsules])
        self._moved: list[bool] = []  # links whose coal object is at the placed configuration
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
        """Forward kinematics at `arm_q` [rad]; the links' (L, 3) AABB corners grown by the
        margin [m]. Their coal objects follow only when a test needs them (`_move`)."""
        model = self.robot.model
        pin.forwardKinematics(model, self._data, self.robot.full_q(arm_q, finger_m))
        oMi = self._data.oMi
        H = np.array([oMi[j].homogeneous for j in self._joints])[self._row]  # (L, 4, 4)
        R = H[:, :3, :3]
        centre = H[:, :3, 3] + np.einsum("lij,lj->li", R, self._p_joint)
        axis = np.einsum("lij,lj->li", R, self._axis_joint)
        # The capsule's box (both end spheres'), 10 um more than the margin so that no
        # rounding or GJK tolerance drops a pair coal would find in contact.
        half = (
            np.abs(axis) * self._half_len[:, None] + (self._radius + self._margin_m + 1e-5)[:, None]
        )
        self._moved = [False] * (len(self._links) + 1)  # the last: geometry placements done
        return centre - half, centre + half

    def _move(self, k: int) -> None:
        """Put link `k`'s coal object where the last `_place` put the link."""
        if not self._moved[-1]:
            model, capsules = self.robot.model, self.robot.capsules
            pin.updateGeometryPlacements(model, self._data, capsules, self._geom_data)
            self._moved[-1] = True
        if not self._moved[k]:
            self._links[k].setTransform(self._geom_data.oMg[self._index[k]])
            self._moved[k] = True

    def _touching(self, near: list[bool], g: int) -> int | None:
        """The first link whose AABB is `near` obstacle `g` (IK-dependent links first) that
        collides with it."""
        for k in self._order:
            if not near[k]:
                continue
            self._move(k)
            if coal.collide(
                self._links[k], self._objects[g], self._request, coal.CollisionResult()
            ):
                return k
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
            near_links = near.T.tolist()  # per obstacle: whether each link's AABB meets it
            for g in np.nonzero(near.any(axis=0) & (other | own))[0].tolist():
                if other[g] and self._ids[g] <= found:
                    continue
                k = self._touching(near_links[g], g)
                if k is None:
                    continue
                dependent |= not self._rigid[k]
                if own[g]:
                    return ArmContact(True, frozenset(found), dependent)
                found |= self._ids[g]
        return ArmContact(False, frozenset(found), dependent)
