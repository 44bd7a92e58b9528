"""The executive: runs one episode of observe -> perceive -> grasps -> select -> plan -> execute.

The executive calls every other service through a `client` (the bus) and asks the active
selection policy which object to remove whenever the target itself cannot be picked.
The active policy can change while an episode runs; the change takes effect next step.
Every reply names the epoch of the process that sent it; the episode's `Epochs` end it
with `service_error` when the sim or perception restarted under it (see `Epochs`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from protocol import keys as K
from protocol import messages as m
from protocol.errors import InvalidRequest, PlanningFailed, TorcError
from protocol.messages.planner import EndReason
from services.planner.config import ExecutiveConfig
from services.planner.episode import (
    EpisodeOver,
    EpisodeState,
    Epochs,
    StepFailed,
    failure_reason,
    why,
    with_times,
)
from services.planner.graph_overlay import draw_graph
from services.planner.labelled_image import labelled_png
from services.planner.labels_png import encode_labels
from services.planner.overlay import png_bytes
from services.planner.recorder import EpisodeRecorder
from services.planner.select_request import candidates_of, in_bin, select_request
from services.planner.step_picture import (
    DIRECT,
    DIRECT_TEXT,
    draw_step,
    grasp_pixels,
    step_view,
)

log = logging.getLogger("torc.executive")
STALL_LOG_S = 5.0  # a call slower than this is logged: a busy service or a stalled link [s]


class Client(Protocol):
    """What the executive needs from the bus (`Bus`, `LocalCell`)."""

    def call_with_epoch(
        self, key: str, request: Any, reply_type: type, timeout_s: float
    ) -> tuple[Any, str]:
        """The typed reply and the answering process's epoch; an error reply's epoch is in
        the raised error's ``evidence["epoch"]``."""
        ...

    def publish(self, key: str, msg: Any) -> None: ...


