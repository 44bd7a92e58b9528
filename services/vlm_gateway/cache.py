"""The persistent answer cache: one SQLite file, keyed by a SHA-256 of the canonical request.

The key covers what decides the answer (model, system and user text, image bytes, schema,
temperature) and nothing that does not (deadline, episode, purpose). Several gateway
processes (one per benchmark cell) may share one folder: SQLite's WAL mode lets them read
while one writes. `export_jsonl` and `import_jsonl` carry recorded answers between machines
so that a run can be replayed (`--vlm-backend replay`).
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError, DecodeError
from protocol.messages.vlm import VlmImage

CACHE_FILE = "answers.sqlite3"
KEY_VERSION = 1  # bump when the key's recipe changes; old entries then stop matching
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_SCHEMA = """
CREATE TABLE IF NOT EXISTS answers (
    key TEXT PRIMARY KEY,
    model TEXT NOT NULL,
    backend TEXT NOT NULL,
    text TEXT NOT NULL,
    input_tokens INTEGER NOT NULL,
    output_tokens INTEGER NOT NULL,
    provider_latency_s REAL NOT NULL,
    created_unix_s REAL NOT NULL,
    request TEXT NOT NULL
)
"""


def request_summary(
    model: str,
    system: str,
    user: str,
    images: list[VlmImage],
    schema: Any,
    temperature: float,
) -> dict[str, Any]:
    """The canonical form of a request that the key hashes (images by their SHA-256).

    Args:
        schema: the parsed JSON schema, or None for free text.
    """
    return {
        "v": KEY_VERSION,
        "model": model,
        "system": system,
        "user": user,
        "images": [
            {"media_type": im.media_type, "sha256": hashlib.sha256(im.data).hexdigest()}
            for im in images
        ],
        "schema": schema,
        "temperature": float(temperature),
    }


def cache_key(summary: dict[str, Any]) -> str:
    """SHA-256 (hex) of the canonical JSON of `request_summary`."""
    canonical = json.dumps(summary, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Entry:
    """One recorded answer.

    Attributes:
        key: the request's cache key.
        model: the model that answered.
        backend: the backend that produced it ("gemini", "openai").
        text: the answer text as the model gave it.
        input_tokens: provider-counted prompt tokens.
        output_tokens: provider-counted answer tokens.
        provider_latency_s: wall time of the provider call [s].
        created_unix_s: when it was recorded [s since the epoch].
        request: the request's canonical summary (`request_summary`), for people reading it.
    """

    key: str
    model: str
    backend: str
    text: str
    input_tokens: int
    output_tokens: int
    provider_latency_s: float
    created_unix_s: float
    request: dict[str, Any]


_COLUMNS = (
    "key, model, backend, text, input_tokens, output_tokens, provider_latency_s, "
    "created_unix_s, request"
)


class AnswerCache:
    """The SQLite cache in `folder` (created when missing).

    Raises:
        ConfigError: the folder or its database cannot be opened.
    """

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / CACHE_FILE
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, check_same_thread=False, timeout=10.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(_SCHEMA)
            self._db.commit()
        except (OSError, sqlite3.Error) as exc:
            raise ConfigError(f"cannot open the VLM cache {self.path}: {exc}") from exc
        self._lock = threading.Lock()

    def get(self, key: str) -> Entry | None:
        """The entry of `key`, or None."""
        with self._lock:
            row = self._db.execute(
                f"SELECT {_COLUMNS} FROM answers WHERE key = ?", (key,)
            ).fetchone()
        return None if row is None else _entry(row)

    def put(self, entry: Entry) -> None:
        """Store `entry` (an existing entry of the same key is kept: first answer wins)."""
        with self._lock:
            self._insert(entry)
            self._db.commit()

    def _insert(self, e: Entry) -> bool:
        cur = self._db.execute(
            f"INSERT OR IGNORE INTO answers ({_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (e.key, e.model, e.backend, e.text, e.input_tokens, e.output_tokens,
             e.provider_latency_s, e.created_unix_s, json.dumps(e.request, sort_keys=True)),
        )  # fmt: skip
        return cur.rowcount == 1

    def stats(self) -> dict[str, Any]:
        """Entry count, per-model counts, recorded tokens and the file's size."""
        with self._lock:
            n, tin, tout = self._db.execute(
                "SELECT COUNT(*), COALESCE(SUM(input_tokens), 0), "
                "COALESCE(SUM(output_tokens), 0) FROM answers"
            ).fetchone()
            per_model = dict(
                self._db.execute("SELECT model, COUNT(*) FROM answers GROUP BY model").fetchall()
            )
        return {
            "path": str(self.path),
            "entries": n,
            "per_model": per_model,
            "input_tokens": tin,
            "output_tokens": tout,
            "bytes": self.path.stat().st_size if self.path.exists() else 0,
        }

    def __len__(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM answers").fetchone()[0])

    def export_jsonl(self, path: Path) -> int:
        """Write every entry to `path`, one JSON object a line (text as base64); the count."""
        with self._lock:
            rows = self._db.execute(f"SELECT {_COLUMNS} FROM answers ORDER BY key").fetchall()
        with open(path, "w", encoding="utf-8") as f:
            for row in rows:
                e = _entry(row)
                line = {
                    "key": e.key, "model": e.model, "backend": e.backend,
                    "text_b64": base64.b64encode(e.text.encode("utf-8")).decode("ascii"),
                    "input_tokens": e.input_tokens, "output_tokens": e.output_tokens,
                    "provider_latency_s": e.provider_latency_s,
                    "created_unix_s": e.created_unix_s, "request": e.request,
                }  # fmt: skip
                f.write(json.dumps(line, sort_keys=True) + "\n")
        return len(rows)

    def import_jsonl(self, path: Path) -> tuple[int, int]:
        """Add the entries of an `export_jsonl` file; (added, already present).

        Every line is validated before any is stored.

        Raises:
            DecodeError: a line is not a valid entry (the error names line and field).
        """
        entries = []
        with open(path, encoding="utf-8") as f:
            for number, line in enumerate(f, start=1):
                if line.strip():
                    entries.append(_parse_line(line, f"{path}:{number}"))
        with self._lock:
            added = sum(self._insert(e) for e in entries)
            self._db.commit()
        return added, len(entries) - added

    def close(self) -> None:
        """Close the database."""
        with self._lock:
            self._db.close()


def _entry(row: tuple) -> Entry:
    return Entry(
        key=row[0], model=row[1], backend=row[2], text=row[3], input_tokens=row[4],
        output_tokens=row[5], provider_latency_s=row[6], created_unix_s=row[7],
        request=json.loads(row[8]),
    )  # fmt: skip


_LINE_FIELDS: dict[str, type | tuple[type, ...]] = {
    "key": str, "model": str, "backend": str, "text_b64": str, "input_tokens": int,
    "output_tokens": int, "provider_latency_s": (int, float), "created_unix_s": (int, float),
    "request": dict,
}  # fmt: skip


def _parse_line(line: str, where: str) -> Entry:
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as exc:
        raise DecodeError(f"{where}: not JSON: {exc}", field="<line>") from None
    if not isinstance(obj, dict):
        raise DecodeError(f"{where}: a line must be a JSON object", field="<line>")
    for name, kind in _LINE_FIELDS.items():
        value = obj.get(name)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise DecodeError(f"{where}: missing or of the wrong type", field=name)
    if not _HEX64.match(obj["key"]):
        raise DecodeError(f"{where}: not a SHA-256 hex digest", field="key")
    if obj["input_tokens"] < 0 or obj["output_tokens"] < 0:
        raise DecodeError(f"{where}: token counts must be >= 0", field="input_tokens")
    try:
        text = base64.b64decode(obj["text_b64"], validate=True).decode("utf-8")
    except (ValueError, UnicodeDecodeError) as exc:
        raise DecodeError(f"{where}: not base64 of UTF-8 text: {exc}", field="text_b64") from None
    return Entry(
        key=obj["key"], model=obj["model"], backend=obj["backend"], text=text,
        input_tokens=obj["input_tokens"], output_tokens=obj["output_tokens"],
        provider_latency_s=float(obj["provider_latency_s"]),
        created_unix_s=float(obj["created_unix_s"]), request=obj["request"],
    )  # fmt: skip


def now_unix_s() -> float:
    """The wall clock [s since the epoch], for `Entry.created_unix_s`."""
    return time.time()
