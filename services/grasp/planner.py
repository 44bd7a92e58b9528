"""The grasp service's handler: candidates, validation and blocked-by relations per object.

Candidates of one object come from three generators, merged by score: antipodal pairs (need
points on both sides, so mostly full or multi-view clouds), top-down footprint grasps and side
grasps from the robot's side (both work on single-view clouds).
"""

from __future__ import annotations

import hashlib
import struct
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from protocol.errors import ConfigError, InvalidRequest
from protocol.messages.volume import OcclusionVolume
from services.grasp.candidates import (
    Candidate,
    CandidateConfig,
    HandEnvelope,
    generate_candidates,
)
from services.grasp.footprint import FootprintConfig, footprint_candidates
from services.grasp.memo import Memo
from services.grasp.relations import blocker_sets, grasp_blocked_by
from services.grasp.side import SideConfig, side_candidates
from services.grasp.slab import HandReach
from services.grasp.validate import GraspResult, GraspValidator, ValidationConfig
from services.robot.kinematics import seeds_toward
from services.robot.model import RobotModel, load_robot

STATUSES = (
    "valid",
    "blocked",
    "unreachable",
    "table_collision",
    "self_collision",
    "empty",
    "too_few_points",
    "not_checked",  # not validated: the best `max_valid_per_object` valid ones were found
)
# Across requests (`services/grasp/memo.py`): the shape-only candidates of this many object
# clouds (a scene has up to ~20 objects: a few steps' worth), and this many IK solves
# (a request of a 16-object scene makes about 1,000).
SHAPE_MEMO_OBJECTS = 64
IK_MEMO_SOLVES = 8192


@dataclass(frozen=True)
class GraspPlannerConfig:
    """Everything the grasp step can tune."""

    candidates: CandidateConfig = field(default_factory=CandidateConfig)  # antipodal pairs
    footprint: FootprintConfig = field(default_factory=FootprintConfig)  # top-down, single view
    side: SideConfig = field(default_factory=SideConfig)  # from the robot's side, single view
    validation: ValidationConfig = field(default_factory=ValidationConfig)  # check thresholds
    max_valid_per_object: int = 10  # valid grasps returned per object, best first
    # Clouds with fewer points get no candidates (an object barely visible at the image edge
    # or in the bin): no grasp on them could have the validator's points between the pads.
    min_object_points: int = 8  # = validation.min_points_between_pads

    def __post_init__(self) -> None:
        if self.max_valid_per_object < 1:
            raise ConfigError("max_valid_per_object must be >= 1", got=self.max_valid_per_object)
        if self.min_object_points < 3:
            raise ConfigError(
                "min_object_points must be >= 3 (principal axes need three points)",
                got=self.min_object_points,
            )
        for name in ("candidates", "footprint", "side"):
            max_width_m = getattr(self, name).max_width_m
            if max_width_m >= self.validation.pre_close_opening_m:
                raise ConfigError(
                    f"{name}.max_width_m must be below validation.pre_close_opening_m",
                    max_width_m=max_width_m,
                    pre_close_opening_m=self.validation.pre_close_opening_m,
                )


@dataclass(frozen=True)
class ObjectGrasps:
    """Grasp planning outcome for one object.

    Attributes:
        object_id: the object.
        valid: up to `max_valid_per_object` valid grasps, score descending, with IK solutions.
        n_candidates: candidates generated.
        status_counts: candidates per validation status (all statuses present, zeros too,
            summing to `n_candidates`); validation stops at the `max_valid_per_object`-th
            valid candidate, so the rest count as "not_checked"; "too_few_points" is 1 when
            the cloud had fewer than `min_object_points` points and no candidate was
            generated for it.
        blocked_by: blocking object id -> weight in (0, 1] (see `relations.py`); empty when
            the object has a valid grasp (the paper's B holds no edge out of such objects).
        blocker_sets: minimal sets of objects whose removal frees a reachable grasp; an
            empty set first when a grasp is valid now (see `relations.blocker_sets`).
    """

    object_id: int
    valid: list[GraspResult]
    n_candidates: int
    status_counts: dict[str, int]
    blocked_by: dict[int, float]
    blocker_sets: tuple[frozenset[int], ...] = ()


