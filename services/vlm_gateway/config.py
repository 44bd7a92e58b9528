"""The VLM gateway's settings and the one place its flags and environment are read.

`add_vlm_args` defines the flags for `python -m services.vlm_gateway` (with their defaults)
and for `torc up`, `torc demo` and `torc bench` (without defaults: those commands hand on only
the flags the user gave, with `vlm_flags` and `with_vlm_flags`, so a manifest's own gateway
arguments stay in force unless overridden). `gateway_config` turns parsed flags plus the
process environment (API keys, base URL, cache folder) into a validated `GatewayConfig`.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from protocol import keys as K
from protocol.errors import ConfigError
from services.launch.manifest import Manifest

BACKENDS = ("none", "gemini", "openai", "replay")
DEFAULT_GEMINI_MODEL = "gemini-robotics-er-1.5-preview"  # Gemini Robotics-ER
DEFAULT_CACHE_DIR = Path("out/vlm_cache")


@dataclass(frozen=True)
class RateLimits:
    """Client-side limits of one backend, kept below the provider's quota so that a run
    meets few 429s. The defaults sit under the Gemini API free tier of the Robotics-ER
    preview (10 requests/min, 250,000 tokens/min when written; see
    https://ai.google.dev/gemini-api/docs/rate-limits).

    Attributes:
        requests_per_min: calls started in any 60 s window.
        tokens_per_min: input + output tokens in any 60 s window (inputs estimated before
            the call, corrected by the provider's count after it).
        concurrency: calls in flight at once.
    """

    requests_per_min: int = 8
    tokens_per_min: int = 200_000
    concurrency: int = 2

    def __post_init__(self) -> None:
        for name in ("requests_per_min", "tokens_per_min", "concurrency"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class RetryPolicy:
    """The gateway's one retry loop (the SDKs' own retries are off).

    Attributes:
        max_attempts: provider calls per request, the first included.
        base_delay_s: backoff before the second attempt [s]; doubles each attempt, with
            jitter (a uniform draw in [0.5, 1] of it), unless the provider names a delay.
        max_delay_s: cap of one backoff [s].
    """

    max_attempts: int = 4
    base_delay_s: float = 1.0
    max_delay_s: float = 30.0

    def __post_init__(self) -> None:
        if self.max_attempts < 1:
            raise ConfigError(f"max_attempts must be >= 1, got {self.max_attempts}")
        for name in ("base_delay_s", "max_delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {value}")


@dataclass(frozen=True)
class GatewayConfig:
    """Settings of one gateway process.

    Attributes:
        backend: "gemini", "openai", "replay" (cache only) or "none".
        model: model used when a request names none ("" = the backend's default).
        cache_dir: folder of the SQLite answer cache.
        base_url: provider endpoint ("" = the provider's public API).
        api_key: provider key ("" = none found; repr hides it).
        limits: client-side rate limits.
        retry: the retry loop's settings.
    """

    backend: str = "none"
    model: str = ""
    cache_dir: Path = DEFAULT_CACHE_DIR
    base_url: str = ""
    api_key: str = field(default="", repr=False)
    limits: RateLimits = field(default_factory=RateLimits)
    retry: RetryPolicy = field(default_factory=RetryPolicy)

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown VLM backend {self.backend!r}", valid=list(BACKENDS))

    @property
    def default_model(self) -> str:
        """The model a request with ``model == ""`` gets."""
        if self.model:
            return self.model
        return DEFAULT_GEMINI_MODEL if self.backend in ("gemini", "replay") else ""


def add_vlm_args(parser: argparse.ArgumentParser, with_defaults: bool = True) -> None:
    """The gateway flags. `with_defaults=False` (launch commands) leaves unset flags None."""
    d = GatewayConfig()

    def default(value: object) -> object:
        return value if with_defaults else None

    parser.add_argument(
        "--vlm-backend", choices=BACKENDS, default=default(d.backend),
        help="VLM provider of the gateway: gemini (google-genai; GEMINI_API_KEY or "
        "GOOGLE_API_KEY), openai (any OpenAI-compatible chat-completions server; "
        "OPENAI_BASE_URL, OPENAI_API_KEY), replay (recorded answers only) or none (default)",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-model", default=default(d.model), metavar="NAME",
        help=f"model for requests that name none (default: {DEFAULT_GEMINI_MODEL} for gemini "
        "and replay; required for openai)",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-cache", type=Path, default=None, metavar="DIR",
        help=f"answer cache folder (default: $TORC_VLM_CACHE, else {DEFAULT_CACHE_DIR})",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-base-url", default=None, metavar="URL",
        help="provider endpoint (default: $OPENAI_BASE_URL for openai, Google's API for gemini)",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-rpm", type=int, default=default(d.limits.requests_per_min), metavar="N",
        help=f"requests per minute (default {d.limits.requests_per_min})",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-tpm", type=int, default=default(d.limits.tokens_per_min), metavar="N",
        help=f"tokens per minute (default {d.limits.tokens_per_min})",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-concurrency", type=int, default=default(d.limits.concurrency), metavar="N",
        help=f"provider calls in flight at once (default {d.limits.concurrency})",
    )  # fmt: skip
    parser.add_argument(
        "--vlm-max-attempts", type=int, default=default(d.retry.max_attempts), metavar="N",
        help=f"provider calls per request on 429/5xx/timeouts (default {d.retry.max_attempts})",
    )  # fmt: skip


_FLAGS = (
    ("vlm_backend", "--vlm-backend"),
    ("vlm_model", "--vlm-model"),
    ("vlm_cache", "--vlm-cache"),
    ("vlm_base_url", "--vlm-base-url"),
    ("vlm_rpm", "--vlm-rpm"),
    ("vlm_tpm", "--vlm-tpm"),
    ("vlm_concurrency", "--vlm-concurrency"),
    ("vlm_max_attempts", "--vlm-max-attempts"),
)


def gateway_config(args: argparse.Namespace, env: Mapping[str, str] = os.environ) -> GatewayConfig:
    """The gateway's settings from its flags and the environment.

    Raises:
        ConfigError: an unknown backend or a limit below 1.
    """
    backend = args.vlm_backend or "none"
    cache = cache_dir(args.vlm_cache, env)
    if backend == "gemini":
        key = env.get("GEMINI_API_KEY") or env.get("GOOGLE_API_KEY") or ""
        base_url = args.vlm_base_url or ""
    elif backend == "openai":
        key = env.get("OPENAI_API_KEY", "")
        base_url = args.vlm_base_url or env.get("OPENAI_BASE_URL", "")
    else:
        key, base_url = "", args.vlm_base_url or ""
    d = GatewayConfig()
    return GatewayConfig(
        backend=backend,
        model=args.vlm_model or "",
        cache_dir=Path(cache),
        base_url=base_url,
        api_key=key,
        limits=RateLimits(
            requests_per_min=_or(args.vlm_rpm, d.limits.requests_per_min),
            tokens_per_min=_or(args.vlm_tpm, d.limits.tokens_per_min),
            concurrency=_or(args.vlm_concurrency, d.limits.concurrency),
        ),
        retry=RetryPolicy(max_attempts=_or(args.vlm_max_attempts, d.retry.max_attempts)),
    )


def cache_dir(flag: Path | None, env: Mapping[str, str] = os.environ) -> Path:
    """The cache folder: the flag, else $TORC_VLM_CACHE, else `DEFAULT_CACHE_DIR`."""
    return Path(flag or env.get("TORC_VLM_CACHE") or DEFAULT_CACHE_DIR)


def _or(value: int | None, default: int) -> int:
    return default if value is None else value


def vlm_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """The gateway flags the user set on a launch command, validated, as argv words."""
    gateway_config(args)
    words: list[str] = []
    for attr, flag in _FLAGS:
        value = getattr(args, attr, None)
        if value is not None:
            # the services may run in another folder: a cache path travels absolute
            words += [flag, str(Path(value).resolve()) if attr == "vlm_cache" else str(value)]
    return tuple(words)


def with_vlm_flags(manifest: Manifest, flags: tuple[str, ...]) -> Manifest:
    """`manifest` with `flags` appended to its VLM gateway's arguments (later flags win).

    Raises:
        ConfigError: `flags` is not empty and the manifest starts no VLM gateway.
    """
    return manifest.with_args(K.VLM, flags, "add the gateway to the manifest")
