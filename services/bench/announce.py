"""What a benchmark cell on another host announces, and whether a run may use it.

`torc cell` (services/bench/cell_cmd.py) starts cells that join a router and announce
themselves: a liveliness token ``torc/<ns>/alive/cell/<host>`` and a health endpoint
``torc/<ns>/cell/health`` whose detail is a `CellInfo`. `torc bench --connect` finds them
(`services.bench.cells.CellPool`) and runs episodes on those whose settings, code and scene
files are the run's own (`CellInfo.mismatch`): a cell with another perturbation, other code
or another version of a scene would pool episodes that are not comparable.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from protocol.errors import DecodeError
from services.bench.fingerprint import file_hash


@dataclass(frozen=True)
class CellInfo:
    """One cell's announcement.

    Attributes:
        host: the host's name (for logs and records).
        code: `services.bench.fingerprint.code_fingerprint` of the code it runs.
        sim_flags: the simulator flags of its manifest (perturbation, depth noise).
        scenes: scene name -> `file_hash` of every scene file in its scene folder.
        policies: the selection policies it serves.
        services: the service names of its manifest (its readiness: all of them alive).
        perception_flags: its perception's flags (the segmentation backend).
        cpu: the host's `services.bench.machine.cpu_description` ("" from a cell that
            predates it); its episodes' records name it ("unknown" for "").
    """

    host: str
    code: str
    sim_flags: tuple[str, ...]
    scenes: dict[str, str]
    policies: tuple[str, ...]
    services: tuple[str, ...]
    perception_flags: tuple[str, ...] = ()
    cpu: str = ""

    def to_detail(self) -> dict[str, str]:
        """The health reply's detail (strings only, as `HealthReply.detail` is)."""
        return {
            "host": self.host,
            "code": self.code,
            "sim_flags": json.dumps(list(self.sim_flags)),
            "scenes": json.dumps(self.scenes, sort_keys=True),
            "policies": ",".join(self.policies),
            "services": ",".join(self.services),
            "perception_flags": json.dumps(list(self.perception_flags)),
            "cpu": self.cpu,
        }

    @classmethod
    def from_detail(cls, detail: dict[str, str]) -> CellInfo:
        """Parse a health reply's detail.

        Raises:
            DecodeError: a key is missing or does not parse (not a `torc cell`).
        """
        try:
            flags = json.loads(detail["sim_flags"])
            seen = json.loads(detail.get("perception_flags", "[]"))
            if not (isinstance(seen, list) and all(isinstance(f, str) for f in seen)):
                raise ValueError("perception_flags is not a list of strings")
            scenes = json.loads(detail["scenes"])
            if not (isinstance(flags, list) and all(isinstance(f, str) for f in flags)):
                raise ValueError("sim_flags is not a list of strings")
            if not (isinstance(scenes, dict) and all(isinstance(h, str) for h in scenes.values())):
                raise ValueError("scenes is not a map of names to hashes")
            return cls(
                host=detail["host"],
                code=detail["code"],
                sim_flags=tuple(flags),
                scenes=scenes,
                policies=tuple(p for p in detail["policies"].split(",") if p),
                services=tuple(s for s in detail["services"].split(",") if s),
                perception_flags=tuple(seen),
                cpu=detail.get("cpu", ""),
            )
        except (KeyError, ValueError) as exc:
            raise DecodeError(f"not a cell announcement: {exc}") from None

    def mismatch(
        self,
        code: str,
        sim_flags: tuple[str, ...],
        scenes: dict[str, str],
        policies: tuple[str, ...],
        perception_flags: tuple[str, ...] = (),
    ) -> str:
        """Why a run with these settings must not use this cell ("" when it may).

        Args:
            code: the run's code fingerprint.
            sim_flags: the run's simulator flags.
            scenes: name -> hash of the run's scene files.
            policies: the run's policies.
            perception_flags: the run's perception flags.
        """
        if self.code != code:
            return f"it runs other code (fingerprint {self.code}, the bench's is {code})"
        if self.sim_flags != sim_flags:
            return f"its simulator flags are {list(self.sim_flags)}, the run's {list(sim_flags)}"
        if self.perception_flags != perception_flags:
            return (
                f"its perception flags are {list(self.perception_flags)}, the run's "
                f"{list(perception_flags)}"
            )
        missing = sorted(n for n in scenes if n not in self.scenes)
        if missing:
            return f"its scene folder lacks {missing[:5]}" + (" ..." if len(missing) > 5 else "")
        changed = sorted(n for n, h in scenes.items() if self.scenes[n] != h)
        if changed:
            return f"its scene files {changed[:5]} differ from the bench's"
        unserved = [p for p in policies if p not in self.policies]
        if unserved:
            return f"it serves no {', '.join(unserved)} (it serves {', '.join(self.policies)})"
        return ""


def scene_hashes(folder: Path) -> dict[str, str]:
    """Scene name -> `file_hash` of every ``*.json`` in `folder`."""
    return {p.stem: file_hash(p) for p in sorted(folder.glob("*.json"))}
