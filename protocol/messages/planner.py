"""Task planning messages: policy selection, episode control and episode events."""

from __future__ import annotations

from dataclasses import field
from typing import Literal

from protocol.codec import message, struct
from protocol.messages.volume import Boundary

Outcome = Literal["picked", "picked_target", "grasp_missed", "dropped", "failed"]
EndReason = Literal[
    "target_picked",
    "no_graspable_object",
    "pick_budget_spent",
    "step_failed",
    "service_error",  # a service was unavailable or did not answer in time (infrastructure)
    "stopped",
]


@struct
class Candidate:
    """An object the policy may choose.

    Attributes:
        object_id: the object.
        name: its name in the scene (for logs and language prompts).
        best_score: score of its best valid grasp.
        n_grasps: number of valid grasps.
        pixel_count: visible pixels.
    """

    object_id: int
    name: str
    best_score: float
    n_grasps: int
    pixel_count: int


@struct
class BlockedBy:
    """Edge of the grasp-blocked-by graph: `blocked` is blocked by `blocker` with `weight`."""

    blocked: int
    blocker: int
    weight: float


@struct
class VlmUsage:
    """What a policy's vision-language model calls cost in one choice (or one step).

    Attributes:
        calls: gateway requests made (answers received or not).
        cached: answers that came from the gateway's cache.
        input_tokens: prompt tokens over the calls.
        output_tokens: answer tokens over the calls.
        latency_s: gateway wall time summed over the calls [s].
        cost_usd: estimated cost summed over the calls [USD].
        backend: backend of the last answer ("" when none came).
        model: model of the last answer ("" when none came).
    """

    calls: int = 0
    cached: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    latency_s: float = 0.0
    cost_usd: float = 0.0
    backend: str = ""
    model: str = ""

    def plus(self, other: VlmUsage) -> VlmUsage:
        """Both usages summed; backend and model of `other` where it names them."""
        return VlmUsage(
            calls=self.calls + other.calls,
            cached=self.cached + other.cached,
            input_tokens=self.input_tokens + other.input_tokens,
            output_tokens=self.output_tokens + other.output_tokens,
            latency_s=self.latency_s + other.latency_s,
            cost_usd=self.cost_usd + other.cost_usd,
            backend=other.backend or self.backend,
            model=other.model or self.model,
        )


@message("torc.SelectRequest", version=3)
class SelectRequest:
    """Ask a selection policy which object to remove next.

    Attributes:
        episode_id: the episode.
        step: pick index k, from 0.
        target_id: the target object.
        target_description: the target's natural-language description.
        target_visible: whether perception sees the target.
        candidates: objects with at least one valid grasp (never empty).
        visible_ids: every visible object still on the table (objects in the bin left out).
        blocked_by: the grasp-blocked-by relations, for objects with no valid grasp only.
        seed: seed for any randomness in the choice.
        boundaries: perception's mask boundaries between the objects of `visible_ids`.
        occlusion_m3: object id -> volume of its occlusion region [m³], for `visible_ids`.
        labelled_png: the camera image with each object of the segmentation outlined and
            its id drawn, PNG-encoded; only sent to policies that read images (the
            executive's `image_policies`), else empty.
        labels_png: the segmentation label image (object id per pixel, 0 = background) as
            a lossless 16-bit greyscale PNG, for policies that map image pixels to objects
            (the executive's `label_policies`: HUMAN's clicks), else empty. New in v3.
    """

    episode_id: str
    step: int
    target_id: int
    target_description: str
    target_visible: bool
    candidates: list[Candidate]
    visible_ids: list[int]
    blocked_by: list[BlockedBy]
    seed: int
    boundaries: list[Boundary] = field(default_factory=list)
    occlusion_m3: dict[int, float] = field(default_factory=dict)
    labelled_png: bytes = b""
    labels_png: bytes = b""


EdgeKind = Literal["below", "behind", "blocked_by", "hidden_target"]


@struct
class GraphEdge:
    """A dependency-graph edge: `source` cannot be picked before `target` is.

    Attributes:
        kind: the relation it comes from; "hidden_target" edges leave the hidden target's
            node (which carries the target's id) towards an object that may hide it.
        source: the dependent object (v1).
        target: the object to remove first (v2).
        weight: the edge weight as the policy used it.
    """

    kind: EdgeKind
    source: int
    target: int
    weight: float


@message("torc.SelectReply", version=2)
class SelectReply:
    """A policy's choice.

    Attributes:
        object_id: the chosen object; must be one of the request's candidates.
        policy: name of the policy that chose.
        rationale: why (free text, for logs).
        graph: the dependency graph the choice was made on (empty for policies without one).
        path: the path from the target to the chosen object that decided it (may be empty).
        vlm: the vision-language model calls behind the choice (zero for other policies).
        fallback: "" when `policy` chose itself; else the fallback policy that chose after
            the VLM failed (`rationale` says why).
    """

    object_id: int
    policy: str
    rationale: str
    graph: list[GraphEdge] = field(default_factory=list)
    path: list[int] = field(default_factory=list)
    vlm: VlmUsage = field(default_factory=VlmUsage)
    fallback: str = ""


