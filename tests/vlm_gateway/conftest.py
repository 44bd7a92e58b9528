"""Fake providers, one per test."""

from __future__ import annotations

import pytest

from tests.vlm_gateway.fakes import FakeGemini, FakeOpenAI


@pytest.fixture
def fake_gemini():
    fake = FakeGemini()
    yield fake
    fake.close()


@pytest.fixture
def fake_openai():
    fake = FakeOpenAI()
    yield fake
    fake.close()
