"""One JSONL line per benchmark episode ("torc.bench.episode/2"), appended as episodes end.

A line is written whole and flushed before the next episode starts, so a crash loses at most
the episodes in flight; `load_records` skips a torn last line and `finished_keys` tells a
resumed run which (scene, policy, trial) episodes to skip. Lines of the older
"torc.bench.episode/1" still load: they lack the disturbance counts and the initial-state
hash, which take their defaults, and the record keeps its /1 schema so that statistics can
tell "no disturbance" from "not measured". A step's VLM accounting (`vlm_calls` ...,
`fallback`) is optional in either schema: steps of policies without a VLM, and lines
written before VLM policies existed, take zeros (they made no VLM call). So are a step's
`object_name` and `believed_target_id` (lines written before them take "" and 0).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol import messages as m
from protocol.errors import ConfigError

HEX_DIGITS = frozenset("0123456789abcdef")
SCHEMA = "torc.bench.episode/2"
SCHEMA_V1 = "torc.bench.episode/1"  # before disturbances and initial_state were recorded
SCHEMAS = (SCHEMA_V1, SCHEMA)
# Services whose time counts as computation (everything but the simulator, which renders and
# plays the motion back: on a real arm that is execution, not thinking).
COMPUTE_SERVICES = ("perception", "grasp", "policy", "motion")

EpisodeKey = tuple[str, str, int]  # (scene, policy, trial)
REQUIRED: Any = object()  # `_read` default: the field must be present


@dataclass(frozen=True)
class StepTimes:
    """Per-step record kept in the JSONL.

    Attributes:
        step: pick index k.
        policy: who chose ("target" when the executive picked the target itself).
        object_id: the chosen object (0 = none).
        outcome: picked / picked_target / grasp_missed / dropped / failed.
        service_s: wall time per service in this step [s] (sim, perception, grasp, policy,
            motion; a service not called in the step is absent).
        step_s: wall time of the whole step [s].
        disturbed_ids: objects other than the picked one that moved more than the
            simulator's disturbance threshold in this step, each once.
        vlm_calls: VLM gateway requests the policy made in this step.
        vlm_input_tokens: their prompt tokens.
        vlm_output_tokens: their answer tokens.
        vlm_latency_s: their gateway wall time summed [s].
        vlm_cost_usd: their estimated cost [USD].
        fallback: the fallback policy that chose after the VLM failed ("" if none).
        object_name: the simulator's name of the object the step moved ("" if none): with
            perception's own ids (`--segmentation classical`) it tells which object a
            segment id was.
        believed_target_id: the segment perception named the target in this step (0: not
            visible); the target's own id with the simulator's segmentation.
    """

    step: int
    policy: str
    object_id: int
    outcome: str
    service_s: dict[str, float]
    step_s: float
    disturbed_ids: tuple[int, ...] = ()
    vlm_calls: int = 0
    vlm_input_tokens: int = 0
    vlm_output_tokens: int = 0
    vlm_latency_s: float = 0.0
    vlm_cost_usd: float = 0.0
    fallback: str = ""
    object_name: str = ""
    believed_target_id: int = 0

    @classmethod
    def of(cls, record: m.StepRecord) -> StepTimes:
        """The kept part of an executive's step record, VLM accounting included."""
        return cls(
            step=record.step,
            policy=record.policy,
            object_id=record.object_id,
            outcome=record.outcome,
            service_s=dict(record.service_s),
            step_s=record.step_s,
            disturbed_ids=tuple(int(i) for i in record.disturbed_ids),
            vlm_calls=record.vlm.calls,
            vlm_input_tokens=record.vlm.input_tokens,
            vlm_output_tokens=record.vlm.output_tokens,
            vlm_latency_s=record.vlm.latency_s,
            vlm_cost_usd=record.vlm.cost_usd,
            fallback=record.fallback,
            object_name=record.object_name,
            believed_target_id=record.believed_target_id,
        )

    @property
    def compute_s(self) -> float:
        """Time spent thinking in this step: `COMPUTE_SERVICES` summed [s]."""
        return sum(self.service_s.get(s, 0.0) for s in COMPUTE_SERVICES)


