"""HUMAN: a person at the console chooses each object (the paper's human-expert baseline).

On `select` the policy publishes a `HumanPrompt` on ``torc/<ns>/policy/human/prompt`` and
waits until a `HumanAnswer` names one of the candidates, or its timeout ends the step with
a `RequestTimeout`. An answer that names no candidate is refused with the reason (no valid
grasp and what blocks it, not on the table) and the prompt stays open. `pending` returns the
open prompt, so a console that connects late still sees the question.

Run as ``python -m services.planner.policies.human [--timeout-s 300]``.
"""

from __future__ import annotations

import argparse
import secrets
import sys
import threading
import time
from typing import Any

from protocol import keys as K
from protocol import messages as m
from protocol.errors import ConfigError, NotFound, RequestTimeout
from services.common.runtime import service_main
from services.common.service import Endpoint
from services.planner.config import HUMAN_MARGIN_S, Timeouts
from services.planner.policies.base import PolicyService

DEFAULT_TIMEOUT_S = 300.0  # how long a person may think about one choice [s]
MAX_TIMEOUT_S = Timeouts().human_select_s - HUMAN_MARGIN_S  # the executive waits no longer


def refusal(prompt: m.HumanPrompt, object_id: int) -> str:
    """Why `object_id` is not an answer to `prompt` ("" when it is a candidate)."""
    if any(c.object_id == object_id for c in prompt.candidates):
        return ""
    if object_id == 0:
        return "that is the background, not an object"
    if object_id not in prompt.visible_ids:
        return f"object {object_id} is not on the table"
    edges = sorted(
        (b for b in prompt.blocked_by if b.blocked == object_id), key=lambda b: -b.weight
    )
    blockers = [b.blocker for b in edges if b.blocker != object_id]
    what = "the target" if object_id == prompt.target_id else f"object {object_id}"
    if blockers:
        names = ", ".join(f"object {b}" for b in dict.fromkeys(blockers))
        return f"{what} has no valid grasp: blocked by {names}"
    return f"{what} has no valid grasp"


class HumanPolicy(PolicyService):
    """Asks a person through the console; one open prompt at a time.

    Args:
        timeout_s: how long to wait for an answer [s]; at most `MAX_TIMEOUT_S`.
        ns: the cell's namespace (the prompt's key).
        instance: instance id.
    """

    policy = K.HUMAN
    workers = 2  # `select` blocks one worker; `answer`, `pending` and health use the other

    def __init__(
        self, timeout_s: float = DEFAULT_TIMEOUT_S, ns: str = "cell0", instance: str = "0"
    ) -> None:
        if not 0 < timeout_s <= MAX_TIMEOUT_S:
            raise ConfigError(
                f"--timeout-s must lie in (0, {MAX_TIMEOUT_S:g}] s: the executive waits "
                f"{Timeouts().human_select_s:g} s for a human's choice "
                "(services/planner/config.py Timeouts.human_select_s)",
                timeout_s=timeout_s,
            )
        super().__init__(instance)
        self.timeout_s = timeout_s
        self._client: Any = None
        self.keys = K.Keys(ns)
        self._cond = threading.Condition()
        self._prompt: m.HumanPrompt | None = None
        self._choice = 0

    def on_connect(self, client: Any) -> None:
        self._client = client

    def endpoints(self) -> list[Endpoint]:
        return [
            *super().endpoints(),
            Endpoint(K.HUMAN_PENDING, m.HumanPendingRequest, self.pending),
            Endpoint(K.HUMAN_ANSWER, m.HumanAnswer, self.answer),
        ]

    def health_detail(self) -> dict[str, str]:
        with self._cond:
            pending = self._prompt.prompt_id if self._prompt is not None else ""
        return {**super().health_detail(), "pending": pending, "timeout_s": f"{self.timeout_s:g}"}

    def prompt_for(self, request: m.SelectRequest) -> m.HumanPrompt:
        """The question a person answers for `request`."""
        return m.HumanPrompt(
            prompt_id=secrets.token_hex(6),
            episode_id=request.episode_id,
            step=request.step,
            target_id=request.target_id,
            target_description=request.target_description,
            target_visible=request.target_visible,
            candidates=request.candidates,
            blocked_by=request.blocked_by,
            visible_ids=request.visible_ids,
            labelled_png=request.labelled_png,
            labels_png=request.labels_png,
            deadline_unix_s=time.time() + self.timeout_s,
        )

    def choose(self, request: m.SelectRequest) -> tuple[int, str]:
        """Publish the prompt and wait for an accepted answer.

        Raises:
            RequestTimeout: nobody answered within `timeout_s`, or a newer prompt replaced
                this one (the executive gave up on it and asked again).
        """
        prompt = self.prompt_for(request)
        with self._cond:
            self._prompt, self._choice = prompt, 0
            self._cond.notify_all()  # an older waiter sees it was replaced
        if self._client is not None:
            self._client.publish(self.keys.human_prompt(), prompt)
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            while self._prompt is prompt and self._choice == 0:
                left = deadline - time.monotonic()
                if left <= 0:
                    self._prompt = None
                    raise RequestTimeout(
                        f"nobody chose an object at the console within {self.timeout_s:g} s "
                        f"(step {request.step}); the HUMAN policy's --timeout-s sets the wait",
                        prompt_id=prompt.prompt_id,
                        timeout_s=self.timeout_s,
                    )
                self._cond.wait(left)
            if self._prompt is not prompt:
                raise RequestTimeout(
                    "a newer question replaced this one before anybody answered",
                    prompt_id=prompt.prompt_id,
                )
            choice, self._prompt = self._choice, None
        return choice, "chosen by a person at the console"

    def pending(self, _request: m.HumanPendingRequest) -> m.HumanPending:
        """The open prompt, if any."""
        with self._cond:
            return m.HumanPending(prompt=self._prompt)

    def answer(self, request: m.HumanAnswer) -> m.HumanAnswerReply:
        """Take a person's choice for the open prompt, or say why it is refused.

        Raises:
            NotFound: `request.prompt_id` names no open prompt (answered, timed out, unknown).
        """
        with self._cond:
            prompt = self._prompt
            if prompt is None or prompt.prompt_id != request.prompt_id or self._choice:
                open_id = prompt.prompt_id if prompt is not None and not self._choice else "none"
                raise NotFound(
                    f"no open prompt {request.prompt_id!r} (answered, timed out or unknown); "
                    f"open prompt: {open_id}",
                    prompt_id=request.prompt_id,
                )
            why = refusal(prompt, request.object_id)
            if why:
                return m.HumanAnswerReply(accepted=False, reason=why)
            self._choice = request.object_id
            self._cond.notify_all()
        return m.HumanAnswerReply(accepted=True, reason="")


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timeout-s",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        help=f"how long to wait for a person's choice [s] (default {DEFAULT_TIMEOUT_S:g}, "
        f"at most {MAX_TIMEOUT_S:g})",
    )


def build(args: argparse.Namespace) -> HumanPolicy:
    return HumanPolicy(args.timeout_s, args.ns, args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc HUMAN policy: a person chooses at the console", build, add_args))
