"""Array headers that lie about their size are DecodeErrors naming the field, never a crash."""

from __future__ import annotations

import msgpack
import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import DecodeError
from protocol.wire import MAX_ARRAY_BYTES
from tests.protocol.samples import observation


def _with_depth(header: dict) -> bytes:
    raw = msgpack.unpackb(codec.encode(observation(h=2, w=2)), raw=False)
    raw["depth_m"] = header
    return msgpack.packb(raw, use_bin_type=True)


@pytest.mark.parametrize(
    "shape",
    [
        [2**32, 2**32],  # the int64 product wraps to 0 and matched the empty data
        [2**30, 2**30],  # each axis allowed, 2**62 bytes in all
        [0, MAX_ARRAY_BYTES + 1],  # 0 bytes, but an axis no array may have
        [2**64 - 1, 1],  # the largest msgpack unsigned int
        [-1, 0],  # negative length
    ],
)
def test_huge_or_negative_shapes_with_empty_data_are_refused(shape):
    """A shape whose true size is not the data's (or is absurd) is refused on its field."""
    with pytest.raises(DecodeError) as info:
        codec.decode(_with_depth({"dtype": "<f4", "shape": shape, "data": b""}), m.Observation)
    assert info.value.field.startswith("depth_m")


def test_a_shape_over_the_byte_limit_says_so():
    """The error for an oversized shape gives its byte count, computed without wrapping."""
    shape = [2**24, 2**24]  # each axis allowed, 2**48 elements in all
    with pytest.raises(DecodeError, match=str(2**48 * 4)):
        codec.decode(_with_depth({"dtype": "<f4", "shape": shape, "data": b""}), m.Observation)


def test_an_empty_array_of_a_fitting_shape_still_decodes():
    """A 0x0 depth image is well-formed on the wire (the services judge whether it is usable)."""
    out = codec.decode(_with_depth({"dtype": "<f4", "shape": [0, 0], "data": b""}), m.Observation)
    assert out.depth_m.shape == (0, 0)
