"""One valid instance of every wire message, for round-trip tests."""

from __future__ import annotations

import numpy as np

from protocol import messages as m

RNG = np.random.default_rng(0)


def camera() -> m.CameraInfo:
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    return m.CameraInfo(K=K, T_world_camera=np.eye(4), width_px=640, height_px=480)


def observation(h: int = 48, w: int = 64) -> m.Observation:
    return m.Observation(
        stamp_s=1.5,
        rgb=RNG.integers(0, 255, (h, w, 3), dtype=np.uint8),
        depth_m=RNG.random((h, w), dtype=np.float32),
        segmentation=RNG.integers(0, 4, (h, w)).astype(np.int32),
        camera=camera(),
        arm_q_rad=np.zeros(7),
        gripper_width_m=0.08,
    )


def segment(oid: int = 1) -> m.ObjectSegment:
    pts = RNG.random((20, 3), dtype=np.float32)
    nrm = np.tile(np.array([0, 0, 1], np.float32), (20, 1))
    return m.ObjectSegment(
        object_id=oid,
        pixel_count=20,
        bbox_px=(1, 2, 3, 4),
        points_world=pts,
        normals_world=nrm,
        centroid_world=tuple(float(v) for v in pts.mean(0)),
    )


def occlusion_volume() -> m.OcclusionVolume:
    states = np.zeros((4, 3, 2), np.uint8)
    states[1] = 3  # occluded
    states[2, 1] = 2  # occupied
    set_index = np.zeros(states.shape, np.int64)
    set_index[1, 2] = 1
    return m.OcclusionVolume.from_dense((0.1, -0.2, 0.0), 0.01, states, set_index, [[1], [1, 2]])


def boundary() -> m.Boundary:
    def side(oid: int, n: int, depth: float) -> m.BoundarySide:
        return m.BoundarySide(
            object_id=oid,
            pixel_count=n,
            mean_depth_m=depth,
            normal_z=np.linspace(0, 1, n, dtype=np.float32),
            gap_m=np.full(n, 0.01, np.float32),
            dz_m=np.full(n, -0.02, np.float32),
        )

    return m.Boundary(a=side(1, 3, 1.2), b=side(2, 4, 1.3))


def scene_state() -> m.SceneState:
    return m.SceneState(
        stamp_s=1.0,
        objects=[segment(1), segment(2)],
        labels=np.zeros((4, 5), np.int32),
        target_id=2,
        target_visible=True,
        camera_position_world=(0.0, 0.0, 1.0),
        occlusion=occlusion_volume(),
        boundaries=[boundary()],
        bin_contents_world=np.full((2, 3), 0.1, np.float32),
    )


def grasp() -> m.Grasp:
    return m.Grasp(
        T_world_hand=np.eye(4),
        width_m=0.05,
        score=0.9,
        q_rad=np.zeros(7),
        q_pregrasp_rad=np.ones(7),
    )


def bin_spec() -> m.BinSpec:
    return m.BinSpec(center_m=(0.35, -0.62, -0.05), inner_size_m=(0.3, 0.26), wall_height_m=0.1)


def traj_segment() -> m.TrajectorySegment:
    return m.TrajectorySegment(
        name="approach",
        times_s=np.array([0.0, 0.5, 1.0]),
        q_rad=np.zeros((3, 7)),
        gripper_after="open",
        planning_s=0.2,
    )


def vlm_usage() -> m.VlmUsage:
    return m.VlmUsage(
        calls=2,
        cached=1,
        input_tokens=1200,
        output_tokens=80,
        latency_s=3.5,
        cost_usd=0.002,
        backend="gemini",
        model="gemini-robotics-er-1.5",
    )


def step_record() -> m.StepRecord:
    return m.StepRecord(
        step=0,
        policy="random",
        object_id=3,
        object_name="box",
        grasp_score=0.5,
        outcome="picked",
        detail="",
        picks=1,
        drops=0,
        target_visible=False,
        service_s={"grasp": 0.4},
        step_s=3.0,
        disturbed_ids=[4],
        vlm=vlm_usage(),
        fallback="random",
    )


