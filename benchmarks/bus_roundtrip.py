"""Round trip of one 640x480 observation (RGB + depth + segmentation) over the bus.

Compares, on an in-process router over TCP loopback:

* typed: `Bus.call` of the sim's observe endpoint returning an `Observation`
  (codec encode + Zenoh query/reply + decode and validation);
* typed, not decoded: the same query as the typed call (its request, deadline attachment
  and QoS, the serving bus's worker, decode and encode), with the reply's bytes kept
  undecoded: typed minus this is the caller's decode and validation;
* raw get: a Zenoh get whose queryable replies the same number of raw bytes;
* raw get, fresh reply: the same, but the queryable replies a new copy of the bytes each
  time (what a service does: every reply is a new buffer);
* raw put: a Zenoh put of the same bytes to a subscriber that answers with a 1-byte put
  (ping-pong), i.e. the plain pub/sub transport cost;
* raw get, SHM reply: the raw get, answered with a Zenoh shared-memory buffer that the
  queryable fills from the same bytes (`zenoh.shm`, one copy: the binding's buffers offer
  no buffer protocol to encode into). A bus replying this way was no faster than one
  replying bytes (`results/bus_shm.txt`): Zenoh already moves a large payload between
  sessions of one host through its own shared-memory pool;
* raw get, SHM off: the raw get between sessions (and a router) with
  ``transport/shared_memory/enabled`` false (Zenoh enables it by default, and the rows
  above run with it enabled).

It also times one memcpy of the encoded bytes and the codec alone (`encode` into fresh
bytes, as a publisher does; `encode_into` a reused buffer, as a serving bus replies), and
ends with the ratios the performance goals are stated in: typed call / raw get, and codec
encode + decode / memcpy (each encode). The round trips run round robin, one of each
variant per round, so that a change in the machine's load weighs on all of them alike.

Run: ``make bench-bus`` or ``.venv/bin/python -m benchmarks.bus_roundtrip [--n 50]``.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time

import zenoh
import zenoh.shm

from protocol import codec
from protocol import messages as m
from protocol.bus import RELIABLE, Bus, client_config, router_config
from protocol.router import Router
from tests.protocol.samples import observation


def stats(samples_s: list[float]) -> str:
    ms = sorted(s * 1e3 for s in samples_s)
    p90 = ms[int(0.9 * (len(ms) - 1))]
    return f"median {statistics.median(ms):7.2f} ms   p90 {p90:7.2f} ms   min {ms[0]:7.2f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50, help="round trips per variant")
    parser.add_argument("--port", type=int, default=7480, help="router port")
    args = parser.parse_args()

    obs = observation(h=480, w=640)
    wire = codec.encode(obs)
    raw = bytes(len(wire))
    print(f"observation: {len(wire) / 1e6:.2f} MB on the wire, {args.n} round trips each")
    with Router(args.port) as router:
        server = Bus.connect(router.endpoint, "bench-server")
        client = Bus.connect(router.endpoint, "bench-client")
        server.serve("bench/typed", m.ObserveRequest, lambda _r: obs)
        q_raw = server.session.declare_queryable(
            "bench/raw", lambda q: q.reply("bench/raw", raw), complete=True
        )
        source = bytearray(raw)
        q_fresh = server.session.declare_queryable(
            "bench/fresh", lambda q: q.reply("bench/fresh", bytes(source)), complete=True
        )
        provider = zenoh.shm.ShmProvider.default_backend(8 * len(raw))
        wait_for_free = zenoh.shm.BlockOn(zenoh.shm.GarbageCollect())

        def reply_shm(query: zenoh.Query) -> None:
            buffer = provider.alloc(len(raw), wait_for_free)
            buffer[0 : len(raw)] = raw
            query.reply("bench/shm", buffer)

        q_shm = server.session.declare_queryable("bench/shm", reply_shm, complete=True)
        no_shm = [router_config(f"tcp/127.0.0.1:{args.port + 1}")]
        no_shm += [client_config(f"tcp/127.0.0.1:{args.port + 1}") for _ in range(2)]
        for cfg in no_shm:
            cfg.insert_json5("transport/shared_memory/enabled", "false")
        plain_router, plain_server, plain_client = (zenoh.open(cfg) for cfg in no_shm)
        q_plain = plain_server.declare_queryable(
            "bench/plain", lambda q: q.reply("bench/plain", raw), complete=True
        )
        ack = threading.Event()
        sub_ack = client.session.declare_subscriber("bench/ack", lambda _s: ack.set())
        sub_big = server.session.declare_subscriber(
            "bench/big", lambda _s: server.session.put("bench/ack", b"1", **RELIABLE)
        )
        time.sleep(0.5)  # let declarations reach the router before timing

        def typed() -> None:
            client.call("bench/typed", m.ObserveRequest(), m.Observation, 10.0)

        request = codec.encode(m.ObserveRequest())

        def typed_undecoded() -> None:
            client._get("bench/typed", request, 10.0)

        def raw_get() -> None:
            for reply in client.session.get("bench/raw", timeout=10.0, **RELIABLE):
                reply.ok.payload.to_bytes()

        def raw_get_fresh() -> None:
            for reply in client.session.get("bench/fresh", timeout=10.0, **RELIABLE):
                reply.ok.payload.to_bytes()

        def raw_get_shm() -> None:
            for reply in client.session.get("bench/shm", timeout=10.0, **RELIABLE):
                if reply.ok.payload.as_shm() is None:
                    raise RuntimeError("the SHM reply arrived as plain bytes")
                bytes(reply.ok.payload.as_shm())

        def raw_get_no_shm() -> None:
            for reply in plain_client.get("bench/plain", timeout=10.0, **RELIABLE):
                reply.ok.payload.to_bytes()

        def raw_put() -> None:
            ack.clear()
            client.session.put("bench/big", raw, **RELIABLE)
            if not ack.wait(10.0):
                raise TimeoutError("no ack")

        encode_s = []
        encode_into_s = []
        decode_s = []
        memcpy_s = []
        scratch = bytearray(wire)
        reused = bytearray()
        for _ in range(args.n):  # round robin, as the round trips below
            t0 = time.perf_counter()
            bytes(scratch)
            memcpy_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            data = codec.encode(obs)
            t1 = time.perf_counter()
            codec.decode(data, m.Observation)
            encode_s.append(t1 - t0)
            decode_s.append(time.perf_counter() - t1)
            t0 = time.perf_counter()
            codec.encode_into(obs, reused)
            encode_into_s.append(time.perf_counter() - t0)
        variants = [
            ("typed Bus.call", typed),
            ("typed, no decode", typed_undecoded),
            ("raw zenoh get", raw_get),
            ("raw get, fresh", raw_get_fresh),
            ("raw zenoh put", raw_put),
            ("raw get, SHM reply", raw_get_shm),
            ("raw get, SHM off", raw_get_no_shm),
        ]
        results: dict[str, list[float]] = {name: [] for name, _ in variants}
        for _, fn in variants:
            fn()  # warm-up
        # Round robin: one round trip of each variant per round, so that the machine's load
        # drifting during the run weighs on every variant alike.
        for _ in range(args.n):
            for name, fn in variants:
                t0 = time.perf_counter()
                fn()
                results[name].append(time.perf_counter() - t0)
        print(f"{'memcpy':18s} {stats(memcpy_s)}")
        print(f"{'codec encode':18s} {stats(encode_s)}")
        print(f"{'codec enc. into':18s} {stats(encode_into_s)}")
        print(f"{'codec decode':18s} {stats(decode_s)}")
        for name, samples in results.items():
            print(f"{name:18s} {stats(samples)}")
        med = statistics.median
        typed, raw_get = med(results["typed Bus.call"]), med(results["raw zenoh get"])
        codec_s = med(encode_s) + med(decode_s)
        print(f"ratio typed Bus.call / raw zenoh get: {typed / raw_get:.2f}")
        shm_get = med(results["raw get, SHM reply"])
        print(f"ratio typed Bus.call / raw get, SHM reply: {typed / shm_get:.2f}")
        print(f"ratio codec encode+decode / memcpy:   {codec_s / med(memcpy_s):.2f}")
        codec_into_s = med(encode_into_s) + med(decode_s)
        print(f"ratio codec encode_into+decode / memcpy: {codec_into_s / med(memcpy_s):.2f}")
        for entity in (q_raw, q_fresh, q_shm, sub_ack, sub_big, q_plain):
            entity.undeclare()
        for session in (plain_client, plain_server, plain_router):
            session.close()
        client.close()
        server.close()


if __name__ == "__main__":
    main()
