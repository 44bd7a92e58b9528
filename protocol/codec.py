"""MessagePack codec for torc messages.

Wire format (readable by plain msgpack in any language):

* a message is a map ``{"type": "<name>", "v": <schema version>, <field>: <value>, ...}``;
* a nested struct is a map of its fields (its type is known from the parent's schema);
* a numpy array is a map ``{"dtype": "<f4", "shape": [h, w], "data": <bin>}`` with
  little-endian C-order bytes;
* enumerations are strings; optional fields are ``nil`` when absent.

Decoding walks the dataclass type hints, validates every field and raises
`DecodeError` naming the offending field path (``objects[2].points_world``).
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, Literal, TypeVar, Union, dataclass_transform, get_args, get_origin

import msgpack
import numpy as np

from protocol.errors import DecodeError

T = TypeVar("T")

_ALLOWED_DTYPES = frozenset(
    ["|b1", "|u1", "|i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f2", "<f4", "<f8"]
)
_MAX_ARRAY_BYTES = 1 << 30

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


def encode(msg: Any) -> bytes:
    """Encode a registered message to MessagePack bytes."""
    name = getattr(type(msg), "TYPE_NAME", None)
    if name is None:
        raise TypeError(f"{type(msg).__name__} is not a registered torc message")
    body = {"type": name, "v": type(msg).SCHEMA_VERSION}
    body.update(_to_wire(msg))
    return msgpack.packb(body, use_bin_type=True)


# ---------------------------------------------------------------- decoding


@functools.cache
def _hints(cls: Any) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _array_spec(meta: typing.Mapping[str, Any]) -> tuple[str | None, tuple | None]:
    return meta.get("dtype"), meta.get("shape")


def _decode_array(raw: Any, path: str, meta: typing.Mapping[str, Any]) -> np.ndarray:
    if not isinstance(raw, dict) or set(raw) != {"dtype", "shape", "data"}:
        raise DecodeError("expected an array map {dtype, shape, data}", field=path)
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    if dtype not in _ALLOWED_DTYPES:
        raise DecodeError(
            f"dtype {dtype!r} not allowed", field=path, allowed=sorted(_ALLOWED_DTYPES)
        )
    if not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape):
        raise DecodeError(f"bad shape {shape!r}", field=path)
    if not isinstance(data, bytes):
        raise DecodeError("data must be bytes", field=path)
    want_dtype, want_shape = _array_spec(meta)
    if want_dtype is not None and np.dtype(dtype) != np.dtype(want_dtype):
        raise DecodeError(f"dtype {dtype} where {np.dtype(want_dtype).str} is required", field=path)
    if want_shape is not None and (
        len(shape) != len(want_shape)
        or any(w is not None and w != s for w, s in zip(want_shape, shape, strict=False))
    ):
        raise DecodeError(f"shape {shape} does not match {list(want_shape)}", field=path)
    nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    if nbytes != len(data) or nbytes > _MAX_ARRAY_BYTES:
        raise DecodeError(f"{len(data)} bytes of data for shape {shape} {dtype}", field=path)
    arr = np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape)
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise DecodeError("array contains NaN or inf", field=path)
    return arr


def _decode(raw: Any, tp: Any, path: str, meta: typing.Mapping[str, Any]) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return raw
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if raw is None:
            if type(None) in args:
                return None
            raise DecodeError("required value is missing (nil)", field=path)
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported union {tp} at {path}")
        return _decode(raw, inner[0], path, meta)
    if origin is Literal:
        choices = get_args(tp)
        if raw not in choices:
            raise DecodeError(f"{raw!r} is not one of {list(choices)}", field=path)
        return raw
    if tp is np.ndarray:
        return _decode_array(raw, path, meta)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _decode_struct(raw, tp, path)
    if origin is list:
        if not isinstance(raw, list):
            raise DecodeError(f"expected a list, got {type(raw).__name__}", field=path)
        (item,) = get_args(tp)
        return [_decode(v, item, f"{path}[{i}]", {}) for i, v in enumerate(raw)]
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(raw, list):
            raise DecodeError(f"expected a list, got {type(raw).__name__}", field=path)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(v, args[0], f"{path}[{i}]", {}) for i, v in enumerate(raw))
        if len(raw) != len(args):
            raise DecodeError(f"expected {len(args)} items, got {len(raw)}", field=path)
        return tuple(
            _decode(v, a, f"{path}[{i}]", {})
            for i, (v, a) in enumerate(zip(raw, args, strict=True))
        )
    if origin is dict:
        kt, vt = get_args(tp)
        if not isinstance(raw, dict):
            raise DecodeError(f"expected a map, got {type(raw).__name__}", field=path)
        return {
            _decode(k, kt, f"{path}.<key>", {}): _decode(v, vt, f"{path}[{k!r}]", {})
            for k, v in raw.items()
        }
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise DecodeError(f"expected a number, got {type(raw).__name__}", field=path)
        value = float(raw)
        if value != value or value in (float("inf"), float("-inf")):
            raise DecodeError("number is NaN or inf", field=path)
        return value
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise DecodeError(f"expected an integer, got {type(raw).__name__}", field=path)
        return raw
    if tp in (str, bool, bytes):
        if not isinstance(raw, tp) or (tp is not bool and isinstance(raw, bool)):
            raise DecodeError(f"expected {tp.__name__}, got {type(raw).__name__}", field=path)
        return raw
    raise TypeError(f"unsupported field type {tp} at {path}")


def _decode_struct(raw: Any, cls: Any, path: str) -> Any:
    if not isinstance(raw, dict):
        raise DecodeError(f"expected a map for {cls.__name__}", field=path or "<root>")
    hints = _hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        fpath = f"{path}.{f.name}" if path else f.name
        if f.name not in raw:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise DecodeError("required field is missing", field=fpath)
        values[f.name] = _decode(raw[f.name], hints[f.name], fpath, f.metadata)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise DecodeError(str(exc), field=path or cls.__name__) from exc


def decode(data: bytes, expected: type[T]) -> T:
    """Decode and validate MessagePack bytes as message type `expected`.

    Raises:
        DecodeError: the bytes are not msgpack, carry another type or schema version,
            or a field fails validation (the error names the field).
    """
    try:
        raw = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated exception types
        raise DecodeError(f"not valid msgpack: {exc}", field="<root>") from exc
    if not isinstance(raw, dict):
        raise DecodeError("a message must be a map", field="<root>")
    name = getattr(expected, "TYPE_NAME", None)
    if raw.get("type") != name:
        raise DecodeError(f"message type {raw.get('type')!r}, expected {name!r}", field="type")
    if raw.get("v") != expected.SCHEMA_VERSION:  # type: ignore[attr-defined]
        raise DecodeError(
            f"schema version {raw.get('v')!r}, this build reads {expected.SCHEMA_VERSION}",  # type: ignore[attr-defined]
            field="v",
        )
    body = {k: v for k, v in raw.items() if k not in ("type", "v")}
    return _decode_struct(body, expected, "")


def array(dtype: str | None = None, shape: tuple | None = None) -> Any:
    """Field spec for an array with an optional required dtype and shape (None = any size)."""
    return dataclasses.field(metadata={"dtype": dtype, "shape": shape})
