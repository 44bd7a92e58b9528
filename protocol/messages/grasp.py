"""Grasp planning messages: validated grasps per object and grasp-blocked-by relations."""

from __future__ import annotations

import numpy as np

from protocol.codec import array, message, struct
from protocol.messages.scene import SceneState


@struct
class Grasp:
    """A validated parallel-jaw grasp with its inverse-kinematics solutions.

    Attributes:
        T_world_hand: 4x4 pose of the `panda_hand` frame (z = approach, y = closing axis) [m].
        width_m: object extent between the finger pads [m].
        score: ranking score, higher is better (unitless).
        q_rad: arm joint positions reaching `T_world_hand` [rad].
        q_pregrasp_rad: arm joint positions at the pre-grasp pose, backed off along -z [rad].
    """

    T_world_hand: np.ndarray = array("<f8", (4, 4))
    width_m: float
    score: float
    q_rad: np.ndarray = array("<f8", (7,))
    q_pregrasp_rad: np.ndarray = array("<f8", (7,))


@struct
class ObjectGrasps:
    """Grasp planning result for one object.

    Attributes:
        object_id: the object.
        grasps: valid grasps, best first.
        n_candidates: candidates generated before validation.
        rejected: rejection reason -> count (evidence of why grasps are missing);
            "not_checked" counts the candidates left unvalidated once the planner had found
            its quota of valid grasps.
        blocked_by: other object id -> share of this object's reachable-but-blocked grasps
            that the other object blocks, in [0, 1]; empty when the object has a valid grasp
            (paper: blocked-by edges only for objects without one).
    """

    object_id: int
    grasps: list[Grasp]
    n_candidates: int
    rejected: dict[str, int]
    blocked_by: dict[int, float]


@message("torc.GraspRequest")
class GraspRequest:
    """Plan grasps for every object of a scene.

    Attributes:
        scene: perception's scene state.
        table_z_m: table top height [m].
        seed: seed for candidate sampling.
    """

    scene: SceneState
    table_z_m: float
    seed: int


@message("torc.GraspPlan")
class GraspPlan:
    """Grasps for every visible object.

    Attributes:
        objects: one entry per visible object, sorted by id.
        elapsed_s: computation time [s].
    """

    objects: list[ObjectGrasps]
    elapsed_s: float

    def for_object(self, object_id: int) -> ObjectGrasps | None:
        """The entry of `object_id`, or None when the object was not planned."""
        return next((o for o in self.objects if o.object_id == object_id), None)

    def graspable_ids(self) -> list[int]:
        """Ids of objects with at least one valid grasp."""
        return [o.object_id for o in self.objects if o.grasps]
