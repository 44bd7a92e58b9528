"""What the gateway's calls cost: a small price table and the running totals its health shows.

Prices are the providers' published paid-tier list prices per million tokens when this was
written (Gemini: https://ai.google.dev/gemini-api/docs/pricing, text/image input at the
<=200k-token tier, output including thinking tokens; OpenAI: https://openai.com/api/pricing).
They are estimates for comparing runs, not invoices: a model not in the table (a self-hosted
one, a new release) costs 0, and free-tier calls are billed 0 by the provider.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

# model -> (input, output) [USD per 1e6 tokens]
PRICES_USD_PER_MTOK: dict[str, tuple[float, float]] = {
    "gemini-robotics-er-1.5-preview": (0.30, 2.50),
    "gemini-2.5-flash": (0.30, 2.50),
    "gemini-2.5-flash-lite": (0.10, 0.40),
    "gemini-2.5-pro": (1.25, 10.00),
    "gpt-4o": (2.50, 10.00),
    "gpt-4o-mini": (0.15, 0.60),
    "gpt-4.1": (2.00, 8.00),
    "gpt-4.1-mini": (0.40, 1.60),
}


def cost_usd(model: str, input_tokens: int, output_tokens: int) -> float:
    """Estimated cost of one provider call [USD]; 0 for a model not in the table."""
    price_in, price_out = PRICES_USD_PER_MTOK.get(model.removeprefix("models/"), (0.0, 0.0))
    return (input_tokens * price_in + output_tokens * price_out) / 1e6


@dataclass
class Totals:
    """Counters since the gateway started.

    Attributes:
        requests: generate requests received.
        provider_calls: answers the provider produced (retries not counted twice).
        cache_hits: answers from the cache.
        coalesced: requests answered by an identical request already in flight.
        errors: requests answered with an error.
        input_tokens: provider-counted prompt tokens of provider calls.
        output_tokens: provider-counted answer tokens of provider calls.
        cost_usd: estimated cost of provider calls [USD].
        provider_s: wall time spent in provider calls [s].
    """

    requests: int = 0
    provider_calls: int = 0
    cache_hits: int = 0
    coalesced: int = 0
    errors: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    cost_usd: float = 0.0
    provider_s: float = 0.0


class Accounts:
    """Thread-safe `Totals`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._totals = Totals()

    def add(self, **increments: float) -> None:
        """Add each increment to the counter of that name."""
        with self._lock:
            for name, value in increments.items():
                setattr(self._totals, name, getattr(self._totals, name) + value)

    def snapshot(self) -> Totals:
        """A copy of the totals now."""
        with self._lock:
            return Totals(**vars(self._totals))

    def detail(self) -> dict[str, str]:
        """The totals as health detail entries."""
        t = self.snapshot()
        return {
            "requests": str(t.requests),
            "provider_calls": str(t.provider_calls),
            "cache_hits": str(t.cache_hits),
            "coalesced": str(t.coalesced),
            "errors": str(t.errors),
            "input_tokens": str(t.input_tokens),
            "output_tokens": str(t.output_tokens),
            "cost_usd": f"{t.cost_usd:.6f}",
            "provider_s": f"{t.provider_s:.3f}",
        }
