"""One JSONL line per benchmark episode ("torc.bench.episode/1"), appended as episodes end.

A line is written whole and flushed before the next episode starts, so a crash loses at most
the episodes in flight; `load_records` skips a torn last line and `finished_keys` tells a
resumed run which (scene, policy, trial) episodes to skip.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError

SCHEMA = "torc.bench.episode/1"
# Services whose time counts as computation (everything but the simulator, which renders and
# plays the motion back: on a real arm that is execution, not thinking).
COMPUTE_SERVICES = ("perception", "grasp", "policy", "motion")

EpisodeKey = tuple[str, str, int]  # (scene, policy, trial)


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
    """

    step: int
    policy: str
    object_id: int
    outcome: str
    service_s: dict[str, float]
    step_s: float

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
        schema: record format.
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
    schema: str = SCHEMA

    @property
    def key(self) -> EpisodeKey:
        return (self.scene, self.policy, self.trial)

    @property
    def compute_s(self) -> float:
        """Computation time of the whole episode [s] (see `COMPUTE_SERVICES`)."""
        return sum(s.compute_s for s in self.steps)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, raw: Any) -> EpisodeRecord:
        """Validate one parsed line; raises ConfigError naming the bad field."""
        if not isinstance(raw, dict) or raw.get("schema") != SCHEMA:
            raise ConfigError(f"not a {SCHEMA} record", got=str(raw)[:80])
        try:
            steps = tuple(
                StepTimes(
                    step=int(s["step"]),
                    policy=str(s["policy"]),
                    object_id=int(s["object_id"]),
                    outcome=str(s["outcome"]),
                    service_s={str(k): float(v) for k, v in s["service_s"].items()},
                    step_s=float(s["step_s"]),
                )
                for s in raw["steps"]
            )
            oracle = raw["oracle_picks"]
            return cls(
                scene=str(raw["scene"]),
                policy=str(raw["policy"]),
                trial=int(raw["trial"]),
                seed=int(raw["seed"]),
                success=bool(raw["success"]),
                reason=str(raw["reason"]),
                detail=str(raw["detail"]),
                picks=int(raw["picks"]),
                drops=int(raw["drops"]),
                oracle_picks=None if oracle is None else int(oracle),
                episode_s=float(raw["episode_s"]),
                steps=steps,
                versions={str(k): str(v) for k, v in raw.get("versions", {}).items()},
                cell=str(raw.get("cell", "")),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ConfigError(f"bad {SCHEMA} record: {exc!r}", got=str(raw)[:80]) from exc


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
