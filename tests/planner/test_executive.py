"""The executive loop against a scripted cell (a test double of the other services)."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import PlanningFailed, ServiceUnavailable, TorcError
from services.planner.config import ExecutiveConfig
from services.planner.executive import Executive
from services.planner.step_picture import DIRECT, DIRECT_TEXT
from tests.protocol.samples import bin_spec, grasp, observation, segment, traj_segment

TARGET = 1


class ScriptedCell:
    """Test double: answers each service from scripts; records what was asked."""

    def __init__(
        self, graspable_per_step, on_select=None, pick_fails=(), dropped=(), disturbs=None,
        restart=None,
    ):  # fmt: skip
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
        # every service answers from a fixed epoch; restart(key) -> True gives that key's
        # service a new one just before it answers (a supervisor restart in between)
        self.epochs: dict[str, str] = {}
        self.restart = restart or (lambda key: False)
        self.label_shapes: dict[str, list[tuple[int, ...]]] = {}  # endpoint -> scene labels
        self.world_ids = True  # perception's scenes name the simulator's objects
        self.back_drops: set[int] = set()  # ids that fall off during each move back

    def call_with_epoch(self, key, request, reply_type, timeout_s):
        service = "/".join(key.split("/")[2:-1])
        if self.restart(key):
            self.epochs[service] = f"{service}-restarted-{len(self.calls)}"
        epoch = self.epochs.setdefault(service, f"{service}-first")
        try:
            return self.call(key, request, reply_type, timeout_s), epoch
        except TorcError as exc:
            exc.evidence.setdefault("epoch", epoch)
            raise

    def disturbed_by(self, expected_id: int) -> list[int]:
        return list(self.disturbs.get(expected_id, []))

    def publish(self, key, msg):
        self.calls.append(f"publish {key}")

    def call(self, key, request, reply_type, timeout_s):
        endpoint = key.split("/")[-1]
        self.calls.append(key)
        if isinstance(getattr(request, "scene", None), m.SceneState):
            self.label_shapes.setdefault(endpoint, []).append(request.scene.labels.shape)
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
                                camera_position_world=(0.0, 0.0, 1.0),
                                world_ids=self.world_ids)  # fmt: skip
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
            fell = self.back_drops if held == 0 else self.dropped & {held}
            return m.ExecutionResult(held_object_id=held, in_bin_ids=list(self.in_bin),
                                     dropped_ids=sorted(fell),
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


def test_step_events_carry_a_picture_and_name_the_direct_pick():
    """With snapshots on every step event carries a PNG; the step that picks the graspable
    target without a policy is recorded as "target" with its reason, not the active policy."""
    cell = ScriptedCell([{2, 3}, {1, 3}], on_select=lambda r: 3)
    ex = Executive(ExecutiveConfig(ns="t", snapshots=True), cell)
    events: list[m.StepEvent] = []
    req = m.EpisodeRequest(scene="s", policy="random", seed=0, max_picks=5, episode_id="e")
    assert ex.run(req, events.append).success
    assert [(e.record.policy, e.record.object_id) for e in events] == [("random", 3), (DIRECT, 1)]
    assert events[1].record.detail == DIRECT_TEXT == "target graspable: picked directly"
    assert all(e.snapshot_png.startswith(b"\x89PNG") for e in events)


def test_grasp_and_motion_planning_get_the_scene_without_its_label_image():
    """The label image stays with the executive (pictures); the planners get 0x0."""
    cell = ScriptedCell([{2}, {1}])
    _, result = run(cell)
    assert result.success
    assert set(cell.label_shapes) == {"plan", "pick", "move"}
    assert all(shape == (0, 0) for shapes in cell.label_shapes.values() for shape in shapes)
    assert observation().segmentation.size > 0  # what perception's scene carried


@pytest.mark.parametrize("world_ids", [True, False])
def test_the_oracle_gets_the_label_image_only_with_perceptions_own_ids(world_ids):
    asked: list[m.SelectRequest] = []
    cell = ScriptedCell([{2}, {1}], on_select=lambda req: asked.append(req) or 2)
    cell.world_ids = world_ids
    run(cell, policy="oracle")
    assert len(asked) == 1
    assert (asked[0].labels_png != b"") == (not world_ids)


def test_the_target_falling_on_the_way_back_ends_the_episode_with_that_reason():
    """A non-target step whose move back knocks the target off the table: the episode ends
    there, its step kept, with the reason (not a later policy error or a budget spent)."""
    cell = ScriptedCell([{2}, {1}])
    cell.back_drops = {TARGET}
    _, result = run(cell)
    assert not result.success and result.reason == "step_failed"
    assert "on the way back" in result.detail
    assert [s.object_id for s in result.steps] == [2]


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


def test_sim_restarted_mid_episode_ends_with_service_error_not_success():
    """A sim reply from a new epoch after reset (a restart with a fresh scene) ends the
    episode with service_error naming both epochs, even though the target got picked."""
    executes = iter(range(100))
    cell = ScriptedCell(
        [{2}, {1}], restart=lambda key: key.endswith("/execute") and next(executes) == 2
    )
    _, result = run(cell)
    assert not result.success and result.reason == "service_error"
    assert "sim restarted during the episode (epoch sim-first -> sim-restarted-" in result.detail
    assert result.picks == 1  # the step whose execution came from the new sim is not counted


def test_perception_restart_ends_the_episode_and_a_grasp_restart_does_not():
    """Perception's occlusion volume is episode state, so its restart ends the episode;
    the grasp planner is stateless, so its restart is recorded and the episode succeeds."""
    perceives = iter(range(100))
    cell = ScriptedCell(
        [{2}, {1}], restart=lambda key: key.endswith("/perceive") and next(perceives) == 1
    )
    _, result = run(cell)
    assert result.reason == "service_error" and "perception restarted" in result.detail
    plans = iter(range(100))
    cell = ScriptedCell([{2}, {1}], restart=lambda key: key.endswith("/plan") and next(plans) == 1)
    _, result = run(cell)
    assert result.success and result.reason == "target_picked" and result.picks == 2
    assert cell.epochs["grasp"].startswith("grasp-restarted-")


def test_error_reply_from_a_restarted_sim_is_a_service_error():
    """An error reply carries its epoch too: a refusal from a new sim is the restart."""
    from protocol.errors import TrajectoryRejected

    class Refusing(ScriptedCell):
        def call(self, key, request, reply_type, timeout_s):
            if key.endswith("/execute") and self.epochs.get("sim", "").startswith("sim-re"):
                raise TrajectoryRejected("does not start at the measured state", rule="start")
            return super().call(key, request, reply_type, timeout_s)

    cell = Refusing([{2}, {1}], restart=lambda key: key.endswith("/execute"))
    _, result = run(cell)
    assert result.reason == "service_error" and "sim restarted" in result.detail
    assert result.picks == 0


def test_unchanged_epochs_are_recorded_and_the_episode_succeeds():
    """With every service answering from its first epoch the episode succeeds as before."""
    cell = ScriptedCell([{2}, {1}])
    _, result = run(cell)
    assert result.success and result.reason == "target_picked" and result.picks == 2
    assert sorted(cell.epochs) == ["grasp", "motion", "perception", "policy/random", "sim"]
    assert all(e.endswith("-first") for e in cell.epochs.values())


def test_a_slow_call_is_logged_with_its_key_and_time(monkeypatch, caplog):
    """A call slower than STALL_LOG_S (a busy service or a stalled link) leaves a warning
    naming the episode, the key and the time; quick calls leave none."""
    import logging

    import services.planner.executive as executive

    cell = ScriptedCell([{1, 2}])
    with caplog.at_level(logging.WARNING, logger="torc.executive"):
        run(cell)
    assert not caplog.records
    monkeypatch.setattr(executive, "STALL_LOG_S", 0.0)
    with caplog.at_level(logging.WARNING, logger="torc.executive"):
        run(cell)
    texts = [r.getMessage() for r in caplog.records]
    assert any(t.startswith("episode e: torc/t/sim/observe took ") for t in texts), texts
