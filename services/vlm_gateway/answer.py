"""JSON schemas of requests and the check of answers against them (jsonschema, Draft 2020-12).

A model asked for JSON may wrap it in a Markdown code fence; the fence is removed, nothing
else is repaired: an answer that is not JSON, or JSON off the schema, is a `VlmBadAnswer`
that says what was wrong.
"""

from __future__ import annotations

import json
from typing import Any

import jsonschema
from jsonschema.exceptions import SchemaError

from protocol.errors import InvalidRequest, VlmBadAnswer

TEXT_EVIDENCE_CHARS = 500  # how much of a bad answer its error carries


def parse_schema(text: str) -> dict[str, Any] | None:
    """The request's `response_schema` parsed and checked; None for "" (free text).

    Raises:
        InvalidRequest: not JSON, not an object, or not a valid JSON schema.
    """
    if not text:
        return None
    try:
        schema = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidRequest(
            f"response_schema is not JSON: {exc}", field="response_schema"
        ) from None
    if not isinstance(schema, dict):
        raise InvalidRequest("response_schema must be a JSON object", field="response_schema")
    try:
        jsonschema.Draft202012Validator.check_schema(schema)
    except SchemaError as exc:
        raise InvalidRequest(
            f"response_schema is not a valid JSON schema: {exc.message}",
            field="response_schema", where=list(map(str, exc.path)),
        ) from None  # fmt: skip
    return schema


def _unfenced(text: str) -> str:
    body = text.strip()
    if body.startswith("```") and body.endswith("```") and len(body) >= 6:
        body = body[3:-3]
        first, _, rest = body.partition("\n")
        body = rest if first.strip().lower() in ("json", "") else body
    return body.strip()


def checked_json(text: str, schema: dict[str, Any] | None) -> str:
    """The answer as canonical JSON text after validation; "" when there is no schema.

    Raises:
        VlmBadAnswer: the answer is not JSON, or breaks the schema (the first violation,
            its JSON path and the answer's start in the evidence).
    """
    if schema is None:
        return ""
    evidence = {"text": text[:TEXT_EVIDENCE_CHARS]}
    try:
        value = json.loads(_unfenced(text))
    except json.JSONDecodeError as exc:
        raise VlmBadAnswer(
            f"the answer is not JSON: {exc}", problem="not_json", **evidence
        ) from None
    error = jsonschema.exceptions.best_match(
        jsonschema.Draft202012Validator(schema).iter_errors(value)
    )
    if error is not None:
        path = "$" + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.path)
        raise VlmBadAnswer(
            f"the answer breaks the schema at {path}: {error.message}",
            problem="off_schema", path=path, **evidence,
        )  # fmt: skip
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
