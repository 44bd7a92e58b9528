"""Compressed arrays: the same values back, smaller, validated, and only for callers that ask."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
import zstandard

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import RELIABLE, Bus
from protocol.errors import DecodeError
from tests.protocol.samples import observation

KEY = "torc/t/sim/observe"


def _smooth_observation() -> m.Observation:
    """A 480x640 frame that compresses like a rendered one: flat regions, smooth depth."""
    obs = observation(480, 640)
    rows = np.arange(480, dtype=np.float32)[:, None]
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[:240] = (200, 180, 160)
    seg = np.zeros((480, 640), np.int32)
    seg[100:200, 300:400] = 7
    depth = np.broadcast_to(0.8 + 0.001 * rows, (480, 640)).astype(np.float32)
    return m.Observation(**{**obs.__dict__, "rgb": rgb, "depth_m": depth, "segmentation": seg})


def _wire(data: bytes) -> dict:
    return msgpack.unpackb(data, strict_map_key=False)


def test_compressed_arrays_decode_to_the_same_values_and_are_smaller() -> None:
    """Large arrays travel as zstd frames and come back equal, dtype and all; small ones
    (the 3x3 intrinsics) stay plain."""
    obs = _smooth_observation()
    plain = codec.encode(obs)
    packed = codec.encode(obs, codec.COMPRESS_MIN_BYTES)
    assert len(packed) * 10 < len(plain)
    tree = _wire(packed)
    assert set(tree["rgb"]) == {"dtype", "shape", "zstd"}
    assert set(tree["camera"]["K"]) == {"dtype", "shape", "data"}
    back = codec.decode(packed, m.Observation)
    for name in ("rgb", "depth_m", "segmentation"):
        got, want = getattr(back, name), getattr(obs, name)
        assert got.dtype == want.dtype and np.array_equal(got, want)
        assert not got.flags.writeable
    assert codec.plain_arrays(tree)["depth_m"] == _wire(plain)["depth_m"]


def _with_rgb(tree: dict, rgb: dict) -> bytes:
    return msgpack.packb({**tree, "rgb": rgb})


@pytest.fixture(scope="module")
def packed_tree() -> dict:
    return _wire(codec.encode(_smooth_observation(), codec.COMPRESS_MIN_BYTES))


def test_a_frame_that_declares_another_size_is_refused_before_decompressing(packed_tree):
    """A frame must declare exactly the shape's bytes: a bomb claiming more, a frame
    claiming less, and a frame without a declared size all fail, naming the field."""
    rgb = packed_tree["rgb"]
    n = 480 * 640 * 3
    for frame in (
        zstandard.ZstdCompressor().compress(bytes(4 * n)),
        zstandard.ZstdCompressor().compress(bytes(n - 1)),
        zstandard.ZstdCompressor(write_content_size=False).compress(bytes(n)),
    ):
        with pytest.raises(DecodeError) as info:
            codec.decode(_with_rgb(packed_tree, {**rgb, "zstd": frame}), m.Observation)
        assert info.value.evidence["field"] == "rgb" and "declares" in info.value.message


def test_corrupt_or_ambiguous_compressed_arrays_are_decode_errors(packed_tree):
    """Garbage in place of a frame, a truncated frame, and an array with both 'data' and
    'zstd' (or neither) are refused with the field's name."""
    rgb = packed_tree["rgb"]
    cases = [
        ({**rgb, "zstd": b"not a zstd frame at all"}, "not a Zstandard frame"),
        ({**rgb, "zstd": rgb["zstd"][: len(rgb["zstd"]) // 2]}, "corrupt"),
        ({**rgb, "data": bytes(480 * 640 * 3)}, "exactly one"),
        ({"dtype": rgb["dtype"], "shape": rgb["shape"]}, "exactly one"),
    ]
    for bad, words in cases:
        with pytest.raises(DecodeError) as info:
            codec.decode(_with_rgb(packed_tree, bad), m.Observation)
        assert info.value.evidence["field"] == "rgb" and words in info.value.message


def test_a_compressed_float_array_is_still_checked_for_nan(packed_tree):
    depth = np.full((480, 640), 0.5, np.float32)
    depth[3, 4] = np.nan
    frame = zstandard.ZstdCompressor().compress(codec.shuffle_bytes(depth))
    bad = {**packed_tree, "depth_m": {**packed_tree["depth_m"], "zstd": frame}}
    with pytest.raises(DecodeError) as info:
        codec.decode(msgpack.packb(bad), m.Observation)
    assert info.value.evidence["field"] == "depth_m" and "NaN" in info.value.message


def test_a_compressing_caller_gets_compressed_replies_and_a_plain_client_plain_ones(router):
    """The serving bus compresses only for a query that asks ("<budget> zstd"); a plain
    Zenoh get with no attachment, as any msgpack client sends, gets plain arrays; the
    compressing bus's own requests arrive decoded at the server."""
    obs = _smooth_observation()
    seen: list[m.Observation] = []
    server = Bus.connect(router.endpoint, "sim")
    server.serve(KEY, m.Observation, lambda request: seen.append(request) or obs)
    alive = K.Keys("t").alive("sim", "1")
    server.declare_alive(alive)
    compressing = Bus.connect(router.endpoint, "planner", compress=True)
    compressing.wait_alive(alive, timeout_s=5)
    replies = []
    with compressing.tapped(replies.append):
        got = compressing.call(KEY, obs, m.Observation, 10.0)
    assert np.array_equal(got.depth_m, obs.depth_m)
    assert np.array_equal(seen[0].rgb, obs.rgb)
    assert "zstd" in _wire(replies[0].request)["rgb"]
    assert "zstd" in _wire(replies[0].reply)["rgb"]
    payload = codec.encode(obs)
    answers = list(compressing.session.get(KEY, payload=payload, timeout=10.0, **RELIABLE))
    tree = _wire(answers[0].ok.payload.to_bytes())
    assert tree["rgb"]["data"] == obs.rgb.tobytes()
    compressing.close()
    server.close()
