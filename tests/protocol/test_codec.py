"""Codec round trips, plain-msgpack readability and field-naming validation."""

from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import DecodeError
from tests.protocol.samples import all_messages, observation, traj_segment


def _equal(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(
            _equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    return a == b


def test_every_registered_message_has_a_sample():
    """The sample list covers every registered message type (new types need a sample)."""
    assert {type(x).TYPE_NAME for x in all_messages()} == set(codec.REGISTRY)


@pytest.mark.parametrize("msg", all_messages(), ids=lambda x: type(x).__name__)
def test_round_trip(msg):
    """Encoding then decoding gives back an equal message, arrays included."""
    assert _equal(codec.decode(codec.encode(msg), type(msg)), msg)


@pytest.mark.parametrize("msg", all_messages(), ids=lambda x: type(x).__name__)
def test_plain_msgpack_reads_every_message(msg):
    """Plain msgpack.unpackb reads the wire bytes: a map with type, version and fields."""
    raw = msgpack.unpackb(codec.encode(msg), raw=False, strict_map_key=False)
    assert raw["type"] == type(msg).TYPE_NAME
    assert raw["v"] == type(msg).SCHEMA_VERSION
    assert {f.name for f in dataclasses.fields(msg)} <= set(raw)


def test_arrays_travel_as_dtype_shape_bytes():
    """A numpy array is a {dtype, shape, data} map with raw little-endian bytes."""
    obs = observation(h=4, w=5)
    raw = msgpack.unpackb(codec.encode(obs), raw=False)
    depth = raw["depth_m"]
    assert depth["dtype"] == "<f4" and depth["shape"] == [4, 5]
    assert depth["data"] == obs.depth_m.tobytes()


def _tamper(msg, path: list, value) -> bytes:
    raw = msgpack.unpackb(codec.encode(msg), raw=False, strict_map_key=False)
    node = raw
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return msgpack.packb(raw, use_bin_type=True)


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (["stamp_s"], "soon", "stamp_s"),
        (["camera", "width_px"], 1.5, "camera.width_px"),
        (["depth_m", "dtype"], "<f8", "depth_m"),
        (["arm_q_rad", "shape"], [6], "arm_q_rad"),
        (["rgb", "data"], b"\x00" * 3, "rgb"),
    ],
)
def test_decode_names_the_bad_field(path, value, field):
    """A tampered field raises DecodeError whose `field` is the offending path."""
    with pytest.raises(DecodeError) as info:
        codec.decode(_tamper(observation(h=2, w=2), path, value), m.Observation)
    assert info.value.field == field


def test_missing_field_and_wrong_type_are_rejected():
    """A missing required field and a message of another type are both DecodeErrors."""
    raw = msgpack.unpackb(codec.encode(m.ResetRequest(scene="a", seed=1)), raw=False)
    del raw["seed"]
    with pytest.raises(DecodeError, match="seed"):
        codec.decode(msgpack.packb(raw), m.ResetRequest)
    with pytest.raises(DecodeError, match="type"):
        codec.decode(codec.encode(m.HealthRequest()), m.ResetRequest)


def test_literal_and_struct_invariants_are_checked():
    """An unknown enum string and a non-increasing time axis are rejected with the field."""
    seg = traj_segment()
    with pytest.raises(DecodeError) as info:
        codec.decode(
            _tamper(
                m.ExecuteRequest(segments=[seg], expected_object_id=1),
                ["segments"],
                [
                    {
                        **msgpack.unpackb(codec.encode(m.MovePlan(segment=seg)), raw=False)[
                            "segment"
                        ],
                        "gripper_after": "squeeze",
                    }
                ],
            ),
            m.ExecuteRequest,
        )
    assert info.value.field == "segments[0].gripper_after"
    bad_times = dataclasses.replace(seg, times_s=np.array([0.0, 0.5, 1.0]))
    raw = msgpack.unpackb(codec.encode(m.MovePlan(segment=bad_times)), raw=False)
    raw["segment"]["times_s"]["data"] = np.array([0.0, 0.0, 1.0]).tobytes()
    with pytest.raises(DecodeError, match="increasing"):
        codec.decode(msgpack.packb(raw), m.MovePlan)


def test_garbage_bytes_and_nan_are_rejected():
    """Bytes that are not msgpack, and NaN in a float array, raise DecodeError."""
    with pytest.raises(DecodeError):
        codec.decode(b"\xc1\xff\x00", m.Observation)
    obs = observation(h=2, w=2)
    depth = obs.depth_m.copy()
    depth[0, 0] = np.nan
    with pytest.raises(DecodeError) as info:
        codec.decode(codec.encode(dataclasses.replace(obs, depth_m=depth)), m.Observation)
    assert info.value.field == "depth_m"


def test_decoded_arrays_are_read_only_views_into_the_received_bytes():
    """No array is copied on decode: each is a read-only view that keeps the bytes alive."""
    data = codec.encode(observation(h=4, w=5))
    obs = codec.decode(data, m.Observation)
    assert np.shares_memory(obs.depth_m, np.frombuffer(data, np.uint8))
    assert not obs.depth_m.flags.writeable
    with pytest.raises(ValueError):
        obs.depth_m[0, 0] = 1.0


@pytest.mark.parametrize("value", [float("inf"), float("nan")])
def test_non_finite_scalars_are_rejected_with_the_field(value):
    """A NaN or infinite float field is a DecodeError naming the field, not a message."""
    with pytest.raises(DecodeError, match="NaN or inf") as info:
        codec.decode(_tamper(observation(h=2, w=2), ["gripper_width_m"], value), m.Observation)
    assert info.value.field == "gripper_width_m"


def test_extra_keys_in_an_array_map_and_a_non_map_message_are_rejected():
    """An array map with a fourth key, and bytes that are msgpack but not a map, both fail."""
    with pytest.raises(DecodeError) as info:
        codec.decode(_tamper(observation(h=2, w=2), ["depth_m", "extra"], 1), m.Observation)
    assert info.value.field.startswith("depth_m")
    with pytest.raises(DecodeError, match="map"):
        codec.decode(msgpack.packb([1, 2]), m.Observation)


def test_encode_into_writes_the_same_bytes_as_encode_into_a_reused_buffer():
    """The bus's reply path (`encode_into` a per-worker buffer) sends exactly what `encode`
    would, message after message, whatever the buffer held before."""
    buffer = bytearray(b"stale" * 1000)
    for msg in [*all_messages(), observation(h=480, w=640)]:
        codec.encode_into(msg, buffer)
        assert bytes(buffer) == codec.encode(msg), type(msg).__name__
