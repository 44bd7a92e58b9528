"""ORACLE: a reference bound, not a method. It reads privileged simulator state.

At every step it asks the simulator for the true object poses and the scene file, computes
ground-truth grasp options on the true surfaces (`privileged.py`), searches pick orders for
the fewest picks that make the target graspable (`pick_order.py`) and answers the first
object of that order. With a segmentation of perception's own the request names segments:
the ORACLE then gets their label image, names each by the true object under most of its
pixels (`segment_truth.py`, against the simulator's segmentation of the same frame) and
answers the segment that shows the object it chose. Benchmarks report it as the reference
line the other policies are measured against, and `reference_pick_count` gives each scene
its optimal pick count.

Run as ``python -m services.planner.policies.oracle --ns CELL``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from typing import Any

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.errors import PlanningFailed, ServiceUnavailable
from services.common.runtime import service_main
from services.grasp.planner import GraspPlanner
from services.planner.labels_png import decode_labels
from services.planner.policies.base import PolicyService
from services.planner.policies.pick_order import SearchLimits, plan_pick_order
from services.planner.policies.privileged import (
    TrueSurfaces,
    TrueVisibility,
    VisibilityConfig,
    options_around,
)
from services.planner.policies.segment_truth import SegmentTruth
from services.sim.scene import Pose, Scene

STATE_TIMEOUT_S = 20.0


class OracleSearch:
    """Optimal pick orders on one scene from true poses.

    Renders on the thread that first calls `order`; `close` releases the renderer.

    Args:
        scene: the scene (true shapes).
        planner: the grasp planner the pipeline uses.
        limits: pick-order search bounds.
        visibility: when the target counts as seen.
    """

    def __init__(
        self,
        scene: Scene,
        planner: GraspPlanner,
        limits: SearchLimits | None = None,
        visibility: VisibilityConfig | None = None,
    ):
        self.scene = scene
        self.planner = planner
        self.limits = limits or SearchLimits()
        self.surfaces = TrueSurfaces(scene)
        self.table_z = float(scene.table.center_m[2])
        self._visibility_config = visibility
        self._visibility: TrueVisibility | None = None

    @property
    def visibility(self) -> TrueVisibility:
        if self._visibility is None:
            self._visibility = TrueVisibility(
                self.scene, self.planner.robot, self._visibility_config
            )
        return self._visibility

    def order(
        self, poses: dict[int, np.ndarray], first: list[int] | None = None, seed: int = 0
    ) -> tuple[int, ...] | None:
        """Shortest pick order ending with the target among the objects in `poses`: each
        object graspable in its turn, the target graspable and seen at the end."""
        target = self.scene.target.object_id
        hiding = self.visibility.occluders(poses, target)
        options = options_around(
            self.planner, self.surfaces, poses, self.table_z, target, seed, also=hiding
        )
        seen_cache: dict[frozenset[int], bool] = {}

        def seen(removed: frozenset[int]) -> bool:
            if removed not in seen_cache:
                seen_cache[removed] = self.visibility.seen(poses, removed, target)
            return seen_cache[removed]

        return plan_pick_order(options, target, first=first, limits=self.limits, seen=seen)

    def initial_poses(self) -> dict[int, np.ndarray]:
        """The scene file's poses (the settled start state)."""
        return {o.id: o.pose.matrix() for o in self.scene.objects}

    def close(self) -> None:
        if self._visibility is not None:
            self._visibility.close()
            self._visibility = None


def reference_pick_count(scene: Scene, planner: GraspPlanner | None = None) -> int | None:
    """The ORACLE's optimal pick count of `scene` from its start state (None: no order found)."""
    search = OracleSearch(scene, planner or GraspPlanner())
    try:
        order = search.order(search.initial_poses())
    finally:
        search.close()
    return None if order is None else len(order)


