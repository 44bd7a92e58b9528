"""docs/protocol.md, the wire reference, is generated from the messages and kept current."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from protocol.codec import REGISTRY, array, struct
from protocol.docgen import OUT, field_docs, render, service_endpoints, wire_type


def test_the_committed_reference_is_what_the_generator_writes():
    """Fails when a message changed without `python -m protocol.docgen` being rerun."""
    assert OUT.read_text() == render(), "docs/protocol.md is stale: run python -m protocol.docgen"


def test_every_message_and_every_field_is_documented():
    text = render()
    for name, cls in REGISTRY.items():
        assert f'`"type": "{name}"`, `"v": {cls.SCHEMA_VERSION}`' in text
        for f in dataclasses.fields(cls):
            assert f"| `{f.name}` |" in text, (name, f.name)


def test_endpoints_are_read_from_the_services_source():
    rows = set(service_endpoints())
    assert ("sim", "execute", "ExecuteRequest", "ExecutionResult") in rows
    assert ("policy/<name>", "select", "SelectRequest", "SelectReply") in rows
    assert ("planner", "run_episode", "EpisodeRequest", "EpisodeResult") in rows
    assert all(reply != "?" for *_, reply in rows), rows


@struct
class _Shaped:
    """A struct for the test.

    Attributes:
        points: N points [m], one per row,
            continued on a second line.
        kind: which.
    """

    points: np.ndarray = array("<f4", (None, 3))
    kind: Literal["a", "b"]
    by_id: dict[int, float]
    maybe: int | None = None


def test_wire_types_units_and_continued_descriptions():
    hints = {f.name: f for f in dataclasses.fields(_Shaped)}
    assert wire_type(np.ndarray, hints["points"].metadata) == "array `<f4` shape (N, 3)"
    assert wire_type(Literal["a", "b"]) == 'str, one of `"a"`, `"b"`'
    assert wire_type(dict[int, float]) == "map int → float"
    assert wire_type(int | None) == "int or nil"
    assert wire_type(list[_Shaped]) == "list of [_Shaped](#_shaped)"
    docs = field_docs(_Shaped)
    assert docs["points"] == "N points [m], one per row, continued on a second line."
    assert docs["kind"] == "which."