class GraspPlanner:
    """Plans grasps for every object in a scene snapshot.

    Args:
        config: planner configuration.
        robot: the shared robot model; loaded from the shared URDF when omitted.
    """

    def __init__(self, config: GraspPlannerConfig | None = None, robot: RobotModel | None = None):
        self.config = config or GraspPlannerConfig()
        self.robot = robot or load_robot()
        self.shape_memo: Memo[tuple[Candidate, ...]] = Memo(SHAPE_MEMO_OBJECTS)
        self.ik_memo: Memo[np.ndarray | None] = Memo(IK_MEMO_SOLVES)

    def plan(
        self,
        points_by_id: dict[int, np.ndarray],
        normals_by_id: dict[int, np.ndarray],
        table_z: float,
        seed: int,
        only: Iterable[int] | None = None,
        occlusion: OcclusionVolume | None = None,
    ) -> dict[int, ObjectGrasps]:
        """Validated grasps and blocked-by relations of every object (or of `only` some).

        Args:
            points_by_id: (N, 3) surface points per object id, world frame [m].
            normals_by_id: (N, 3) surface normals per object id, world frame.
            table_z: table top height [m].
            seed: seed of all sampling; the same inputs and seed give the same grasps.
            only: plan for these object ids only; the others are obstacles. All when None.
            occlusion: the scene's occlusion volume; other objects' regions then block the
                hand and the arm (`occluded.py`). None: only surface points do.

        Returns:
            Object id -> its grasps, for every object id given (or in `only`).
        """
        check_inputs(points_by_id, normals_by_id)
        validator = GraspValidator(
            self.robot, self.config.validation, points_by_id, table_z, occlusion, self.ik_memo
        )
        envelope = validator.hand.envelope()
        reach = HandReach.from_hand(validator.hand)
        out: dict[int, ObjectGrasps] = {}
        wanted = sorted(points_by_id) if only is None else sorted(set(only))
        missing = [oid for oid in wanted if oid not in points_by_id]
        if missing:
            raise InvalidRequest("objects to plan for have no points", missing=missing)
        for oid in wanted:
            rng = np.random.default_rng([seed, oid])  # independent of the other objects
            points = np.asarray(points_by_id[oid], float)
            if len(points) < self.config.min_object_points:
                out[oid] = _too_few_points(oid)
                continue
            candidates = self._candidates(
                points, np.asarray(normals_by_id[oid], float), table_z, envelope, reach, rng
            )
            base_seeds = seeds_toward(self.robot, points.mean(axis=0)) if len(points) else []
            seeds = base_seeds
            results: list[GraspResult] = []
            n_valid = 0
            # The hand-only checks need no IK seed: one batch over all candidates first.
            hand = validator.geometry_statuses(oid, candidates)
            for cand, cand_hand in zip(candidates, hand, strict=True):
                result = validator.validate(oid, cand, seeds, cand_hand)
                results.append(result)
                if result.q_grasp_rad is not None:
                    seeds = [result.q_grasp_rad, *base_seeds]  # nearby grasps converge from here
                n_valid += result.status == "valid"
                if n_valid == self.config.max_valid_per_object:
                    # Candidates come best first, so these are the best valid grasps; and
                    # with a valid grasp the object has no blocked-by edge and its only
                    # minimal blocker set is the empty one: the rest cannot change the answer.
                    break
            counts: Counter[str] = Counter(r.status for r in results)
            counts["not_checked"] = len(candidates) - len(results)
            valid = [r for r in results if r.status == "valid"]
            out[oid] = ObjectGrasps(
                object_id=oid,
                valid=valid,
                n_candidates=len(candidates),
                status_counts={s: counts[s] for s in STATUSES},
                blocked_by=grasp_blocked_by(results),
                blocker_sets=blocker_sets(results),
            )
        return out

    def _candidates(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        table_z: float,
        envelope: HandEnvelope,
        reach: HandReach,
        rng: np.random.Generator,
    ) -> list[Candidate]:
        """All generators' candidates for one object, best score first (stable)."""
        cfg = self.config
        found = [
            *self._shape_candidates(points, table_z, reach),
            *generate_candidates(
                points, normals, table_z=table_z, hand=envelope, rng=rng, config=cfg.candidates
            ),
        ]
        return sorted(found, key=lambda c: -c.score)

    def _shape_candidates(
        self, points: np.ndarray, table_z: float, reach: HandReach
    ) -> tuple[Candidate, ...]:
        """Top-down and side candidates: a function of the cloud and the table height only,
        remembered across requests (their arrays read-only, so no caller can change them)."""

        def make() -> tuple[Candidate, ...]:
            cfg = self.config
            found = (
                *footprint_candidates(points, table_z=table_z, reach=reach, config=cfg.footprint),
                *side_candidates(points, table_z=table_z, reach=reach, config=cfg.side),
            )
            for c in found:
                c.T_world_hand.setflags(write=False)
                c.contacts_world.setflags(write=False)
            return found

        key = hashlib.blake2b(points.tobytes(), digest_size=20)
        key.update(struct.pack("<qd", len(points), table_z))
        return self.shape_memo.get_or_make(key.digest(), make)


def _too_few_points(oid: int) -> ObjectGrasps:
    """The outcome for an object whose cloud is too small to grasp."""
    counts = {s: 0 for s in STATUSES}
    counts["too_few_points"] = 1
    return ObjectGrasps(oid, [], 0, counts, {})


def check_inputs(points_by_id: dict[int, np.ndarray], normals_by_id: dict[int, np.ndarray]) -> None:
    """Raise InvalidRequest naming the first bad object id or array (`GraspPlanner.plan`'s
    input check)."""
    if set(points_by_id) != set(normals_by_id):
        raise InvalidRequest(
            "points_by_id and normals_by_id must have the same object ids",
            points_ids=sorted(points_by_id),
            normals_ids=sorted(normals_by_id),
        )
    for oid, pts in points_by_id.items():
        if not isinstance(oid, (int, np.integer)) or oid < 1:
            raise InvalidRequest("object ids must be ints >= 1", object_id=oid)
        shape = np.shape(pts)
        if len(shape) != 2 or shape[1] != 3 or np.shape(normals_by_id[oid]) != shape:
            raise InvalidRequest(
                "points and normals must both be (N, 3)",
                object_id=oid,
                points=shape,
                normals=np.shape(normals_by_id[oid]),
            )
