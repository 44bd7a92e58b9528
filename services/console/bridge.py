"""The console's side of the bus: what it has seen (steps, the open HUMAN prompt, results)
and the actions a page may ask for (switch policy, start an episode, answer a prompt).

Everything here is synchronous and thread-safe; the web server calls the blocking parts
from its executor, and the bus's subscriber threads feed `Bridge.on_event`/`on_prompt`.
Each change is handed to the listeners as a JSON-ready dict (see `services.console.web`).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import InvalidRequest, NotFound, TorcError
from services.console.pictures import PictureStore
from services.launch.status import service_status
from services.planner.labels_png import decode_labels
from services.planner.policies.human import refusal

# Step pictures kept in files (`PictureStore`), the oldest going first: about 400 steps of
# ~160 kB pictures; a step whose picture was dropped answers "not found".
MAX_IMAGE_BYTES = 64 * 2**20
MAX_STEPS = 500  # step rows kept for the history table
CALL_TIMEOUT_S = 5.0  # set_policy, pending and answer replies [s]
EPISODE_TIMEOUT_S = 3600.0  # an episode started from the page, HUMAN steps included [s]

Listener = Callable[[dict[str, Any]], None]


def _plain(obj: Any) -> Any:
    """A message as JSON-ready dicts and lists."""
    return dataclasses.asdict(obj)


class Bridge:
    """The console's view of one cell and its actions on it.

    Args:
        bus: an open bus on the cell's router.
        ns: the cell's namespace.
        scene_dir: folder of the scene files the page offers (their stems are scene names).
    """

    def __init__(self, bus: Bus, ns: str, scene_dir: Path) -> None:
        self.bus = bus
        self.keys = K.Keys(ns)
        self.ns = ns
        self.scene_dir = scene_dir
        self._lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._steps: list[dict[str, Any]] = []
        self._images = PictureStore(MAX_IMAGE_BYTES)
        self._prompt: m.HumanPrompt | None = None
        self._labels: np.ndarray | None = None
        self._result: dict[str, Any] | None = None
        self._running = ""  # episode id started from this console, "" when none runs

    # ------------------------------------------------------------ the bus feeds these

    def start(self) -> None:
        """Subscribe to the step events and HUMAN prompts; fetch a prompt already open."""
        self.bus.subscribe(self.keys.events(), m.StepEvent, self.on_event)
        self.bus.subscribe(self.keys.human_prompt(), m.HumanPrompt, self.on_prompt)
        self.refresh_prompt()

    def add_listener(self, listener: Listener) -> None:
        with self._lock:
            self._listeners.append(listener)

    def _notify(self, msg: dict[str, Any]) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for listener in listeners:
            listener(msg)

    def on_event(self, event: m.StepEvent) -> None:
        """A step finished: keep its row and picture, close its prompt, tell the pages."""
        key = (event.episode_id, event.record.step)
        row = {
            "episode_id": event.episode_id,
            "record": _plain(event.record),
            "image": f"/img/{event.episode_id}/{event.record.step}.png"
            if event.snapshot_png
            else "",
            "received_unix_s": time.time(),
        }
        closed = False
        if event.snapshot_png:
            self._images.put(key, event.snapshot_png)
        with self._lock:
            self._steps.append(row)
            del self._steps[:-MAX_STEPS]
            p = self._prompt
            if p is not None and (p.episode_id, p.step) == key:
                self._prompt, self._labels, closed = None, None, True
        if closed:
            self._notify({"type": "prompt_closed"})
        self._notify({"type": "step", **row})

    def on_prompt(self, prompt: m.HumanPrompt) -> None:
        """The HUMAN policy asks: keep the prompt (decoded labels too), tell the pages."""
        labels = decode_labels(prompt.labels_png) if prompt.labels_png else None
        with self._lock:
            self._prompt, self._labels = prompt, labels
        self._notify({"type": "prompt", "prompt": self.prompt_json(prompt)})

    def refresh_prompt(self) -> None:
        """Ask the HUMAN policy for an open prompt (none when it does not run)."""
        try:
            pending = self.bus.call(
                self.keys.human_pending(), m.HumanPendingRequest(), m.HumanPending, CALL_TIMEOUT_S
            )
        except TorcError:
            return  # no HUMAN policy in this cell
        if pending.prompt is not None:
            self.on_prompt(pending.prompt)

    # ------------------------------------------------------------ what the page reads

    def prompt_json(self, prompt: m.HumanPrompt) -> dict[str, Any]:
        """A prompt for the page: no image bytes; each visible object with why it is (not)
        clickable."""
        ids = sorted({*prompt.visible_ids, *(c.object_id for c in prompt.candidates)})
        return {
            "prompt_id": prompt.prompt_id,
            "episode_id": prompt.episode_id,
            "step": prompt.step,
            "target_id": prompt.target_id,
            "target_description": prompt.target_description,
            "target_visible": prompt.target_visible,
            "candidates": [_plain(c) for c in prompt.candidates],
            "objects": {str(i): refusal(prompt, i) for i in ids},
            "image": f"/img/prompt/{prompt.prompt_id}.png",
            "labels": f"/api/prompt/{prompt.prompt_id}/labels",
            "deadline_unix_s": prompt.deadline_unix_s,
        }

    def state(self) -> dict[str, Any]:
        """Everything a page needs when it (re)connects."""
        with self._lock:
            prompt, steps = self._prompt, list(self._steps)
            result, running = self._result, self._running
        return {
            "ns": self.ns,
            "steps": steps,
            "prompt": self.prompt_json(prompt) if prompt is not None else None,
            "result": result,
            "running": running,
            "scenes": self.scenes(),
        }

    def scenes(self) -> list[str]:
        """Scene names the simulator can reset to (stems of ``scene_dir/*.json``)."""
        return sorted(p.stem for p in self.scene_dir.glob("*.json"))

    def image(self, episode_id: str, step: int) -> bytes | None:
        return self._images.get((episode_id, step))

    def close(self) -> None:
        """Remove the kept step pictures."""
        self._images.close()

    def prompt_image(self, prompt_id: str) -> bytes | None:
        with self._lock:
            p = self._prompt
        return p.labelled_png if p is not None and p.prompt_id == prompt_id else None

    def prompt_labels(self, prompt_id: str) -> np.ndarray | None:
        with self._lock:
            p, labels = self._prompt, self._labels
        return labels if p is not None and p.prompt_id == prompt_id else None

    def services(self) -> dict[str, Any]:
        """The cell's live services with their health, and the planner's active policy."""
        rows = service_status(self.bus, self.ns)
        policy = next((r.detail.get("policy", "") for r in rows if r.service == K.PLANNER), "")
        policies = sorted({r.service.removeprefix("policy/") for r in rows if "/" in r.service})
        return {
            "services": [dataclasses.asdict(r) for r in rows],
            "policy": policy,
            "policies": policies,
        }

    # ------------------------------------------------------------ actions

    def set_policy(self, policy: str) -> dict[str, Any]:
        """Ask the planner to switch its policy; the refusal text when it says no."""
        try:
            reply = self.bus.call(
                self.keys.endpoint(K.PLANNER, K.PLANNER_SET_POLICY),
                m.SetPolicyRequest(policy=policy),
                m.SetPolicyReply,
                CALL_TIMEOUT_S,
            )
        except TorcError as exc:
            return {"ok": False, "error": exc.message}
        return {"ok": True, "policy": reply.policy, "previous": reply.previous}

    def start_episode(self, request: m.EpisodeRequest) -> dict[str, Any]:
        """Run `request` on the planner in the background; the result reaches the listeners.

        Refused while an episode started from this console still runs.
        """
        with self._lock:
            if self._running:
                return {"ok": False, "error": f"episode {self._running} is still running"}
            self._running = request.episode_id
        threading.Thread(target=self._run, args=(request,), daemon=True).start()
        self._notify({"type": "episode_started", "episode_id": request.episode_id})
        return {"ok": True, "episode_id": request.episode_id}

    def _run(self, request: m.EpisodeRequest) -> None:
        key = self.keys.endpoint(K.PLANNER, K.PLANNER_RUN)
        try:
            result = self.bus.call(key, request, m.EpisodeResult, EPISODE_TIMEOUT_S)
            out = {"ok": True, **_plain(result)}
        except TorcError as exc:
            out = {"ok": False, "episode_id": request.episode_id, "error": exc.message}
        with self._lock:
            self._result, self._running = out, ""
            p = self._prompt
            if p is not None and p.episode_id == request.episode_id:
                self._prompt, self._labels = None, None  # the episode ended without an answer
        self._notify({"type": "result", "result": out})

    def object_at(self, prompt_id: str, x: int, y: int) -> int:
        """The object id at pixel (x, y) of the open prompt's image (0 = background).

        Raises:
            NotFound: no open prompt has that id.
            InvalidRequest: the pixel lies outside the image.
        """
        labels = self.prompt_labels(prompt_id)
        if labels is None:
            raise NotFound(f"no open prompt {prompt_id!r}", prompt_id=prompt_id)
        h, w = labels.shape
        if not (0 <= x < w and 0 <= y < h):
            raise InvalidRequest(f"pixel ({x}, {y}) lies outside the {w}x{h} image")
        return int(labels[y, x])

    def click(self, prompt_id: str, x: int, y: int) -> dict[str, Any]:
        """Answer the open prompt with the object at pixel (x, y)."""
        try:
            object_id = self.object_at(prompt_id, x, y)
            reply = self.bus.call(
                self.keys.human_answer(),
                m.HumanAnswer(prompt_id=prompt_id, object_id=object_id),
                m.HumanAnswerReply,
                CALL_TIMEOUT_S,
            )
        except TorcError as exc:
            return {"accepted": False, "reason": exc.message, "object_id": None}
        if reply.accepted:
            with self._lock:
                if self._prompt is not None and self._prompt.prompt_id == prompt_id:
                    self._prompt, self._labels = None, None
            self._notify({"type": "prompt_closed"})
        return {"accepted": reply.accepted, "reason": reply.reason, "object_id": object_id}