def all_messages() -> list[object]:
    """One instance of every registered message type."""
    return [
        m.ErrorReply(code="decode", message="bad", evidence={"field": "x"}, service="sim"),
        m.HealthRequest(),
        m.HealthReply(service="sim", instance="1", version="0.1", uptime_s=2.0, detail={}),
        m.ObserveRequest(),
        observation(),
        m.EpisodeInfoRequest(),
        m.ResetRequest(scene="demo", seed=3),
        m.EpisodeInfo(
            scene="demo",
            target_id=2,
            target_description="the small red mug",
            object_names={1: "box", 2: "mug"},
            table_z_m=0.0,
            bin=bin_spec(),
            observe_q_rad=np.zeros(7),
        ),
        m.SimStateRequest(),
        m.SceneDocumentRequest(),
        m.SceneDocument(scene="demo", scene_json='{"schema": "torc.scene/1"}'),
        m.SimState(
            scene="demo",
            object_positions_m={1: (0.5, 0.0, 0.0)},
            object_quats_wxyz={1: (1.0, 0.0, 0.0, 0.0)},
            in_bin_ids=[1],
            dropped_ids=[],
            sim_time_s=3.0,
        ),
        m.PerceiveRequest(observation=observation(), target_id=2, episode_id="e"),
        m.PerceiveRequest(observation=observation(), target_id=2, bin=bin_spec()),
        scene_state(),
        m.GraspRequest(scene=scene_state(), table_z_m=0.0, seed=1),
        m.GraspPlan(
            objects=[
                m.ObjectGrasps(
                    object_id=1,
                    grasps=[grasp()],
                    n_candidates=10,
                    rejected={"blocked": 3},
                    blocked_by={2: 1.0},
                )
            ],
            elapsed_s=0.1,
        ),
        m.PickRequest(
            object_id=1,
            grasps=[grasp()],
            scene=scene_state(),
            start_q_rad=np.zeros(7),
            table_z_m=0.0,
            bin=bin_spec(),
        ),
        m.PickPlan(
            object_id=1, grasp_index=0, segments=[traj_segment()], failures=[], elapsed_s=1.0
        ),
        m.MoveRequest(
            start_q_rad=np.zeros(7),
            goal_q_rad=np.ones(7),
            scene=scene_state(),
            table_z_m=0.0,
            bin=bin_spec(),
        ),
        m.MovePlan(segment=traj_segment()),
        m.ExecuteRequest(segments=[traj_segment()], expected_object_id=1),
        m.ExecutionResult(
            held_object_id=1,
            in_bin_ids=[1],
            dropped_ids=[],
            final_q_rad=np.zeros(7),
            max_tracking_error_rad=0.01,
            elapsed_s=2.0,
            sim_time_s=5.0,
            reason="",
            disturbed_ids=[2, 5],
        ),
        m.SelectRequest(
            episode_id="e",
            step=0,
            target_id=2,
            target_description="the mug",
            target_visible=False,
            candidates=[
                m.Candidate(object_id=1, name="box", best_score=0.3, n_grasps=2, pixel_count=9)
            ],
            visible_ids=[1],
            blocked_by=[m.BlockedBy(blocked=2, blocker=1, weight=1.0)],
            seed=0,
            boundaries=[boundary()],
            occlusion_m3={1: 2e-5},
        ),
        m.SelectRequest(
            episode_id="e",
            step=1,
            target_id=2,
            target_description="the mug",
            target_visible=True,
            candidates=[
                m.Candidate(object_id=1, name="box", best_score=0.3, n_grasps=2, pixel_count=9)
            ],
            visible_ids=[1, 2],
            blocked_by=[],
            seed=0,
            labelled_png=b"\x89PNG\r\n",
            labels_png=b"\x89PNG\r\n16",
        ),
        m.HumanPrompt(
            prompt_id="p1",
            episode_id="e",
            step=0,
            target_id=2,
            target_description="the mug",
            target_visible=False,
            candidates=[
                m.Candidate(object_id=1, name="box", best_score=0.3, n_grasps=2, pixel_count=9)
            ],
            blocked_by=[m.BlockedBy(blocked=3, blocker=1, weight=1.0)],
            visible_ids=[1, 3],
            labelled_png=b"\x89PNG\r\n",
            labels_png=b"\x89PNG\r\n16",
            deadline_unix_s=1.8e9,
        ),
        m.HumanPendingRequest(),
        m.HumanPending(),
        m.HumanAnswer(prompt_id="p1", object_id=1),
        m.HumanAnswerReply(accepted=False, reason="object 3 has no valid grasp: blocked by 1"),
        m.SelectReply(object_id=1, policy="random", rationale="uniform"),
        m.SelectReply(
            object_id=1,
            policy="vlm_grasps",
            rationale="VLM failed; fallback random: uniform",
            vlm=vlm_usage(),
            fallback="random",
        ),
        m.SelectReply(
            object_id=1,
            policy="dg_select",
            rationale="sink 1",
            graph=[m.GraphEdge(kind="hidden_target", source=2, target=1, weight=1.0)],
            path=[2, 1],
        ),
        m.SetPolicyRequest(policy="random"),
        m.SetPolicyReply(policy="random", previous="oracle"),
        m.EpisodeRequest(scene="demo", policy="random", seed=0, max_picks=10, episode_id="e"),
        m.BusRecord(
            episode_id="e",
            seq=0,
            kind="call",
            key="torc/cell0/policy/random/select",
            request_type="torc.SelectRequest",
            request=b"\x82",
            sent_ns=1,
            reply_type="torc.SelectReply",
            reply=b"\x83",
            replied_ns=2,
        ),
        m.StepEvent(episode_id="e", record=step_record(), snapshot_png=b"\x89PNG"),
        m.EpisodeResult(
            episode_id="e",
            scene="demo",
            policy="random",
            success=True,
            reason="target_picked",
            detail="",
            picks=3,
            drops=0,
            steps=[step_record()],
            total_s=30.0,
            disturbances=1,
            initial_state_hash="0123456789abcdef",
        ),
        m.VlmRequest(
            model="",
            system="You choose objects.",
            user="Which object?",
            images=[m.VlmImage(media_type="image/png", data=b"\x89PNG\r\n")],
            response_schema='{"type": "object"}',
            temperature=0.0,
            deadline_s=30.0,
            episode_id="e",
            purpose="vlm_select step 0",
        ),
        m.VlmReply(
            text='{"pick": 3}',
            json='{"pick":3}',
            backend="openai",
            model="qwen2.5-vl",
            cached=False,
            input_tokens=1200,
            output_tokens=20,
            latency_s=1.5,
            provider_latency_s=1.4,
            cost_usd=0.0,
        ),
        m.SegmentRequest(rgb=np.zeros((4, 6, 3), np.uint8), target_description="the red mug"),
        m.SegmentReply(
            labels=np.array([[0, 1, 1], [0, 2, 0]], np.int32),
            scores=[0.9, 0.4],
            target_label=1,
            target_score=0.6,
            model="Grounding DINO + SAM 2 on cuda",
        ),
    ]
