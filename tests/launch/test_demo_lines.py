"""The demo's step line says what the VLM did: calls, how many came from the cache, fallback."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import pytest

from protocol import messages as m
from protocol.errors import ConfigError
from services.launch.demo import format_step, scene_flags
from tests.protocol.samples import step_record


def test_a_plain_step_says_nothing_of_a_vlm():
    line = format_step(dataclasses.replace(step_record(), vlm=m.VlmUsage(), fallback=""))
    assert "VLM" not in line and "fallback" not in line
    assert "object 3 (box) picked" in line


def test_a_vlm_step_shows_its_calls_and_cache_hits():
    record = dataclasses.replace(step_record(), vlm=m.VlmUsage(calls=3, cached=3), fallback="")
    assert "fallback" not in format_step(record)
    assert "VLM 3 call(s), 3 from the cache" in format_step(record)
    fell_back = dataclasses.replace(record, fallback="random")
    assert "chosen by fallback random" in format_step(fell_back)


def test_a_scene_file_becomes_the_simulators_scene_dir_and_a_name(tmp_path):
    """`torc demo --scene FILE`: the sim looks names up in the file's folder, and the episode
    asks for the name (resets take names, not paths); a name passes through."""
    scene = tmp_path / "mine.json"
    scene.write_text("{}")
    args = SimpleNamespace(scene=str(scene))
    assert scene_flags(args) == ("--scene-dir", str(tmp_path.resolve()), "--scene", str(scene))
    assert args.scene == "mine"
    named = SimpleNamespace(scene="demo")
    assert scene_flags(named) == () and named.scene == "demo"
    with pytest.raises(ConfigError, match="no such scene file"):
        scene_flags(SimpleNamespace(scene=str(Path(tmp_path, "missing.json"))))