@dataclass(frozen=True)
class EpisodeRecord:
    """One benchmark episode.

    Attributes:
        scene: scene name.
        policy: selection policy.
        trial: trial index on this scene, from 0.
        seed: the episode seed (derived from the run seed, scene and trial).
        success: the target ended in the bin.
        reason: EndReason of the episode (target_picked, no_graspable_object, ...).
        detail: human-readable end reason.
        picks: picks made, the target's included.
        drops: non-target objects that fell off the table.
        oracle_picks: the scene's reference pick count from the ORACLE (None if unknown).
        episode_s: wall time of the episode [s].
        steps: per-step times.
        versions: torc, scene generator and library versions that produced the record.
        cell: namespace of the cell that ran it.
        disturbances: (step, object) events in which an object other than the picked one
            moved more than the simulator's disturbance threshold [count].
        initial_state: hex hash of the simulator state the episode started from (the scene
            perturbed by the trial's seed: same seed, same hash); "" if not recorded.
        schema: record format; SCHEMA_V1 for a loaded line that predates the two fields
            above, which then hold their defaults and mean "not measured".
    """

    scene: str
    policy: str
    trial: int
    seed: int
    success: bool
    reason: str
    detail: str
    picks: int
    drops: int
    oracle_picks: int | None
    episode_s: float
    steps: tuple[StepTimes, ...]
    versions: dict[str, str] = field(default_factory=dict)
    cell: str = ""
    disturbances: int = 0
    initial_state: str = ""
    schema: str = SCHEMA

    @property
    def key(self) -> EpisodeKey:
        return (self.scene, self.policy, self.trial)

    @property
    def compute_s(self) -> float:
        """Computation time of the whole episode [s] (see `COMPUTE_SERVICES`)."""
        return sum(s.compute_s for s in self.steps)

    @property
    def measured_disturbances(self) -> bool:
        """True when `disturbances` was measured (the record is not a /1 line)."""
        return self.schema != SCHEMA_V1

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, raw: Any) -> EpisodeRecord:
        """Validate one parsed line of either schema; raises ConfigError naming the bad field.

        A /1 line takes the defaults for `disturbances`, `initial_state` and
        `disturbed_ids`; a /2 line must carry them.
        """
        if not isinstance(raw, dict) or raw.get("schema") not in SCHEMAS:
            raise ConfigError(
                f"not a benchmark episode record (readable schemas: {', '.join(SCHEMAS)})",
                got=str(raw)[:80],
            )
        schema = raw["schema"]
        # The fields added in /2 are required in a /2 line and take their defaults in a /1 one.
        added = {"disturbances": 0, "initial_state": "", "disturbed_ids": ()}
        if schema == SCHEMA:
            added = dict.fromkeys(added, REQUIRED)
        return cls(
            scene=_read(raw, "scene", _text),
            policy=_read(raw, "policy", _text),
            trial=_read(raw, "trial", _count),
            seed=_read(raw, "seed", _count),
            success=_read(raw, "success", _flag),
            reason=_read(raw, "reason", _text),
            detail=_read(raw, "detail", _text),
            picks=_read(raw, "picks", _count),
            drops=_read(raw, "drops", _count),
            oracle_picks=_read(raw, "oracle_picks", lambda v: None if v is None else _count(v)),
            episode_s=_read(raw, "episode_s", _seconds),
            steps=_read(
                raw,
                "steps",
                lambda v: tuple(
                    _step(s, f"steps[{n}].", added["disturbed_ids"]) for n, s in enumerate(v)
                ),
            ),
            versions=_read(raw, "versions", lambda v: {str(k): str(x) for k, x in v.items()}, {}),
            cell=_read(raw, "cell", str, ""),
            disturbances=_read(raw, "disturbances", _count, added["disturbances"]),
            initial_state=_read(raw, "initial_state", _hex, added["initial_state"]),
            schema=schema,
        )


def append_record(path: Path, record: EpisodeRecord) -> None:
    """Append one record as a line and flush it to disk."""
    with path.open("a") as f:
        f.write(record.to_json() + "\n")
        f.flush()


def load_records(path: Path) -> list[EpisodeRecord]:
    """Every record in `path` (none if it does not exist).

    A last line without its newline (a run killed mid-write) is ignored; any other bad
    line raises ConfigError with its line number.
    """
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.split("\n")
    complete = lines[:-1]  # the part after the last newline is empty or torn
    out = []
    for n, line in enumerate(complete, start=1):
        if not line.strip():
            continue
        try:
            out.append(EpisodeRecord.from_dict(json.loads(line)))
        except (json.JSONDecodeError, ConfigError) as exc:
            raise ConfigError(f"{path}:{n}: {exc}", path=str(path), line=n) from exc
    return out


