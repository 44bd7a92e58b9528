"""Per-policy accounting of the VLM policies' model calls, for the report and the CLI tables.

Only policies whose steps made at least one VLM call get a row; per-step means are over the
steps the policy itself chose (steps where the executive picked the target are left out).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from services.bench.records import EpisodeRecord
from services.bench.stats import by_policy, label

VLM_COLUMNS = (
    "policy",
    "VLM calls/step",
    "input tokens/step",
    "output tokens/step",
    "VLM latency s/step",
    "cost USD/episode",
    "fallback steps",
)
VLM_NOTE = (
    "Means per step the policy chose (the target's own pick is not counted). A VLM call is one "
    "gateway request, re-asks and retries included; latency is the gateway's wall time; cost "
    "is the gateway's estimate (0 for cached answers). A fallback step is one in which the "
    "named fallback policy chose because the VLM gave no usable answer."
)


@dataclass(frozen=True)
class VlmSummary:
    """The VLM calls of one policy's episodes.

    Attributes:
        policy: policy name.
        steps: steps the policy chose.
        calls_per_step: mean VLM calls per such step.
        input_tokens_per_step: mean prompt tokens per step.
        output_tokens_per_step: mean answer tokens per step.
        latency_per_step_s: mean gateway wall time per step [s].
        cost_per_episode_usd: mean estimated cost per episode [USD].
        fallback_steps: steps chosen by the fallback policy.
    """

    policy: str
    steps: int
    calls_per_step: float
    input_tokens_per_step: float
    output_tokens_per_step: float
    latency_per_step_s: float
    cost_per_episode_usd: float
    fallback_steps: int


def vlm_summaries(records: Sequence[EpisodeRecord]) -> list[VlmSummary]:
    """One summary per policy that made VLM calls, in `by_policy` order."""
    out = []
    for policy, episodes in by_policy(records).items():
        steps = [s for r in episodes for s in r.steps if s.policy != "target"]
        if not any(s.vlm_calls for s in steps):
            continue
        out.append(
            VlmSummary(
                policy=policy,
                steps=len(steps),
                calls_per_step=float(np.mean([s.vlm_calls for s in steps])),
                input_tokens_per_step=float(np.mean([s.vlm_input_tokens for s in steps])),
                output_tokens_per_step=float(np.mean([s.vlm_output_tokens for s in steps])),
                latency_per_step_s=float(np.mean([s.vlm_latency_s for s in steps])),
                cost_per_episode_usd=float(
                    np.mean([sum(s.vlm_cost_usd for s in r.steps) for r in episodes])
                ),
                fallback_steps=sum(bool(s.fallback) for s in steps),
            )
        )
    return out


def vlm_rows(summaries: Sequence[VlmSummary]) -> list[list[str]]:
    """The cells of the VLM table, in `VLM_COLUMNS` order."""
    return [
        [
            label(s.policy),
            f"{s.calls_per_step:.2f}",
            f"{s.input_tokens_per_step:.0f}",
            f"{s.output_tokens_per_step:.0f}",
            f"{s.latency_per_step_s:.2f}",
            f"{s.cost_per_episode_usd:.4f}",
            f"{s.fallback_steps}/{s.steps}",
        ]
        for s in summaries
    ]
