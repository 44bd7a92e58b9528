"""Versioned VLM prompts: ``prompts/<policy>.v<N>.txt`` plus the answer's JSON schema.

A prompt file holds a "## system" and a "## user" section; lines before the first section
are comments. ``$name`` placeholders in the user section are filled per request
(`string.Template`); the schema file ``<policy>.v<N>.schema.json`` is sent as
`VlmRequest.response_schema`. Both ship as package data of `services.planner.policies`.
"""

from __future__ import annotations

import json
import string
from dataclasses import dataclass
from importlib import resources

from protocol.errors import ConfigError

PACKAGE = "services.planner.policies"
FOLDER = "prompts"


@dataclass(frozen=True)
class Prompt:
    """One prompt version.

    Attributes:
        name: file stem, e.g. "vlm_select.v1".
        system: the system instruction.
        user: the user template with ``$name`` placeholders.
        schema: the answer's JSON schema as compact JSON text.
    """

    name: str
    system: str
    user: str
    schema: str

    def fill(self, **values: str) -> str:
        """The user text with every placeholder filled.

        Raises:
            ConfigError: a placeholder has no value (names the missing one).
        """
        try:
            return string.Template(self.user).substitute(values)
        except KeyError as exc:
            raise ConfigError(
                f"prompt {self.name!r} needs a value for ${exc.args[0]}", given=sorted(values)
            ) from None


def _sections(text: str, name: str) -> dict[str, str]:
    found: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in text.splitlines():
        if line.startswith("## "):
            current = found.setdefault(line[3:].strip(), [])
        elif current is not None:
            current.append(line)
    if set(found) != {"system", "user"}:
        raise ConfigError(
            f"prompt {name!r} needs exactly the sections '## system' and '## user'",
            found=sorted(found),
        )
    return {k: "\n".join(v).strip() for k, v in found.items()}


def load_prompt(name: str) -> Prompt:
    """Read prompt `name` ("vlm_select.v1") and its schema from the package data.

    Raises:
        ConfigError: a file is missing, a section is missing, or the schema is not JSON.
    """
    folder = resources.files(PACKAGE).joinpath(FOLDER)
    try:
        text = folder.joinpath(f"{name}.txt").read_text(encoding="utf-8")
        schema_text = folder.joinpath(f"{name}.schema.json").read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        available = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
        raise ConfigError(f"prompt {name!r}: {exc}", available=available) from None
    try:
        schema = json.loads(schema_text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"prompt {name!r}: schema is not JSON: {exc}") from None
    parts = _sections(text, name)
    return Prompt(
        name=name,
        system=parts["system"],
        user=parts["user"],
        schema=json.dumps(schema, separators=(",", ":"), sort_keys=True),
    )
