"""What the VLM gateway adds to a model call, per call, with one 640x480 PNG per request.

* cache hit: `VlmGatewayService.generate` answered from the SQLite cache (key hashing,
  lookup, schema check): the whole time is gateway overhead;
* fake backend: `generate` of a new request each call against the local fake Gemini server
  (tests/vlm_gateway/fakes.py) through google-genai, next to the same `GeminiBackend` call
  made directly; the difference of the medians is the gateway's overhead on a miss
  (rate limiter, retry loop's attempt thread, coalescer, cache write, accounting).

Handlers are called directly (no bus). Run:
``.venv/bin/python -m benchmarks.vlm_gateway_overhead [--n 100]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from protocol.messages.vlm import VlmImage
from services.vlm_gateway.backends import Prompt
from services.vlm_gateway.backends.gemini import GeminiBackend
from services.vlm_gateway.config import GatewayConfig, RateLimits
from services.vlm_gateway.service import VlmGatewayService
from tests.vlm_gateway.fakes import FakeGemini
from tests.vlm_gateway.helpers import SCHEMA, request


def stats(samples_s: list[float]) -> str:
    ms = sorted(s * 1e3 for s in samples_s)
    p90 = ms[int(0.9 * (len(ms) - 1))]
    return f"median {statistics.median(ms):7.2f} ms   p90 {p90:7.2f} ms   min {ms[0]:7.2f} ms"


def timed(n: int, call: Callable[[int], object]) -> list[float]:
    samples = []
    for i in range(n):
        start = time.perf_counter()
        call(i)
        samples.append(time.perf_counter() - start)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100, help="calls per variant")
    args = parser.parse_args()
    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    png = cv2.imencode(".png", rgb)[1].tobytes()
    image = [VlmImage(media_type="image/png", data=png)]
    fake = FakeGemini()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            config = GatewayConfig(
                backend="gemini", cache_dir=Path(tmp), base_url=fake.base_url, api_key="bench",
                limits=RateLimits(requests_per_min=10**6, tokens_per_min=10**12, concurrency=4),
            )  # fmt: skip
            gw = VlmGatewayService(config)
            direct = GeminiBackend("bench", fake.base_url)
            gw.generate(request(images=image))  # warm up; records the cache-hit entry
            hit = timed(args.n, lambda _i: gw.generate(request(images=image)))
            miss = timed(args.n, lambda i: gw.generate(request(user=f"q{i}", images=image)))
            prompt = Prompt(
                config.default_model, "You pick objects.", "q", image, {"type": "object"}, 0.0
            )
            sdk = timed(args.n, lambda _i: direct.generate(prompt, 10.0))
            gw.close()
    finally:
        fake.close()
    print(f"one {len(png) / 1e6:.2f} MB PNG per request, schema {len(SCHEMA)} chars, "
          f"{args.n} calls each")  # fmt: skip
    print(f"cache hit (all overhead)    {stats(hit)}")
    print(f"gateway -> fake Gemini      {stats(miss)}")
    print(f"google-genai -> fake Gemini {stats(sdk)}")
    over = statistics.median(miss) - statistics.median(sdk)
    print(f"gateway overhead on a miss: {over * 1e3:.2f} ms (difference of medians)")


if __name__ == "__main__":
    main()
