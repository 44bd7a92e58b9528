"""The answer cache: its key, persistence, and JSONL export/import."""

from __future__ import annotations

import json

import pytest

from protocol.errors import DecodeError
from protocol.messages.vlm import VlmImage
from services.vlm_gateway.cache import AnswerCache, Entry, cache_key, request_summary

IMG = [VlmImage(media_type="image/png", data=b"abc")]


def _key(**change) -> str:
    fields = dict(model="m", system="s", user="u", images=IMG, schema={"type": "object"},
                  temperature=0.0)  # fmt: skip
    fields.update(change)
    return cache_key(request_summary(**fields))


def _entry(key: str, text: str = '{"a": "ü"}') -> Entry:
    return Entry(key=key, model="m", backend="gemini", text=text, input_tokens=5,
                 output_tokens=2, provider_latency_s=0.5, created_unix_s=1.0,
                 request={"user": "u"})  # fmt: skip


def test_key_covers_what_decides_the_answer():
    """Model, texts, image bytes, schema and temperature each change the key."""
    base = _key()
    changed = [
        _key(model="n"), _key(system="t"), _key(user="v"),
        _key(images=[VlmImage(media_type="image/png", data=b"abd")]),
        _key(schema=None), _key(temperature=0.5),
    ]  # fmt: skip
    assert base == _key() and base not in changed and len(set(changed)) == len(changed)


def test_export_import_round_trip(tmp_path):
    """Exported entries import into an empty cache unchanged; a second import adds none."""
    src = AnswerCache(tmp_path / "a")
    src.put(_entry("1" * 64))
    src.put(_entry("2" * 64, text="line\nbreak"))
    assert src.export_jsonl(tmp_path / "x.jsonl") == 2
    dst = AnswerCache(tmp_path / "b")
    assert dst.import_jsonl(tmp_path / "x.jsonl") == (2, 0)
    assert dst.import_jsonl(tmp_path / "x.jsonl") == (0, 2)
    assert dst.get("2" * 64) == _entry("2" * 64, text="line\nbreak")
    assert dst.stats()["entries"] == 2


def test_import_refuses_a_bad_line_before_storing_any(tmp_path):
    """A line with a bad key fails the import, naming file, line and field, storing nothing."""
    good = AnswerCache(tmp_path / "a")
    good.put(_entry("1" * 64))
    good.export_jsonl(tmp_path / "x.jsonl")
    line = json.loads((tmp_path / "x.jsonl").read_text())
    line["key"] = "not-hex"
    (tmp_path / "x.jsonl").write_text((tmp_path / "x.jsonl").read_text() + json.dumps(line) + "\n")
    dst = AnswerCache(tmp_path / "b")
    with pytest.raises(DecodeError) as err:
        dst.import_jsonl(tmp_path / "x.jsonl")
    assert (err.value.field, "x.jsonl:2" in err.value.message, len(dst)) == ("key", True, 0)
