"""Test doubles: fake Gemini and OpenAI chat-completions servers on 127.0.0.1.

Each speaks its provider's real REST API closely enough for the real client library
(google-genai, openai) to talk to it: the gateway under test runs unchanged against them.
A test scripts the replies (`FakeProvider.script`), or computes the text of unscripted ones
from the request body (`FakeProvider.answer_for`); every request is logged with its arrival
time (`FakeProvider.calls`).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass
class Scripted:
    """One reply: HTTP status, JSON body, extra headers and a delay before answering [s]."""

    status: int
    body: Any
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0


@dataclass
class Call:
    """One request the fake received."""

    path: str
    body: dict[str, Any]
    t: float  # time.monotonic() on arrival [s]


class FakeProvider:
    """An HTTP server in a thread; `answer` is the text of every unscripted reply, unless
    `answer_for` is set: then that function of the request's JSON body gives the text."""

    def __init__(
        self,
        answer: str = '{"object_id": 3}',
        answer_for: Callable[[dict[str, Any]], str] | None = None,
    ) -> None:
        self.answer = answer
        self.answer_for = answer_for
        self.script: list[Scripted] = []
        self.calls: list[Call] = []
        self.delay_s = 0.0  # delay of unscripted replies [s]
        self._lock = threading.Lock()
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                raw = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                body = json.loads(raw or b"{}")
                with fake._lock:
                    fake.calls.append(Call(self.path, body, time.monotonic()))
                    reply = fake.script.pop(0) if fake.script else None
                if not fake.accepts(self.path):
                    reply = Scripted(404, {"error": {"code": 404, "message": self.path}})
                elif reply is None:
                    reply = Scripted(200, fake.ok_body(self.path, body), delay_s=fake.delay_s)
                time.sleep(reply.delay_s)
                data = json.dumps(reply.body).encode()
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in reply.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a deadline test): nobody reads this reply

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.server.server_address[1]
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self._thread.start()

    def accepts(self, path: str) -> bool:
        """Whether `path` is the endpoint this fake serves."""
        raise NotImplementedError

    def ok_body(self, path: str, body: dict[str, Any] | None = None) -> Any:
        """The body of a successful reply to a request with JSON `body`."""
        raise NotImplementedError

    def text_for(self, body: dict[str, Any] | None) -> str:
        """The answer text of an unscripted reply: `answer_for(body)`, else `answer`."""
        if self.answer_for is not None and body is not None:
            return self.answer_for(body)
        return self.answer

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class FakeGemini(FakeProvider):
    """``POST /v1beta/models/{model}:generateContent`` of the Gemini API."""

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def accepts(self, path: str) -> bool:
        return path.startswith("/v1beta/models/") and path.endswith(":generateContent")

    def ok_body(self, path: str, body: dict[str, Any] | None = None) -> Any:
        return gemini_ok(self.text_for(body))


def gemini_ok(text: str, prompt_tokens: int = 300, answer_tokens: int = 12) -> dict[str, Any]:
    """A successful generateContent response body."""
    return {
        "candidates": [
            {"content": {"role": "model", "parts": [{"text": text}]}, "finishReason": "STOP"}
        ],
        "usageMetadata": {
            "promptTokenCount": prompt_tokens,
            "candidatesTokenCount": answer_tokens,
            "totalTokenCount": prompt_tokens + answer_tokens,
        },
        "modelVersion": "gemini-robotics-er-1.5-preview",
    }


def gemini_error(code: int, status: str, details: list[dict[str, Any]] | None = None) -> Any:
    """A Gemini API error body (google.rpc.Status)."""
    return {"error": {"code": code, "message": f"fake {status}", "status": status,
                      "details": details or []}}  # fmt: skip


def gemini_rate_limited(retry_delay: str, quota_id: str) -> Any:
    """A 429 body with QuotaFailure and RetryInfo details, as the Gemini API sends them."""
    return gemini_error(429, "RESOURCE_EXHAUSTED", [
        {"@type": "type.googleapis.com/google.rpc.QuotaFailure", "violations": [
            {"quotaMetric": "generativelanguage.googleapis.com/generate_content_free_tier_requests",
             "quotaId": quota_id, "quotaValue": "10"}]},
        {"@type": "type.googleapis.com/google.rpc.RetryInfo", "retryDelay": retry_delay},
    ])  # fmt: skip


class FakeOpenAI(FakeProvider):
    """``POST /v1/chat/completions`` of an OpenAI-compatible server."""

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def accepts(self, path: str) -> bool:
        return path == "/v1/chat/completions"

    def ok_body(self, path: str, body: dict[str, Any] | None = None) -> Any:
        return openai_ok(self.text_for(body))


def openai_ok(text: str, prompt_tokens: int = 200, answer_tokens: int = 9) -> dict[str, Any]:
    """A successful chat.completion body."""
    return {
        "id": "chatcmpl-fake", "object": "chat.completion", "created": 0, "model": "fake-vlm",
        "choices": [{"index": 0, "finish_reason": "stop",
                     "message": {"role": "assistant", "content": text}}],
        "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": answer_tokens,
                  "total_tokens": prompt_tokens + answer_tokens},
    }  # fmt: skip


def openai_error(status: int, code: str = "") -> Any:
    """An OpenAI error body."""
    return {"error": {"message": f"fake {status}", "type": "error", "code": code or None}}