@message("torc.SetPolicyRequest")
class SetPolicyRequest:
    """Switch the executive's active policy; takes effect at the next step."""

    policy: str


@message("torc.SetPolicyReply")
class SetPolicyReply:
    """The executive's active policy after a `SetPolicyRequest`."""

    policy: str
    previous: str


@message("torc.EpisodeRequest", version=2)
class EpisodeRequest:
    """Run one episode.

    Attributes:
        scene: scene for the simulator to reset to ("" = keep the loaded one).
        policy: selection policy name (`random`, ...).
        seed: episode seed (policy choices, grasp sampling).
        max_picks: pick budget.
        episode_id: caller-chosen id, used in events and logs.
        record: publish every bus message of the episode as a `BusRecord` on the record
            topic (`Keys.record`), for a recorder such as `torc episode --record`.
    """

    scene: str
    policy: str
    seed: int
    max_picks: int
    episode_id: str
    record: bool = False


RecordKind = Literal["call", "publication"]


@message("torc.BusRecord")
class BusRecord:
    """One call (request and reply) or one publication of a recorded episode, as on the wire.

    Attributes:
        episode_id: the episode.
        seq: this record's index in the episode, from 0 (a gap means one was lost).
        kind: a call (a request and its reply) or a publication (one message).
        key: the Zenoh key called or published on.
        request_type: type name of the request or published message ("torc.SelectRequest").
        request: its msgpack bytes exactly as sent.
        sent_ns: when it was sent [ns since the Unix epoch, the executive's clock].
        reply_type: type name of the reply ("torc.ErrorReply" for an error reply); "" for a
            publication or a call that got no reply (timeout, nothing serving).
        reply: the reply's msgpack bytes exactly as received (empty when none).
        replied_ns: when the reply came or the call gave up [ns since the Unix epoch];
            `sent_ns` for a publication.
        last: the episode's final record, its `run_episode` call (`EpisodeRequest` and
            `EpisodeResult`); nothing of the episode follows it.
    """

    episode_id: str
    seq: int
    kind: RecordKind
    key: str
    request_type: str
    request: bytes
    sent_ns: int
    reply_type: str
    reply: bytes
    replied_ns: int
    last: bool = False


@struct
class StepRecord:
    """One pick step as the executive saw it.

    Attributes:
        step: pick index k.
        policy: the policy that chose.
        object_id: the chosen object (0 when no choice was made).
        object_name: its name.
        grasp_score: score of the grasp that was planned (0 if none).
        outcome: what happened.
        detail: free text (failure reasons, rationale).
        picks: picks so far including this one.
        drops: non-target objects dropped so far.
        target_visible: whether the target was visible at the start of the step.
        service_s: time spent in each service in this step [s].
        step_s: wall time of the whole step [s].
        disturbed_ids: objects this step's motions moved or turned without picking them
            (`ExecutionResult.disturbed_ids` of the pick and of the way back).
        vlm: the policy's vision-language model calls in this step, summed over its
            choices (zero for policies without a VLM).
        fallback: the fallback policy that chose in this step after the VLM failed ("" if
            none did).
        believed_target_id: the object perception named the target in this step (0: not
            visible); the target itself with the simulator's segmentation.
    """

    step: int
    policy: str
    object_id: int
    object_name: str
    grasp_score: float
    outcome: Outcome
    detail: str
    picks: int
    drops: int
    target_visible: bool
    service_s: dict[str, float]
    step_s: float
    disturbed_ids: list[int]
    vlm: VlmUsage = field(default_factory=VlmUsage)
    fallback: str = ""
    believed_target_id: int = 0


@message("torc.StepEvent", version=2)
class StepEvent:
    """Published on the events topic after every step.

    Attributes:
        episode_id: the episode.
        record: the step.
        snapshot_png: the step's camera image with the segmentation and object ids drawn,
            PNG-encoded (empty when snapshots are off).
    """

    episode_id: str
    record: StepRecord
    snapshot_png: bytes


@message("torc.EpisodeResult", version=2)
class EpisodeResult:
    """How an episode ended.

    Attributes:
        episode_id: the episode.
        scene: scene name.
        policy: policy active at the end.
        success: the target ended picked (in the bin).
        reason: why it ended.
        detail: human-readable reason text.
        picks: picks made.
        drops: non-target objects dropped.
        steps: every step.
        total_s: wall time [s].
        disturbances: disturbed objects summed over the steps (an object disturbed in
            two steps counts twice).
        initial_state_hash: `EpisodeInfo.initial_state_hash` of the reset that began it
            ("" when the reset failed).
    """

    episode_id: str
    scene: str
    policy: str
    success: bool
    reason: EndReason
    detail: str
    picks: int
    drops: int
    steps: list[StepRecord]
    total_s: float
    disturbances: int
    initial_state_hash: str
