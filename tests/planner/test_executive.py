"""The executive loop against a scripted cell (a test double of the other services)."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import PlanningFailed, ServiceUnavailable
from services.planner.config import ExecutiveConfig
from services.planner.executive import Executive
from tests.protocol.samples import bin_spec, grasp, observation, segment, traj_segment

TARGET = 1


class ScriptedCell:
    """Test double: answers each service from scripts; records what was asked."""

    def __init__(
        self, graspable_per_step, on_select=None, pick_fails=(), dropped=(), disturbs=None
    ):
        self.graspable_per_step = graspable_per_step  # list of sets of graspable ids
        self.on_select = on_select or (lambda req: req.candidates[0].object_id)
        self.pick_fails = set(pick_fails)
        self.dropped = set(dropped)
        self.step = -1
        self.calls: list[str] = []
        self.select_keys: list[str] = []
        self.in_bin: list[int] = []
        # expected object id (0 = the move back) -> ids that execution reports disturbed
        self.disturbs: dict[int, list[int]] = disturbs or {}

    def disturbed_by(self, expected_id: int) -> list[int]:
        return list(self.disturbs.get(expected_id, []))

    def publish(self, key, msg):
        self.calls.append(f"publish {key}")

    def call(self, key, request, reply_type, timeout_s):
        endpoint = key.split("/")[-1]
        self.calls.append(key)
        if endpoint == "reset":
            return m.EpisodeInfo(scene="s", target_id=TARGET, target_description="the mug",
                                 object_names={1: "mug", 2: "box", 3: "can"}, table_z_m=0.0,
                                 bin=bin_spec(), observe_q_rad=np.zeros(7),
                                 initial_state_hash="feedc0de12345678")  # fmt: skip
        if endpoint == "observe":
            self.step += 1
            return observation()
        if endpoint == "perceive":
            ids = sorted({1, 2, 3} - set(self.in_bin))
            return m.SceneState(stamp_s=0.0, objects=[segment(i) for i in ids],
                                labels=request.observation.segmentation, target_id=TARGET,
                                target_visible=TARGET in self._graspable(),
                                camera_position_world=(0.0, 0.0, 1.0))  # fmt: skip
        if endpoint == "plan":
            graspable = self._graspable()
            return m.GraspPlan(objects=[
                m.ObjectGrasps(object_id=i, grasps=[grasp()] if i in graspable else [],
                               n_candidates=4, rejected={}, blocked_by={} if i != 1 else {2: 1.0})
                for i in sorted({1, 2, 3} - set(self.in_bin))], elapsed_s=0.0)  # fmt: skip
        if endpoint == "select":
            self.select_keys.append(key)
            chosen = self.on_select(request)
            if isinstance(chosen, Exception):
                raise chosen
            return m.SelectReply(object_id=chosen, policy="scripted", rationale="script")
        if endpoint == "pick":
            if request.object_id in self.pick_fails:
                raise PlanningFailed(
                    "no grasp allows all four pick motions",
                    failures=["grasp 0: approach: start in collision"],
                )
            self.picking = request.object_id
            return m.PickPlan(object_id=request.object_id, grasp_index=0,
                              segments=[traj_segment()], failures=[], elapsed_s=0.1)  # fmt: skip
        if endpoint == "move":
            return m.MovePlan(segment=traj_segment())
        if endpoint == "execute":
            held = request.expected_object_id
            if held and held not in self.dropped:
                self.in_bin.append(held)
            return m.ExecutionResult(held_object_id=held, in_bin_ids=list(self.in_bin),
                                     dropped_ids=sorted(self.dropped & {held}),
                                     final_q_rad=np.zeros(7), max_tracking_error_rad=0.0,
                                     elapsed_s=0.0, sim_time_s=1.0, reason="",
                                     disturbed_ids=self.disturbed_by(held))  # fmt: skip
        raise AssertionError(f"unexpected call {key}")

    def _graspable(self):
        return self.graspable_per_step[min(self.step, len(self.graspable_per_step) - 1)]


def run(cell, max_picks=5, policy="random"):
    ex = Executive(ExecutiveConfig(ns="t", snapshots=False), cell)
    req = m.EpisodeRequest(scene="s", policy=policy, seed=0, max_picks=max_picks, episode_id="e")
    return ex, ex.run(req)


def test_graspable_target_is_picked_without_asking_the_policy():
    """When the target has a valid grasp it is picked at once and the episode succeeds."""
    cell = ScriptedCell([{1, 2}])
    _, result = run(cell)
    assert result.success and result.reason == "target_picked" and result.picks == 1
    assert cell.select_keys == []
    assert result.steps[0].outcome == "picked_target"


def test_policy_removes_a_blocker_then_the_target_is_picked():
    """A hidden target: the policy picks among non-target candidates, then the target goes."""
    seen = []
    cell = ScriptedCell([{2, 3}, {1, 3}], on_select=lambda r: seen.append(r) or 3)
    _, result = run(cell)
    assert result.success and result.picks == 2
    assert [s.object_id for s in result.steps] == [3, 1]
    assert sorted(c.object_id for c in seen[0].candidates) == [2, 3]
    assert seen[0].blocked_by == [m.BlockedBy(blocked=1, blocker=2, weight=1.0)]
    assert cell.select_keys == ["torc/t/policy/random/select"]


def test_no_candidate_ends_with_no_graspable_object():
    """Nothing graspable: the episode ends with that reason and no pick."""
    _, result = run(ScriptedCell([set()]))
    assert not result.success and result.reason == "no_graspable_object" and result.picks == 0


def test_pick_budget_is_enforced():
    """A target that never becomes graspable ends the episode when the budget is spent."""
    _, result = run(ScriptedCell([{2, 3}]), max_picks=2)
    assert result.reason == "pick_budget_spent" and result.picks == 2


def test_unavailable_policy_ends_the_step_with_a_reason():
    """A policy that is not running ends the episode as a service error, naming the policy."""
    cell = ScriptedCell([{2}], on_select=lambda r: ServiceUnavailable("nothing serves it"))
    _, result = run(cell, policy="vlm")
    assert result.reason == "service_error" and "vlm" in result.detail


def test_policy_switch_takes_effect_at_the_next_step():
    """set_policy during step 0 changes the policy asked at step 1, not step 0."""
    holder = {}

    def select(req):
        if req.step == 0:
            holder["ex"].set_policy("other")
        return req.candidates[0].object_id

    cell = ScriptedCell([{2, 3}, {3}, {1}], on_select=select)
    ex = Executive(ExecutiveConfig(ns="t", snapshots=False), cell)
    holder["ex"] = ex
    ex.run(m.EpisodeRequest(scene="s", policy="random", seed=0, max_picks=5, episode_id="e"))
    assert cell.select_keys == ["torc/t/policy/random/select", "torc/t/policy/other/select"]


def test_unplannable_choice_is_excluded_and_the_policy_asked_again():
    """When motion planning fails for the choice, the next choice excludes that object."""
    asked = []

    def select(req):
        asked.append(sorted(c.object_id for c in req.candidates))
        return req.candidates[0].object_id

    cell = ScriptedCell([{2, 3}, {1}], on_select=select, pick_fails={2})
    _, result = run(cell)
    assert asked[:2] == [[2, 3], [3]]
    assert result.success and result.steps[0].object_id == 3


def test_dropped_target_fails_the_episode():
    """A target that falls off the table ends the episode with step_failed."""
    _, result = run(ScriptedCell([{1}], dropped={1}))
    assert result.reason == "step_failed" and "fell" in result.detail


def test_bad_pick_budget_is_rejected():
    """max_picks < 1 is an invalid request."""
    from protocol.errors import InvalidRequest

    with pytest.raises(InvalidRequest):
        run(ScriptedCell([{1}]), max_picks=0)


def test_disturbances_of_a_step_and_the_initial_state_reach_the_result():
    """A step's disturbed objects are those of its pick and of the way back (each once);
    the episode sums them over steps and carries the reset's initial-state hash."""
    cell = ScriptedCell([{2}, {1}], disturbs={2: [3], 0: [3, 5], 1: [4]})
    _, result = run(cell)
    assert result.success
    assert [s.disturbed_ids for s in result.steps] == [[3, 5], [4]]
    assert result.disturbances == 3
    assert result.initial_state_hash == "feedc0de12345678"
