"""Cost estimates from the price table."""

from __future__ import annotations

import pytest

from services.vlm_gateway.accounting import cost_usd


def test_known_model_is_priced_and_unknown_is_free():
    """Robotics-ER is priced per million tokens; a self-hosted model costs 0."""
    assert cost_usd("gemini-robotics-er-1.5-preview", 1_000_000, 1_000_000) == pytest.approx(2.80)
    assert cost_usd("models/gemini-robotics-er-1.5-preview", 1000, 0) == pytest.approx(0.0003)
    assert cost_usd("qwen2.5-vl-7b", 10**6, 10**6) == 0.0
