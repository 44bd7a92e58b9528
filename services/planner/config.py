"""Executive settings: timeouts per request and loop limits."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Timeouts:
    """Per-request timeouts [s]; a service that does not answer in time ends the step."""

    observe_s: float = 20.0
    perceive_s: float = 20.0
    grasp_s: float = 60.0
    select_s: float = 60.0
    # HUMAN: a person clicks in the console; policy/human waits up to its --timeout-s
    # (default 300 s, at most `human_select_s - HUMAN_MARGIN_S`) and then answers with a
    # typed timeout error, so the executive waits that long plus a margin for the reply.
    human_select_s: float = 330.0
    pick_s: float = 90.0
    move_s: float = 60.0
    execute_s: float = 180.0
    reset_s: float = 60.0

    def select_timeout_s(self, policy: str) -> float:
        """How long the executive waits for `policy`'s select reply [s]."""
        return self.human_select_s if policy == "human" else self.select_s


HUMAN_MARGIN_S = 30.0  # time a HUMAN timeout error has to reach the executive [s]


@dataclass(frozen=True)
class ExecutiveConfig:
    """Executive settings.

    Attributes:
        ns: the cell's namespace.
        default_policy: policy active at start.
        timeouts: per-request timeouts.
        max_choices_per_step: objects tried per step when motion planning fails for a choice.
        snapshots: attach an annotated camera image to every step event.
        image_policies: policies whose select requests carry the labelled camera image
            (`SelectRequest.labelled_png`); the others get none, which keeps their
            requests small.
        label_policies: policies whose select requests also carry the segmentation label
            image (`SelectRequest.labels_png`), to map an image pixel to an object.
        truth_policies: privileged policies that get the label image when perception's
            ids are its own (not the simulator's), to name its segments by the true
            objects under them: the ORACLE.
    """

    ns: str = "cell0"
    default_policy: str = "random"
    timeouts: Timeouts = field(default_factory=Timeouts)
    max_choices_per_step: int = 3
    snapshots: bool = True
    image_policies: tuple[str, ...] = ("vlm_select", "vlm_grasps", "vlm_fixes_dg", "human")
    label_policies: tuple[str, ...] = ("human",)
    truth_policies: tuple[str, ...] = ("oracle",)
