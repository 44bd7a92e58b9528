"""Large payloads in Zenoh shared memory (`protocol.shm`), and their fallbacks."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
import zenoh
import zenoh.shm

from protocol import codec, shm
from protocol import messages as m
from protocol.bus import RELIABLE, Bus, client_config
from protocol.errors import ServiceUnavailable
from tests.protocol.samples import observation

KEY = "t/shm/observe"


def _same(a: m.Observation, b: m.Observation) -> bool:
    return all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in ("rgb", "depth_m", "segmentation")
    )


def test_a_small_payload_goes_as_it_is_and_a_large_one_in_shared_memory():
    small = bytes(shm.MIN_BYTES - 1)
    assert shm.payload(small) is small
    large = bytes(range(256)) * (shm.MIN_BYTES // 256 + 1)
    buffer = shm.payload(large)
    assert isinstance(buffer, zenoh.shm.ZShmMut)
    held = zenoh.ZBytes(buffer)
    assert held.as_shm() is not None and held.to_bytes() == large


def test_a_full_pool_or_none_at_all_leaves_the_bytes_as_they_are(monkeypatch, caplog):
    tiny = zenoh.shm.ShmProvider.default_backend(3 * shm.MIN_BYTES // 2)  # room for one
    monkeypatch.setattr(shm, "_provider", tiny)
    data = bytes(shm.MIN_BYTES)
    first = shm.payload(data)
    assert isinstance(first, zenoh.shm.ZShmMut)  # the whole pool, still held
    assert shm.payload(data) is data
    del first  # dropped by its reader: the next allocation reclaims it
    assert isinstance(shm.payload(data), zenoh.shm.ZShmMut)

    def no_shm(_size: int) -> None:
        raise zenoh.ZError("no /dev/shm here")

    monkeypatch.setattr(shm, "_provider", None)
    monkeypatch.setattr(shm, "_unavailable", False)
    monkeypatch.setattr(zenoh.shm.ShmProvider, "default_backend", no_shm)
    with caplog.at_level(logging.WARNING, logger="protocol.shm"):
        assert shm.payload(data) is data
        assert shm.payload(data) is data
    assert [r.message for r in caplog.records].count(
        "no Zenoh shared-memory pool (no /dev/shm here): large payloads go as bytes"
    ) == 1


def test_a_large_reply_arrives_in_shared_memory_and_as_bytes_where_it_is_off(router):
    """The serving bus replies an observation from its pool: a session of this host reads
    it there; a session with shared memory disabled gets the same bytes over TCP."""
    obs = observation(h=120, w=160)
    server = Bus.connect(router.endpoint, "sim")
    server.serve(KEY, m.ObserveRequest, lambda _r: obs)
    local = zenoh.open(client_config(router.endpoint))
    plain_cfg = client_config(router.endpoint)
    plain_cfg.insert_json5("transport/shared_memory/enabled", "false")
    plain = zenoh.open(plain_cfg)
    request = codec.encode(m.ObserveRequest())
    try:
        for session, in_shm in ((local, True), (plain, False)):
            deadline = time.monotonic() + 10.0
            while True:
                replies = [r for r in session.get(KEY, payload=request, timeout=5.0, **RELIABLE)]
                if replies or time.monotonic() > deadline:
                    break
                time.sleep(0.05)  # the queryable's route reaches the new session
            assert len(replies) == 1 and replies[0].ok is not None
            payload = replies[0].ok.payload
            assert (payload.as_shm() is not None) == in_shm
            assert _same(codec.decode(payload.to_bytes(), m.Observation), obs)
    finally:
        local.close()
        plain.close()
        server.close()


def test_a_typed_call_with_a_large_request_and_reply_round_trips(router):
    obs = observation(h=120, w=160)
    server = Bus.connect(router.endpoint, "echo")
    client = Bus.connect(router.endpoint, "client")
    server.serve(KEY, m.Observation, lambda request: request)
    try:
        deadline = time.monotonic() + 10.0
        while True:
            try:
                back = client.call(KEY, obs, m.Observation, 5.0)
                break
            except ServiceUnavailable:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        assert _same(back, obs)
    finally:
        client.close()
        server.close()


@pytest.fixture(autouse=True)
def _fresh_pool_state(monkeypatch):
    """Each test starts from the module's state; the process's pool is kept."""
    monkeypatch.setattr(shm, "_unavailable", False)