def finished_keys(records: list[EpisodeRecord]) -> set[EpisodeKey]:
    """(scene, policy, trial) of every recorded episode."""
    return {r.key for r in records}


def drop_torn_tail(path: Path) -> bool:
    """Cut a last line that lacks its newline (a crash mid-write); True if one was cut.

    Call before appending to a file a crashed run left, so the next record starts a line.
    """
    if not path.exists():
        return False
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return False
    with path.open("r+b") as f:
        f.truncate(data.rfind(b"\n") + 1)
    return True


def _read(
    raw: dict, name: str, convert: Callable[[Any], Any], default: Any = REQUIRED, where: str = ""
) -> Any:
    """`convert(raw[name])`, or `default` when the field is absent and not REQUIRED.

    Raises:
        ConfigError: the field is missing and required, or does not convert; the message
            and the `field` evidence name it as ``where + name`` (``steps[2].step_s``).
    """
    path = where + name
    if name not in raw:
        if default is REQUIRED:
            raise ConfigError(f"episode record lacks field {path!r}", field=path)
        return default
    try:
        return convert(raw[name])
    except ConfigError:
        raise  # a step's field, already named
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(
            f"episode record field {path!r}: {exc}", field=path, got=str(raw[name])[:80]
        ) from exc


def _step(raw: Any, where: str, disturbed_default: Any) -> StepTimes:
    """One entry of `steps`; `where` ("steps[n].") prefixes the field names in errors."""
    if not isinstance(raw, dict):
        raise ConfigError(f"episode record field {where[:-1]!r} is not an object", field=where[:-1])
    return StepTimes(
        step=_read(raw, "step", _count, where=where),
        policy=_read(raw, "policy", _text, where=where),
        object_id=_read(raw, "object_id", _count, where=where),
        outcome=_read(raw, "outcome", _text, where=where),
        service_s=_read(
            raw, "service_s", lambda v: {_text(k): _seconds(x) for k, x in v.items()}, where=where
        ),
        step_s=_read(raw, "step_s", _seconds, where=where),
        disturbed_ids=_read(raw, "disturbed_ids", _object_ids, disturbed_default, where=where),
        vlm_calls=_read(raw, "vlm_calls", _count, 0, where=where),
        vlm_input_tokens=_read(raw, "vlm_input_tokens", _count, 0, where=where),
        vlm_output_tokens=_read(raw, "vlm_output_tokens", _count, 0, where=where),
        vlm_latency_s=_read(raw, "vlm_latency_s", _seconds, 0.0, where=where),
        vlm_cost_usd=_read(raw, "vlm_cost_usd", _seconds, 0.0, where=where),
        fallback=_read(raw, "fallback", str, "", where=where),
        object_name=_read(raw, "object_name", str, "", where=where),
        believed_target_id=_read(raw, "believed_target_id", _count, 0, where=where),
    )


def _flag(value: Any) -> bool:
    """A JSON boolean (not a string or a number)."""
    if not isinstance(value, bool):
        raise TypeError(f"need true or false, got {value!r}")
    return value


def _text(value: Any) -> str:
    """A JSON string."""
    if not isinstance(value, str):
        raise TypeError(f"need a string, got {value!r}")
    return value


def _count(value: Any) -> int:
    """A non-negative integer, not a bool or a float."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"need a non-negative integer, got {value!r}")
    return value


def _seconds(value: Any) -> float:
    """A finite non-negative number (a time or a cost)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"need a number, got {value!r}")
    if not 0.0 <= float(value) < float("inf"):
        raise ValueError(f"need a finite number >= 0, got {value!r}")
    return float(value)


def _hex(value: Any) -> str:
    """A 16-digit lowercase hex digest, or "" for "not recorded"."""
    if value == "":
        return value
    if not isinstance(value, str) or len(value) != 16 or not set(value) <= HEX_DIGITS:
        raise ValueError(f"need 16 lowercase hex digits or '', got {value!r}")
    return value


def _object_ids(value: Any) -> tuple[int, ...]:
    """Distinct positive object ids (0 means "no object" and is never disturbed)."""
    if not isinstance(value, list | tuple):
        raise TypeError(f"need a list of object ids, got {value!r}")
    ids = tuple(_count(v) for v in value)
    if 0 in ids or len(set(ids)) != len(ids):
        raise ValueError(f"need distinct positive object ids, got {list(ids)}")
    return ids
