"""Wire schemas: a msgspec mirror of every message type, and the way back to the dataclass.

`protocol.codec` decodes in two passes. msgspec parses the MessagePack bytes straight into
a mirror of the message (a `msgspec.Struct` per dataclass, built from its type hints) and
checks every scalar in C: types, enum strings, tuple lengths, finite floats. Array fields
mirror as `ArrayWire`, whose `data` is a `memoryview` into the received bytes, so no array
is copied. The second pass (`Mirror.convert`) turns the mirror into the dataclass: arrays
become NumPy views after their dtype, shape and size checks, nested structs are built,
and the dataclasses' own invariants (`__post_init__`) run.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
import types
import typing
from collections.abc import Callable
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import msgspec
import numpy as np
import zstandard

ALLOWED_DTYPES = frozenset(
    ["|b1", "|u1", "|i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f2", "<f4", "<f8"]
)
MAX_ARRAY_BYTES = 1 << 30
MAX_ARRAY_NDIM = 32  # NumPy's own limit is 64; no torc array has more than 4 axes
_FLOAT_MAX = 1.7976931348623157e308
# NaN fails both bounds and inf fails one, so msgspec rejects both (see `codec._message`).
FiniteFloat = Annotated[float, msgspec.Meta(ge=-_FLOAT_MAX, le=_FLOAT_MAX)]
NON_FINITE_HINTS = (f">= {-_FLOAT_MAX}", f"<= {_FLOAT_MAX}")  # in msgspec's messages


class ArrayWire(msgspec.Struct, forbid_unknown_fields=True):
    """An array on the wire: dtype string, shape, and either its little-endian C-order
    bytes (`data`, a view) or a Zstandard frame of them, byte-shuffled (`zstd`)."""

    dtype: str
    shape: list[Annotated[int, msgspec.Meta(ge=0)]]
    data: memoryview | msgspec.UnsetType = msgspec.UNSET
    zstd: memoryview | msgspec.UnsetType = msgspec.UNSET


class Bad(Exception):
    """A field failed conversion; `path` grows outward as the error climbs the tree."""

    def __init__(self, message: str, path: list[str] | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.path = path or []

    def field(self) -> str:
        """The dotted path from the message root, e.g. ``segments[0].times_s``."""
        out = ""
        for part in reversed(self.path):
            out += part if part.startswith("[") or not out else f".{part}"
        return out


Convert = Callable[[Any], Any]


def _identity(value: Any) -> Any:
    return value


_DTYPES = {name: np.dtype(name) for name in ALLOWED_DTYPES}  # parsed once, not per array
_unzstd = threading.local()  # one decompressor per thread (not thread-safe)


def _checked_size(dtype: str, shape: list[int]) -> tuple[np.dtype, int]:
    """(dtype, byte count) of an array header; raises `Bad` for a dtype not allowed or a
    size over `MAX_ARRAY_BYTES`."""
    dt = _DTYPES.get(dtype)
    if dt is None:
        raise Bad(f"dtype {dtype!r} not allowed (allowed: {sorted(ALLOWED_DTYPES)})")
    if len(shape) > MAX_ARRAY_NDIM:
        raise Bad(f"{len(shape)} axes, at most {MAX_ARRAY_NDIM} allowed")
    if any(s > MAX_ARRAY_BYTES for s in shape):  # even beside a 0-length axis
        raise Bad(f"shape {shape} has an axis longer than {MAX_ARRAY_BYTES}")
    # Python ints: a NumPy product wraps around ([2**32, 2**32] would give 0 bytes).
    nbytes = math.prod(shape) * dt.itemsize
    if nbytes > MAX_ARRAY_BYTES:
        raise Bad(f"shape {shape} {dtype} is {nbytes} bytes, over {MAX_ARRAY_BYTES}")
    return dt, nbytes


def decompress_array(dtype: str, shape: list[int], frame: memoryview) -> np.ndarray:
    """The read-only array that a compressed array map holds (`protocol.codec`'s format).

    The frame must declare exactly the shape's byte count as its content size, so nothing
    larger than the array is ever allocated (a frame that claims less or more, or none, is
    refused before decompressing).

    Raises:
        Bad: dtype or size not allowed, a frame of another size, or corrupt data.
    """
    dt, nbytes = _checked_size(dtype, shape)
    try:
        declared = zstandard.frame_content_size(frame)
    except zstandard.ZstdError as exc:
        raise Bad(f"zstd data is not a Zstandard frame: {exc}") from None
    if declared != nbytes:
        said = "no size" if declared < 0 else f"{declared} bytes"
        raise Bad(f"zstd frame declares {said}; shape {shape} {dtype} is {nbytes} bytes")
    decompressor = getattr(_unzstd, "d", None)
    if decompressor is None:
        decompressor = _unzstd.d = zstandard.ZstdDecompressor()
    try:
        raw = decompressor.decompress(frame, max_output_size=nbytes)
    except zstandard.ZstdError as exc:
        raise Bad(f"zstd data is corrupt: {exc}") from None
    if len(raw) != nbytes:
        raise Bad(f"zstd data holds {len(raw)} bytes; shape {shape} {dtype} is {nbytes}")
    planes = np.frombuffer(raw, np.uint8)
    if dt.itemsize == 1:
        arr = planes.view(dt).reshape(shape)
    else:  # undo the byte shuffle: plane k holds every element's byte k
        rows = planes.reshape(dt.itemsize, -1)
        elements = np.empty((rows.shape[1], dt.itemsize), np.uint8)
        for k in range(dt.itemsize):  # one byte column at a time: the fastest way here
            elements[:, k] = rows[k]
        arr = elements.view(dt).reshape(shape)
    arr.flags.writeable = False
    return arr


def _array(meta: typing.Mapping[str, Any]) -> Convert:
    """Converter of an `ArrayWire` into a read-only NumPy view, checked against `meta`."""
    want_dtype = np.dtype(meta["dtype"]) if meta.get("dtype") else None
    want_shape = meta.get("shape")
    fixed_axes = [(i, w) for i, w in enumerate(want_shape or ()) if w is not None]

    def convert(raw: ArrayWire) -> np.ndarray:
        dtype, shape, data = raw.dtype, raw.shape, raw.data
        dt, nbytes = _checked_size(dtype, shape)
        if want_dtype is not None and dt != want_dtype:
            raise Bad(f"dtype {dtype} where {want_dtype.str} is required")
        if want_shape is not None and (
            len(shape) != len(want_shape) or any(shape[i] != w for i, w in fixed_axes)
        ):
            raise Bad(f"shape {shape} does not match {list(want_shape)}")
        if (data is msgspec.UNSET) == (raw.zstd is msgspec.UNSET):
            raise Bad("an array carries exactly one of 'data' and 'zstd'")
        if isinstance(raw.zstd, memoryview):
            arr = decompress_array(dtype, shape, raw.zstd)
        else:
            assert isinstance(data, memoryview)
            if nbytes != data.nbytes:
                raise Bad(f"{data.nbytes} bytes of data for shape {shape} {dtype}")
            arr = np.frombuffer(data, dtype=dt).reshape(shape)
        if dt.kind == "f" and not np.isfinite(arr).all():
            raise Bad("array contains NaN or inf")
        return arr

    return convert


def _each(convert: Convert) -> Convert:
    def each(items: list) -> list:
        out = []
        for i, item in enumerate(items):
            try:
                out.append(convert(item))
            except Bad as bad:
                bad.path.append(f"[{i}]")
                raise
        return out

    return each


def _values(convert: Convert) -> Convert:
    def values(mapping: dict) -> dict:
        out = {}
        for key, item in mapping.items():
            try:
                out[key] = convert(item)
            except Bad as bad:
                bad.path.append(f"[{key!r}]")
                raise
        return out

    return values


def _optional(convert: Convert) -> Convert:
    return lambda value: None if value is None else convert(value)


@dataclasses.dataclass(frozen=True)
class Mirror:
    """The wire schema of one dataclass and its converter back."""

    cls: type
    struct: type  # the msgspec.Struct that the bytes decode into
    converters: tuple[tuple[str, Convert], ...]  # fields needing more than a copy
    plain: tuple[str, ...]  # fields taken as msgspec decoded them

    def convert(self, raw: Any) -> Any:
        """The dataclass of a decoded mirror; raises `Bad` naming the field."""
        values = {}
        for name in self.plain:
            value = getattr(raw, name)
            if value is not msgspec.UNSET:
                values[name] = value
        for name, convert in self.converters:
            value = getattr(raw, name)
            if value is msgspec.UNSET:
                continue
            try:
                values[name] = convert(value)
            except Bad as bad:
                bad.path.append(name)
                raise
        try:
            return self.cls(**values)
        except (TypeError, ValueError) as exc:
            raise Bad(str(exc)) from exc


def _field(tp: Any, meta: typing.Mapping[str, Any]) -> tuple[Any, Convert | None]:
    """(mirror type, converter or None when msgspec's value is already the final one)."""
    if tp is Any:
        return Any, None
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        inner = [a for a in get_args(tp) if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported union {tp}")
        wire, convert = _field(inner[0], meta)
        allows_none = type(None) in get_args(tp)
        wire = (wire | None) if allows_none else wire
        return wire, (_optional(convert) if convert and allows_none else convert)
    if origin is Literal:
        return tp, None
    if tp is np.ndarray:
        return ArrayWire, _array(meta)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        mirror = mirror_of(tp)
        return mirror.struct, mirror.convert
    if origin is list:
        wire, convert = _field(get_args(tp)[0], {})
        return list[wire], (_each(convert) if convert else None)  # type: ignore[valid-type]
    if origin is tuple:
        parts = [_field(a, {}) if a is not Ellipsis else (Ellipsis, None) for a in get_args(tp)]
        if any(c is not None for _, c in parts):
            raise TypeError(f"tuples of arrays or structs are not supported: {tp}")
        return tuple[tuple(w for w, _ in parts)], None  # type: ignore[misc]
    if origin is dict:
        key_type, value_type = get_args(tp)
        key_wire, key_convert = _field(key_type, {})
        wire, convert = _field(value_type, {})
        if key_convert is not None:
            raise TypeError(f"unsupported dict key type {key_type}")
        return dict[key_wire, wire], (_values(convert) if convert else None)  # type: ignore[valid-type]
    if tp is float:
        return FiniteFloat, None
    if tp in (int, str, bool, bytes):
        return tp, None
    raise TypeError(f"unsupported field type {tp}")


@functools.cache
def mirror_of(cls: type) -> Mirror:
    """The (cached) wire mirror of dataclass `cls`."""
    hints = typing.get_type_hints(cls)
    fields: list[tuple[str, Any] | tuple[str, Any, Any]] = []
    converters, plain = [], []
    for f in dataclasses.fields(cls):
        wire, convert = _field(hints[f.name], f.metadata)
        has_default = f.default is not dataclasses.MISSING or (
            f.default_factory is not dataclasses.MISSING
        )
        if has_default:
            fields.append((f.name, wire | msgspec.UnsetType, msgspec.UNSET))
        else:
            fields.append((f.name, wire))
        if convert is None:
            plain.append(f.name)
        else:
            converters.append((f.name, convert))
    struct = msgspec.defstruct(f"{cls.__name__}Wire", fields, kw_only=True)
    return Mirror(cls, struct, tuple(converters), tuple(plain))