class Executive:
    """Runs episodes against the services of one cell."""

    def __init__(self, config: ExecutiveConfig, client: Client) -> None:
        self.config = config
        self.client = client
        self.keys = K.Keys(config.ns)
        self._policy = config.default_policy
        self._lock = threading.Lock()

    @property
    def policy(self) -> str:
        with self._lock:
            return self._policy

    def set_policy(self, name: str) -> str:
        """Make `name` the active policy from the next step on; returns the previous one."""
        K.check_name(name, "policy name")
        with self._lock:
            previous, self._policy = self._policy, name
        return previous

    def _call(
        self,
        st: EpisodeState,
        times: dict[str, float],
        service: str,
        key: str,
        req,
        rep,
        timeout_s,
        epoch_of: str = "",
    ):
        """Call `key`, time it under `service`, check the replier's epoch under `epoch_of`
        (default `service`); raises `EpisodeOver` when a service that must not restart did."""
        t0 = time.perf_counter()
        try:
            reply, epoch = self.client.call_with_epoch(key, req, rep, timeout_s)
        except TorcError as exc:
            stamp = exc.evidence.get("epoch")
            if isinstance(stamp, str):
                st.epochs.check(epoch_of or service, stamp)  # raises from within the except
            raise
        finally:
            took_s = time.perf_counter() - t0
            times[service] = times.get(service, 0.0) + took_s
            if took_s > STALL_LOG_S:
                log.warning(
                    "episode %s: %s took %.1f s (limit %.0f s): a slow service or a stalled link",
                    st.request.episode_id, key, took_s, timeout_s,
                )  # fmt: skip
        st.epochs.check(epoch_of or service, epoch)
        return reply

    # ------------------------------------------------------------------ episode

    def run(
        self, request: m.EpisodeRequest, on_step: Callable[[m.StepEvent], None] | None = None
    ) -> m.EpisodeResult:
        """Run one episode to its end; never raises for a failing service (ends with a reason).

        With `request.record`, every call and publication of the episode is published on
        the record topic as it happens (`services.planner.recorder`).
        """
        if not request.record:
            return self._run(request, on_step)
        recorder = EpisodeRecorder(self.client, self.keys, request)
        with recorder.tapping():
            result = self._run(request, on_step)
            recorder.finish(result)
        return result

    def _run(
        self, request: m.EpisodeRequest, on_step: Callable[[m.StepEvent], None] | None
    ) -> m.EpisodeResult:
        if request.max_picks < 1:
            raise InvalidRequest("max_picks must be >= 1", max_picks=request.max_picks)
        if request.policy:
            self.set_policy(request.policy)
        t_start = time.perf_counter()
        to = self.config.timeouts
        try:
            info, sim_epoch = self.client.call_with_epoch(
                self.keys.endpoint(K.SIM, K.SIM_RESET),
                m.ResetRequest(scene=request.scene, seed=request.seed),
                m.EpisodeInfo,
                to.reset_s,
            )
        except TorcError as exc:
            return m.EpisodeResult(
                episode_id=request.episode_id,
                scene=request.scene,
                policy=self.policy,
                success=False,
                reason=failure_reason(exc),
                detail=f"simulator reset failed: {exc}",
                picks=0,
                drops=0,
                steps=[],
                total_s=time.perf_counter() - t_start,
                disturbances=0,
                initial_state_hash="",
            )
        state = EpisodeState(request=request, info=info, epochs=Epochs())
        state.epochs.check(K.SIM, sim_epoch)  # the world of this episode is this sim's
        reason: EndReason = "pick_budget_spent"
        detail = f"{request.max_picks} picks made"
        while state.picks < request.max_picks:
            try:
                record, snapshot = self._step(state)
            except StepFailed as exc:
                reason, detail = exc.reason, exc.detail
                break
            except EpisodeOver as over:
                reason, detail = over.reason, over.detail
                if over.record is not None:
                    state.steps.append(over.record)
                    self._emit(request, over.record, over.snapshot, on_step)
                break
            state.steps.append(record)
            self._emit(request, record, snapshot, on_step)
            if record.outcome == "picked_target":
                reason, detail = "target_picked", f"target picked after {state.picks} picks"
                break
        return m.EpisodeResult(
            episode_id=request.episode_id,
            scene=info.scene,
            policy=self.policy,
            success=reason == "target_picked",
            reason=reason,
            detail=detail,
            picks=state.picks,
            drops=len(state.dropped),
            steps=state.steps,
            total_s=time.perf_counter() - t_start,
            disturbances=sum(len(s.disturbed_ids) for s in state.steps),
            initial_state_hash=info.initial_state_hash,
        )

    def _emit(self, request, record, snapshot: bytes, on_step) -> None:
        event = m.StepEvent(episode_id=request.episode_id, record=record, snapshot_png=snapshot)
        self.client.publish(self.keys.events(), event)
        if on_step is not None:
            on_step(event)

    def _step(self, st: EpisodeState) -> tuple[m.StepRecord, bytes]:
        to, keys = self.config.timeouts, self.keys
        times: dict[str, float] = {}
        t0 = time.perf_counter()
        step, info = len(st.steps), st.info
        try:
            obs = self._call(
                st,
                times,
                K.SIM,
                keys.endpoint(K.SIM, K.SIM_OBSERVE),
                m.ObserveRequest(),
                m.Observation,
                to.observe_s,
            )
            scene = self._call(
                st,
                times,
                K.PERCEPTION,
                keys.endpoint(K.PERCEPTION, K.PERCEIVE),
                m.PerceiveRequest(
                    observation=obs,
                    target_id=info.target_id,
                    episode_id=st.request.episode_id,
                    target_description=info.target_description,
                    table_z_m=info.table_z_m,
                    bin=info.bin,
                ),
                m.SceneState,
                to.perceive_s,
            )
            geometry = scene.geometry()  # grasp and motion planning need no label image
            plan = self._call(
                st,
                times,
                K.GRASP,
                keys.endpoint(K.GRASP, K.GRASP_PLAN),
                m.GraspRequest(
                    scene=geometry, table_z_m=info.table_z_m, seed=st.request.seed * 1000 + step
                ),
                m.GraspPlan,
                to.grasp_s,
            )
        except TorcError as exc:
            raise StepFailed(f"step {step}: sensing or grasp planning failed: {exc}") from exc
        policy = self.policy
        bin_ids = set(in_bin(st, scene))  # before this step's pick: greyed in the picture
        excluded: set[int] = set()
        failures: list[str] = []
        # The labelled image is drawn once, and only when a policy that reads it is asked.
        wants_image = policy in self.config.image_policies
        image = functools.cache(lambda: labelled_png(obs.rgb, scene.labels) if wants_image else b"")
        wants_labels = policy in self.config.label_policies or (
            policy in self.config.truth_policies and not scene.world_ids
        )
        labels = functools.cache(lambda: encode_labels(scene.labels) if wants_labels else b"")
        vlm, fallback = m.VlmUsage(), ""
        for _ in range(self.config.max_choices_per_step):
            reply = self._choose(st, scene, plan, excluded, policy, times, image, labels)
            choice, rationale = reply.object_id, reply.rationale
            vlm, fallback = vlm.plus(reply.vlm), reply.fallback or fallback
            grasps = plan.for_object(choice).grasps
            try:
                pick = self._call(
                    st,
                    times,
                    K.MOTION,
                    keys.endpoint(K.MOTION, K.MOTION_PICK),
                    m.PickRequest(
                        object_id=choice,
                        grasps=grasps,
                        scene=geometry,
                        start_q_rad=obs.arm_q_rad,
                        table_z_m=info.table_z_m,
                        bin=info.bin,
                    ),
                    m.PickPlan,
                    to.pick_s,
                )
                break
            except PlanningFailed as exc:
                failures.append(f"object {choice}: {why(exc)}")
                excluded.add(choice)
            except TorcError as exc:
                raise StepFailed(f"step {step}: motion planning failed: {exc}") from exc
        else:
            raise StepFailed(f"step {step}: no chosen object could be planned: {failures}")
        expected = choice if scene.world_ids else 0  # the sim knows objects by its own ids
        result = self._execute(st, times, pick.segments, expected, step)
        record = self._record(
            st,
            step,
            policy,
            choice,
            grasps[pick.grasp_index],
            result,
            rationale,
            scene,
            times,
            t0,
        )
        fell_back = False  # the target fell on the way back (from a failed pick's hand)
        if record.outcome != "picked_target":
            back = self._return_to_observe(times, st, result, geometry, step)
            disturbed = sorted(set(record.disturbed_ids) | set(back.disturbed_ids))
            st.dropped |= {i for i in back.dropped_ids if i != info.target_id}
            fell_back = info.target_id in back.dropped_ids
            record = dataclasses.replace(record, disturbed_ids=disturbed, drops=len(st.dropped))
        record = dataclasses.replace(record, vlm=vlm, fallback=fallback)
        record = with_times(record, times, time.perf_counter() - t0)
        grasp = grasps[pick.grasp_index]
        snapshot = self._snapshot(obs, info, scene, plan, reply, record, grasp, bin_ids, excluded)
        if fell_back:
            raise EpisodeOver(
                "step_failed",
                "the target fell off the table on the way back to the observe pose",
                record,
                snapshot,
            )
        return record, snapshot

    def _choose(
        self,
        st,
        scene,
        plan,
        excluded,
        policy,
        times,
        image: Callable[[], bytes] = bytes,
        labels: Callable[[], bytes] = bytes,
    ) -> m.SelectReply:
        info, believed = st.info, scene.target_id  # the target, or perception's belief
        target = plan.for_object(believed) if believed else None
        if target is not None and target.grasps and believed not in excluded:
            return m.SelectReply(object_id=believed, policy=DIRECT, rationale=DIRECT_TEXT)
        candidates = candidates_of(info, scene, plan, excluded | in_bin(st, scene))
        if not candidates:
            raise EpisodeOver("no_graspable_object", "no object has a valid, plannable grasp")
        request = select_request(st, scene, plan, candidates, image())
        if labels_png := labels():
            request = dataclasses.replace(request, labels_png=labels_png)
        try:
            reply = self._call(
                st,
                times,
                "policy",
                self.keys.policy_select(policy),
                request,
                m.SelectReply,
                self.config.timeouts.select_timeout_s(policy),
                epoch_of=K.policy_service(policy),
            )
        except TorcError as exc:
            raise StepFailed(f"policy {policy!r} did not choose: {exc}") from exc
        return reply

    def _execute(self, st, times, segments, object_id: int, step: int) -> m.ExecutionResult:
        try:
            return self._call(
                st,
                times,
                K.SIM,
                self.keys.endpoint(K.SIM, K.SIM_EXECUTE),
                m.ExecuteRequest(segments=segments, expected_object_id=object_id),
                m.ExecutionResult,
                self.config.timeouts.execute_s,
            )
        except TorcError as exc:
            raise StepFailed(f"step {step}: execution failed: {exc}") from exc

    def _return_to_observe(
        self, times, st: EpisodeState, result, scene, step: int
    ) -> m.ExecutionResult:
        """Move the arm out of the camera's view (the observe pose) for the next step."""
        info = st.info
        try:
            move = self._call(
                st,
                times,
                K.MOTION,
                self.keys.endpoint(K.MOTION, K.MOTION_MOVE),
                m.MoveRequest(
                    start_q_rad=result.final_q_rad,
                    goal_q_rad=info.observe_q_rad,
                    scene=scene,
                    table_z_m=info.table_z_m,
                    bin=info.bin,
                ),
                m.MovePlan,
                self.config.timeouts.move_s,
            )
        except TorcError as exc:
            raise StepFailed(f"step {step}: no way back to the observe pose: {exc}") from exc
        back = self._execute(st, times, [move.segment], 0, step)
        if back.reason:
            raise StepFailed(f"step {step}: moving to the observe pose failed: {back.reason}")
        return back

    def _record(self, st, step, policy, choice, grasp, result, rationale, scene, times, t0):
        """The step's record; the simulator's result decides the outcome (with perception's
        own ids, the object the gripper held stands for the choice)."""
        info = st.info
        target = info.target_id
        world = choice if scene.world_ids else result.held_object_id
        st.picks += 1
        st.removed = set(result.in_bin_ids)
        st.dropped |= {i for i in result.dropped_ids if i != target}
        name = info.object_names.get(world, "")
        if target in result.dropped_ids:
            raise EpisodeOver("step_failed", "the target fell off the table")
        if world and world in result.in_bin_ids:
            outcome = "picked_target" if world == target else "picked"
        elif result.held_object_id == 0:
            outcome = "grasp_missed"
        elif result.reason:
            outcome = "failed"
        else:
            outcome = "dropped"
        detail = result.reason or rationale
        return m.StepRecord(
            step=step,
            policy=policy if choice != scene.target_id else DIRECT,
            object_id=choice,
            object_name=name,
            grasp_score=grasp.score,
            outcome=outcome,
            detail=detail,
            picks=st.picks,
            drops=len(st.dropped),
            target_visible=scene.target_visible,
            service_s=dict(times),
            step_s=time.perf_counter() - t0,
            disturbed_ids=list(result.disturbed_ids),
            believed_target_id=scene.target_id if scene.target_visible else 0,
        )

    def _snapshot(
        self, obs, info, scene, plan, reply: m.SelectReply, record, grasp, in_bin, excluded
    ) -> bytes:
        """The step picture (`step_picture.py`), drawn once the step's outcome is known."""
        if not self.config.snapshots:
            return b""
        where = grasp_pixels(grasp, obs.camera)
        view = step_view(info, scene, plan, reply, record, in_bin, excluded, where)
        picture = draw_step(obs.rgb, scene.labels, view)
        if reply.graph:
            picture = draw_graph(picture, scene.labels, reply.graph, scene.target_id, reply.path)
        return png_bytes(picture)
