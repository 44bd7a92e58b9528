"""MessagePack codec for torc messages.

Wire format (readable by plain msgpack in any language):

* a message is a map ``{"type": "<name>", "v": <schema version>, <field>: <value>, ...}``;
* a nested struct is a map of its fields (its type is known from the parent's schema);
* a numpy array is a map ``{"dtype": "<f4", "shape": [h, w], "data": <bin>}`` with
  little-endian C-order bytes;
* enumerations are strings; optional fields are ``nil`` when absent.

Encoding and decoding run in msgspec. Decoding parses into a mirror of the message type
(`protocol.wire`), validates every field, returns arrays as views into the received bytes
and raises `DecodeError` naming the offending field path (``objects[2].points_world``).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Any, TypeVar, dataclass_transform

import msgspec
import numpy as np

from protocol import wire
from protocol.errors import DecodeError

T = TypeVar("T")

REGISTRY: dict[str, type] = {}


@dataclass_transform(
    frozen_default=True, kw_only_default=True, field_specifiers=(dataclasses.field,)
)
def message(name: str, version: int = 1):
    """Class decorator: register a frozen dataclass as wire message `name` at `version`."""

    def wrap(cls: type[T]) -> type[T]:
        cls = dataclasses.dataclass(frozen=True, kw_only=True)(cls)
        if name in REGISTRY:
            raise TypeError(f"message name {name!r} registered twice")
        cls.TYPE_NAME = name  # type: ignore[attr-defined]
        cls.SCHEMA_VERSION = version  # type: ignore[attr-defined]
        REGISTRY[name] = cls
        return cls

    return wrap


@dataclass_transform(
    frozen_default=True, kw_only_default=True, field_specifiers=(dataclasses.field,)
)
def struct(cls: type[T]) -> type[T]:
    """Class decorator for nested structs (travel inside messages, no type tag)."""
    return dataclasses.dataclass(frozen=True, kw_only=True)(cls)


# ---------------------------------------------------------------- encoding


def _to_wire(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        if arr.dtype.byteorder == ">":
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        data = memoryview(arr).cast("B") if arr.size else b""  # type: ignore[arg-type]  # no copy
        return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": data}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _to_wire(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: _to_wire(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_wire(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


_ENCODER = msgspec.msgpack.Encoder()


def _body(msg: Any) -> dict[str, Any]:
    """The wire map of a registered message: type tag, schema version, then its fields."""
    name = getattr(type(msg), "TYPE_NAME", None)
    if name is None:
        raise TypeError(f"{type(msg).__name__} is not a registered torc message")
    body = {"type": name, "v": type(msg).SCHEMA_VERSION}
    body.update(_to_wire(msg))
    return body


def encode(msg: Any) -> bytes:
    """Encode a registered message to MessagePack bytes (each array copied once, into them)."""
    return _ENCODER.encode(_body(msg))


def encode_into(msg: Any, buffer: bytearray) -> None:
    """Encode a registered message into `buffer`, resized to hold exactly its bytes.

    The same bytes as `encode`, written into memory the caller reuses: a large message
    (an observation) then costs one copy of its arrays into memory that is already
    mapped and warm, instead of into a fresh allocation.
    """
    _ENCODER.encode_into(_body(msg), buffer)


# ---------------------------------------------------------------- decoding


class _Envelope(msgspec.Struct):
    type: Any = None
    v: Any = None


_ENVELOPE = msgspec.msgpack.Decoder(_Envelope)


@functools.cache
def _decoder(cls: Any) -> tuple[msgspec.msgpack.Decoder, wire.Mirror]:
    mirror = wire.mirror_of(cls)
    return msgspec.msgpack.Decoder(mirror.struct), mirror


def _validation_error(exc: msgspec.ValidationError) -> DecodeError:
    """msgspec's "<what> - at `$.a[0].b`" as a DecodeError with field ``a[0].b``."""
    text = str(exc)
    message, _, where = text.rpartition(" - at `")
    if not message:
        message, where = text, ""
    field = where.rstrip("`").removeprefix("$").removeprefix(".")
    if any(hint in message for hint in wire.NON_FINITE_HINTS):
        message = "number is NaN or inf"
    return DecodeError(message, field=field)


def decode(data: bytes, expected: type[T]) -> T:
    """Decode and validate MessagePack bytes as message type `expected`.

    Arrays in the result are read-only views into `data`, which they keep alive.

    Raises:
        DecodeError: the bytes are not msgpack, carry another type or schema version,
            or a field fails validation (the error names the field).
    """
    try:
        envelope = _ENVELOPE.decode(data)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"a message must be a map: {exc}", field="<root>") from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"not valid msgpack: {exc}", field="<root>") from None
    name = getattr(expected, "TYPE_NAME", None)
    if envelope.type != name:
        raise DecodeError(f"message type {envelope.type!r}, expected {name!r}", field="type")
    if envelope.v != expected.SCHEMA_VERSION:  # type: ignore[attr-defined]
        raise DecodeError(
            f"schema version {envelope.v!r}, this build reads {expected.SCHEMA_VERSION}",  # type: ignore[attr-defined]
            field="v",
        )
    decoder, mirror = _decoder(typing.cast(Any, expected))
    try:
        return mirror.convert(decoder.decode(data))
    except msgspec.ValidationError as exc:
        raise _validation_error(exc) from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"not valid msgpack: {exc}", field="<root>") from None
    except wire.Bad as bad:
        raise DecodeError(bad.message, field=bad.field() or expected.__name__) from None


def array(dtype: str | None = None, shape: tuple | None = None, optional: bool = False) -> Any:
    """Field spec for an array with an optional required dtype and shape (None = any size);
    `optional`: the field (typed ``np.ndarray | None``) defaults to None (nil on the wire)."""
    meta = {"dtype": dtype, "shape": shape}
    if optional:
        return dataclasses.field(default=None, metadata=meta)
    return dataclasses.field(metadata=meta)
