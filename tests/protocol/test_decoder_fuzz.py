"""Property-based fuzzing of every message decoder: whatever arrives, `decode` returns a valid
message or raises `DecodeError`; never another exception, never a hang.

Two generators per message type, both seeded from a valid sample (tests.protocol.samples):
structural mutations of its wire map (a field replaced by any msgpack value, removed, or an
unknown one added; array dtype, shape and data mangled) and byte-level damage of its encoding
(flips, truncation, insertion). Both are seeded (Hypothesis runs derandomized), so CI sees
the same inputs every run: 100 structural and 1,000 byte-level inputs per decoder.
`TORC_FUZZ_SCALE=N` multiplies both for a long offline run.
"""

from __future__ import annotations

import os
import zlib
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import codec
from protocol.errors import DecodeError
from tests.protocol.samples import all_messages

SCALE = int(os.environ.get("TORC_FUZZ_SCALE", "1"))
STRUCT_EXAMPLES = 100 * SCALE  # Hypothesis examples per decoder
BYTE_EXAMPLES = 1000 * SCALE  # damaged encodings per decoder
FUZZ = settings(
    max_examples=STRUCT_EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SAMPLES = {type(x).TYPE_NAME: x for x in all_messages()}

# Any msgpack value a hostile or buggy client could send, nested a few levels.
_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.binary(max_size=64),
)
VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(st.one_of(st.text(max_size=8), st.integers(-5, 5)), inner, max_size=5),
    ),
    max_leaves=12,
)
ARRAY_MANGLES = st.fixed_dictionaries(
    {
        "dtype": st.sampled_from(["<f4", "<f8", "|u1", "<i4", ">f8", "<c16", "O", "", "<f4x"]),
        "shape": st.lists(st.integers(-2, 2**33), max_size=5),
        "data": st.binary(max_size=80),
    }
)


def _wire(msg: Any) -> Any:
    return msgpack.unpackb(codec.encode(msg), strict_map_key=False)


def _paths(node: Any, path: tuple = ()) -> list[tuple]:
    """Every position in a wire tree (map keys and list indices), the root excluded."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*path, k))
            out += _paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((*path, i))
            out += _paths(v, (*path, i))
    return out


def _parent(tree: Any, path: tuple) -> Any:
    for part in path[:-1]:
        tree = tree[part]
    return tree


def check_decodes_or_refuses(data: bytes, cls: type) -> None:
    try:
        out = codec.decode(data, cls)
    except DecodeError as exc:
        assert str(exc), "a decode error must say what is wrong"
        return
    assert isinstance(out, cls)


@pytest.mark.parametrize("name", sorted(SAMPLES))
@FUZZ
@given(data=st.data())
def test_structural_mutations_decode_or_give_a_decode_error(name: str, data: st.DataObject):
    sample = SAMPLES[name]
    tree = _wire(sample)
    paths = _paths(tree)
    action = data.draw(st.sampled_from(["replace", "delete", "add", "array"] if paths else ["add"]))
    if action == "add":
        target = tree
        if paths:
            spot = data.draw(st.sampled_from(paths))
            target = _parent(tree, spot)[spot[-1]]
        if isinstance(target, dict):
            target[data.draw(st.text(max_size=8))] = data.draw(VALUES)
    else:
        spot = data.draw(st.sampled_from(paths))
        parent = _parent(tree, spot)
        if action == "delete":
            del parent[spot[-1]]
        elif action == "replace":
            parent[spot[-1]] = data.draw(VALUES)
        else:
            parent[spot[-1]] = data.draw(ARRAY_MANGLES)
    check_decodes_or_refuses(msgpack.packb(tree), type(sample))


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_damaged_bytes_decode_or_give_a_decode_error(name: str):
    """BYTE_EXAMPLES damaged copies of the sample's encoding per decoder (seeded NumPy draws:
    cheaper than Hypothesis for flat bytes, so thousands fit in CI)."""
    sample = SAMPLES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    clean = codec.encode(sample)
    for _ in range(BYTE_EXAMPLES):
        raw = bytearray(clean)
        for _ in range(int(rng.integers(1, 5))):
            kind, at = int(rng.integers(3)), int(rng.integers(0, max(1, len(raw))))
            if kind == 0 and raw:
                raw[at] ^= int(rng.integers(1, 256))
            elif kind == 1:
                del raw[at:]
            else:
                raw[at:at] = rng.bytes(int(rng.integers(1, 10)))
        check_decodes_or_refuses(bytes(raw), type(sample))


def test_the_fuzzer_reaches_every_registered_message():
    assert set(SAMPLES) == set(codec.REGISTRY)