class OraclePolicy(PolicyService):
    """Chooses the first object of an optimal pick order, from privileged state.

    Args:
        ns: the cell's namespace (to reach its simulator).
        instance: instance id.
        limits: pick-order search bounds.
    """

    policy = "oracle"

    def __init__(self, ns: str, instance: str = "0", limits: SearchLimits | None = None):
        super().__init__(instance)
        self.keys = K.Keys(ns)
        self.limits = limits or SearchLimits()
        self.planner = GraspPlanner()
        self._client: Any = None
        self._search: OracleSearch | None = None
        self._episode_id: str | None = None
        self._lock = threading.Lock()

    def on_connect(self, client: Any) -> None:
        self._client = client

    def _sim(self, endpoint: str, request: Any, reply_type: type) -> Any:
        if self._client is None:
            raise ServiceUnavailable("the ORACLE is not connected to the bus yet")
        key = self.keys.endpoint(K.SIM, endpoint)
        return self._client.call(key, request, reply_type, STATE_TIMEOUT_S)

    def _scene_search(self, episode_id: str) -> OracleSearch:
        """The search for the loaded scene; the scene file is read once per episode."""
        if self._search is None or episode_id != self._episode_id:
            doc = self._sim(K.SIM_SCENE, m.SceneDocumentRequest(), m.SceneDocument)
            scene = Scene.from_dict(json.loads(doc.scene_json))
            if self._search is None or scene != self._search.scene:
                if self._search is not None:
                    self._search.close()
                self._search = OracleSearch(scene, self.planner, self.limits)
            self._episode_id = episode_id
        return self._search

    def choose(self, request: m.SelectRequest) -> tuple[int, str]:
        with self._lock:  # one search at a time: it owns a renderer and a scratch world
            return self._choose(request)

    def _choose(self, request: m.SelectRequest) -> tuple[int, str]:
        search = self._scene_search(request.episode_id)
        state = self._sim(K.SIM_STATE, m.SimStateRequest(), m.SimState)
        gone = set(state.in_bin_ids) | set(state.dropped_ids)
        poses = {
            oid: Pose(p, state.object_quats_wxyz[oid]).matrix()
            for oid, p in state.object_positions_m.items()
            if oid not in gone
        }
        if search.scene.target.object_id not in poses:
            raise PlanningFailed(
                "the target is not on the table (in the bin or fallen off): there is no "
                "order to plan",
                in_bin=sorted(state.in_bin_ids),
                dropped=sorted(state.dropped_ids),
            )
        candidates = sorted(c.object_id for c in request.candidates)
        truth = self._truth(request)
        true_of = {c: c for c in candidates} if truth is None else truth.object_of
        # a segment may show an object that is gone (seen in the bin, or fallen in view)
        true_of = {c: o for c, o in true_of.items() if o in poses}
        true_candidates = sorted({true_of[c] for c in candidates if c in true_of})
        order = search.order(poses, first=true_candidates, seed=request.seed)
        if order is not None and order[0] in true_candidates:
            why = f"reference bound: optimal order {list(order)} ({len(order)} picks)"
            if truth is None:
                return order[0], why
            segment = truth.segment_of(order[0], candidates)
            assert segment is not None  # order[0] is some candidate's object
            return segment, f"{why}; segment {segment} shows object {order[0]}"
        return self._fallback(request, candidates, search, poses, true_of)

    def _truth(self, request: m.SelectRequest) -> SegmentTruth | None:
        """Which object each segment shows, when the request's ids are perception's own
        (it then carries their label image); None when they are the simulator's."""
        if not request.labels_png:
            return None
        labels = decode_labels(request.labels_png)
        frame = self._sim(K.SIM_OBSERVE, m.ObserveRequest(), m.Observation)  # same frame
        return SegmentTruth.of(labels, frame.segmentation)

    def _fallback(
        self,
        request: m.SelectRequest,
        candidates: list[int],
        search: OracleSearch,
        poses: dict[int, np.ndarray],
        true_of: dict[int, int],
    ) -> tuple[int, str]:
        """No optimal order starts with a candidate: the one whose removal shows most of
        the target, then the target's main blocker by the request's weights."""
        target = search.scene.target.object_id  # the true target; the request's ids may not
        believed = request.target_id  # be the simulator's: its weights name its own target
        weight = {e.blocker: e.weight for e in request.blocked_by if e.blocked == believed}
        visibility = search.visibility

        def shown(c: int) -> float:
            if c not in true_of:  # a segment over no object
                return 0.0
            return visibility.fraction(poses, frozenset({true_of[c]}), target)

        fractions = {c: shown(c) for c in candidates}
        best = max(candidates, key=lambda c: (round(fractions[c], 2), weight.get(c, 0.0), -c))
        return best, (
            f"reference bound: no order within {self.limits.max_removals} removals starts with "
            f"a candidate; removing the one that shows most of the target ({fractions[best]:.0%})"
        )


def build(args: argparse.Namespace) -> OraclePolicy:
    return OraclePolicy(args.ns, args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc ORACLE selection policy (reference bound, privileged)", build))
