"""The versioned prompts: loadable as package data, schemas agree with the answer parsers."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import msgspec
import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import ConfigError
from services.planner.policies.prompt import load_prompt
from services.planner.policies.vlm_fixes_dg import DependenciesAnswer, Dependency
from services.planner.policies.vlm_grasps import PickAnswer
from services.planner.policies.vlm_select import SelectAnswer

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("name", "answer"),
    [("vlm_select.v1", SelectAnswer), ("vlm_grasps.v1", PickAnswer),
     ("vlm_fixes_dg.v1", DependenciesAnswer)],
)  # fmt: skip
def test_schema_fields_are_the_answer_fields(name, answer):
    """Each schema requires exactly the fields its parser reads and allows no others."""
    prompt = load_prompt(name)
    schema = json.loads(prompt.schema)
    assert set(schema["required"]) == set(schema["properties"]) == set(answer.__struct_fields__)
    assert schema["additionalProperties"] is False
    assert prompt.system and "$" in prompt.user and "#" not in prompt.system[:1]


def test_dependency_schema_matches_its_struct():
    """The dependency items' schema names the relation kinds the graph takes."""
    items = json.loads(load_prompt("vlm_fixes_dg.v1").schema)["properties"]["dependencies"]
    assert set(items["items"]["properties"]) == set(Dependency.__struct_fields__)
    assert items["items"]["properties"]["relation"]["enum"] == ["below", "behind"]
    with pytest.raises(msgspec.ValidationError):
        msgspec.json.decode(b'{"object":1,"relation":"above","of":2}', type=Dependency)


def test_prompts_are_package_data_and_placeholders_are_checked():
    """pyproject ships the prompt files; a missing placeholder value is a ConfigError."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = data["tool"]["setuptools"]["package-data"]["services.planner.policies"]
    assert "prompts/*.txt" in patterns and "prompts/*.schema.json" in patterns
    with pytest.raises(ConfigError, match=r"\$target_status"):
        load_prompt("vlm_select.v1").fill(target_description="x", object_ids="1")
    with pytest.raises(ConfigError, match="available"):
        load_prompt("vlm_select.v9")


def test_messages_without_the_vlm_fields_still_decode():
    """A SelectReply or StepEvent from a build before the VLM fields reads zero usage."""
    import msgpack

    reply = m.SelectReply(object_id=1, policy="random", rationale="r")
    raw = msgpack.unpackb(codec.encode(reply))
    del raw["vlm"], raw["fallback"]
    assert codec.decode(msgpack.packb(raw), m.SelectReply) == reply
    from tests.protocol.samples import step_record

    event = m.StepEvent(episode_id="e", record=step_record(), snapshot_png=b"")
    raw = msgpack.unpackb(codec.encode(event))
    del raw["record"]["vlm"], raw["record"]["fallback"]
    decoded = codec.decode(msgpack.packb(raw), m.StepEvent)
    assert decoded.record.vlm == m.VlmUsage() and decoded.record.fallback == ""
