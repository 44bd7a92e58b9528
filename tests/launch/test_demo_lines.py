"""The demo's step line says what the VLM did: calls, how many came from the cache, fallback."""

from __future__ import annotations

import dataclasses

from protocol import messages as m
from services.launch.demo import format_step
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
