"""MessagePack codec for torc messages.

Wire format (readable by plain msgpack in any language):

* a message is a map ``{"type": "<name>", "v": <schema version>, <field>: <value>, ...}``;
* a nested struct is a map of its fields (its type is known from the parent's schema);
* a numpy array is a map ``{"dtype": "<f4", "shape": [h, w], "data": <bin>}`` with
  little-endian C-order bytes;
* enumerations are strings; optional fields are ``nil`` when absent;
* compressed (the requests of a bus made with ``compress=True``, and the replies to its
  queries, which ask for it: see `protocol.bus`): an array of at least
  `COMPRESS_MIN_BYTES` may travel as ``{"dtype", "shape", "zstd": <bin>}``, a
  Zstandard frame (its content size in the header) of the array's bytes, byte-shuffled
  when the item size is above 1 (every element's byte 0, then every element's byte 1, ...).
  A rendered RGB image shrinks about 8x, its depth about 5x, label images by hundreds
  (`benchmarks.compression_cost`).

Encoding and decoding run in msgspec. Decoding parses into a mirror of the message type
(`protocol.wire`), validates every field, returns arrays as views into the received bytes
and raises `DecodeError` naming the offending field path (``objects[2].points_world``).
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import typing
from typing import Any, TypeVar, dataclass_transform

import msgspec
import numpy as np
import zstandard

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


COMPRESS_MIN_BYTES = 1 << 16  # arrays this large or larger are compressed when asked [bytes]
ZSTD_LEVEL = 1  # Zstandard's fastest level: ~1.7 ms for a 640x480 RGB image here
_zstd = threading.local()  # one compressor per thread (a compressor is not thread-safe)


def shuffle_bytes(arr: np.ndarray) -> np.ndarray:
    """The bytes of C-contiguous `arr` with byte k of every element together, k = 0, 1, ..."""
    elements = arr.reshape(-1).view(np.uint8).reshape(-1, arr.dtype.itemsize)
    planes = np.empty((arr.dtype.itemsize, elements.shape[0]), np.uint8)
    for k in range(arr.dtype.itemsize):  # one byte column at a time: the fastest way here
        planes[k] = elements[:, k]
    return planes


def _compressed(arr: np.ndarray) -> bytes:
    compressor = getattr(_zstd, "compressor", None)
    if compressor is None:
        compressor = _zstd.compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    raw = shuffle_bytes(arr) if arr.dtype.itemsize > 1 else arr
    return compressor.compress(memoryview(raw.reshape(-1).view(np.uint8)))  # type: ignore[arg-type]


def _to_wire(value: Any, compress_min: int | None) -> Any:
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        if arr.dtype.byteorder == ">":
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        head = {"dtype": arr.dtype.str, "shape": list(arr.shape)}
        if compress_min is not None and arr.nbytes >= max(compress_min, 1):
            return {**head, "zstd": _compressed(arr)}
        data = memoryview(arr).cast("B") if arr.size else b""  # type: ignore[arg-type]  # no copy
        return {**head, "data": data}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: _to_wire(getattr(value, f.name), compress_min)
            for f in dataclasses.fields(value)
        }
    if isinstance(value, dict):
        return {k: _to_wire(v, compress_min) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_wire(v, compress_min) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


_ENCODER = msgspec.msgpack.Encoder()


def _body(msg: Any, compress_min: int | None) -> dict[str, Any]:
    """The wire map of a registered message: type tag, schema version, then its fields."""
    name = getattr(type(msg), "TYPE_NAME", None)
    if name is None:
        raise TypeError(f"{type(msg).__name__} is not a registered torc message")
    body = {"type": name, "v": type(msg).SCHEMA_VERSION}
    body.update(_to_wire(msg, compress_min))
    return body


def encode(msg: Any, compress_min: int | None = None) -> bytes:
    """Encode a registered message to MessagePack bytes (each array copied once, into them).

    `compress_min`: arrays of at least this many bytes go Zstandard-compressed (see the
    module docstring); None (default): none is.
    """
    return _ENCODER.encode(_body(msg, compress_min))


def encode_into(msg: Any, buffer: bytearray, compress_min: int | None = None) -> None:
    """Encode a registered message into `buffer`, resized to hold exactly its bytes.

    The same bytes as `encode`, written into memory the caller reuses: a large message
    (an observation) then costs one copy of its arrays into memory that is already
    mapped and warm, instead of into a fresh allocation.
    """
    _ENCODER.encode_into(_body(msg, compress_min), buffer)


def plain_arrays(tree: Any) -> Any:
    """A msgpack-decoded message tree with every compressed array map replaced by its
    plain ``{"dtype", "shape", "data"}`` form (for tools that read the wire maps).

    Raises:
        DecodeError: a compressed array is corrupt or does not hold its shape's bytes.
    """
    if isinstance(tree, dict):
        if "zstd" in tree and set(tree) == {"dtype", "shape", "zstd"}:
            try:
                arr = wire.decompress_array(tree["dtype"], tree["shape"], memoryview(tree["zstd"]))
            except wire.Bad as bad:
                raise DecodeError(bad.message, field="<array>") from None
            return {"dtype": tree["dtype"], "shape": tree["shape"], "data": arr.tobytes()}
        return {k: plain_arrays(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [plain_arrays(v) for v in tree]
    return tree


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
