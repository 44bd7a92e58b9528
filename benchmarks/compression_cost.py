"""What `--compress` saves and costs on a recorded episode's large messages.

Reads a folder written by ``benchmarks.profile_episode --record DIR`` (with or without
``--compress``), decodes every message of at least `--min-mb` MB (each file names its type
in its ``type`` field), and prints per message type: how many, their mean size plain and
compressed (`protocol.codec`, arrays of at least `codec.COMPRESS_MIN_BYTES` as Zstandard
frames), the ratio, and the best of `--repeats` encode and decode times each way [ms].
`benchmarks.bytes_per_step` gives the bytes per step that follow from these sizes.

Run: ``.venv/bin/python -m benchmarks.compression_cost out/rec [--min-mb 0.1]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack

from protocol import (
    codec,
    messages,  # noqa: F401  (registers every message type)
)


def best_ms(fn: Callable[[], Any], repeats: int) -> float:
    """The fastest of `repeats` runs of `fn` [ms]."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="a profile_episode --record folder")
    parser.add_argument("--min-mb", type=float, default=0.1, help="smallest message (0.1 MB)")
    parser.add_argument("--repeats", type=int, default=5, help="timings per message (5)")
    args = parser.parse_args()
    files = sorted(p for p in args.dir.iterdir() if p.suffix in (".req", ".rep"))
    if not files:
        parser.error(f"{args.dir} holds no .req or .rep files")
    rows: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    z = codec.COMPRESS_MIN_BYTES
    for path in files:
        data = path.read_bytes()
        name = msgpack.unpackb(data, strict_map_key=False).get("type", "")
        cls = codec.REGISTRY.get(name)
        if cls is None:
            continue
        msg = codec.decode(data, cls)
        plain, packed = codec.encode(msg), codec.encode(msg, z)
        if len(plain) < args.min_mb * 1e6:
            continue
        row = rows[name]
        row["plain_mb"].append(len(plain) / 1e6)
        row["packed_mb"].append(len(packed) / 1e6)
        row["enc_plain"].append(best_ms(lambda msg=msg: codec.encode(msg), args.repeats))
        row["enc_packed"].append(best_ms(lambda msg=msg: codec.encode(msg, z), args.repeats))
        row["dec_plain"].append(best_ms(lambda b=plain, t=cls: codec.decode(b, t), args.repeats))
        row["dec_packed"].append(best_ms(lambda b=packed, t=cls: codec.decode(b, t), args.repeats))
    if not rows:
        parser.error(f"no message in {args.dir} is {args.min_mb} MB or larger")
    print(f"{args.dir}: messages of {args.min_mb} MB or more, plain -> compressed")
    print(f"{'type':22s} {'n':>3s} {'MB plain':>9s} {'MB zstd':>8s} {'ratio':>6s}"
          f"  {'encode ms':>15s}  {'decode ms':>15s}")  # fmt: skip
    mean = statistics.mean
    for name, r in sorted(rows.items()):
        print(
            f"{name:22s} {len(r['plain_mb']):3d} {mean(r['plain_mb']):9.3f} "
            f"{mean(r['packed_mb']):8.3f} {mean(r['plain_mb']) / mean(r['packed_mb']):5.1f}x"
            f"  {mean(r['enc_plain']):6.2f} -> {mean(r['enc_packed']):5.2f}"
            f"  {mean(r['dec_plain']):6.2f} -> {mean(r['dec_packed']):5.2f}"
        )


if __name__ == "__main__":
    main()
