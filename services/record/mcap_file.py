"""The recording file: one episode's bus messages in MCAP, each as its msgpack bytes.

Layout (readable by any MCAP tool; `mcap info FILE` lists the channels):

* header profile ``torc``; a metadata record ``torc.recording`` at the start (format
  version, episode id, namespace, scene, policy, seed) and ``torc.recording.end`` at the
  close (records written, whether the episode's last record came);
* one schema per message type, named by the torc type name (``torc.SelectRequest``),
  self-describing (msgpack carries its field names; schema encoding "");
* one channel per (Zenoh key, message type, role), topic = the key, message encoding
  ``msgpack``, metadata ``role``: ``request``, ``reply``, ``error`` or ``publication``;
* one message per request, reply and publication: its bytes exactly as on the wire,
  log time = when it was sent (a reply: when it came) [ns since the Unix epoch], sequence =
  the index of its `BusRecord` (a request and its reply share it).
"""

from __future__ import annotations

import struct as _struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Literal

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from protocol import messages as m
from protocol.errors import ConfigError
from services.common.service import VERSION

MAGIC = b"\x89MCAP0\r\n"  # how every MCAP file begins
PROFILE = "torc"
INFO = "torc.recording"  # metadata name of the recording's description
END = "torc.recording.end"  # metadata name written when the file is closed
FORMAT = "1"  # version of this layout
ERROR_TYPE = "torc.ErrorReply"
Role = Literal["request", "reply", "error", "publication"]
_ROLE_ORDER = {"request": 0, "publication": 0, "reply": 1, "error": 1}


@dataclass(frozen=True)
class Recorded:
    """One message of a recording.

    Attributes:
        key: the Zenoh key it went to.
        type_name: its torc type name.
        role: request, reply, error (an `ErrorReply`) or publication.
        payload: its msgpack bytes as on the wire.
        time_ns: when it was sent (a reply: when it came) [ns since the Unix epoch].
        seq: index of the call or publication in the episode (a request and its reply
            share it).
    """

    key: str
    type_name: str
    role: Role
    payload: bytes
    time_ns: int
    seq: int


@dataclass(frozen=True)
class Recording:
    """A recording read back.

    Attributes:
        path: the file.
        info: the ``torc.recording`` metadata (episode_id, ns, scene, policy, seed, ...).
        messages: every message, by time (a reply after its request).
        end: the ``torc.recording.end`` metadata (records, complete).
    """

    path: Path
    info: dict[str, str]
    messages: tuple[Recorded, ...]
    end: dict[str, str] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Whether the file holds the episode to its end (its last record came)."""
        return self.end.get("complete") == "yes"

    def of_type(self, type_name: str, role: Role | None = None) -> list[Recorded]:
        """The messages of one type (and role), by time."""
        return [r for r in self.messages if r.type_name == type_name and role in (None, r.role)]

    def reply_to(self, request: Recorded) -> Recorded | None:
        """The reply (or error reply) to `request`; None when the call got none."""
        return next(
            (
                r
                for r in self.messages
                if r.seq == request.seq and r.role in ("reply", "error") and r.key == request.key
            ),
            None,
        )


class RecordingWriter:
    """Writes the `BusRecord`s of one episode to an MCAP file, in the order they come.

    Args:
        out: the file (created or replaced) or an open binary stream.
        info: what the recording is (episode_id, ns, scene, policy, seed, ...); stored
            as the ``torc.recording`` metadata.
        compression: of the MCAP chunks (zstd by default; "none" for the least CPU).
    """

    def __init__(
        self, out: Path | IO[bytes], info: dict[str, str], compression: str = "zstd"
    ) -> None:
        self._own = isinstance(out, Path)
        self._stream: IO[bytes] = out.open("wb") if isinstance(out, Path) else out
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(
            compression, CompressionType.NONE
        )
        self._mcap = Writer(self._stream, compression=kind)
        self._mcap.start(profile=PROFILE, library=f"torc {VERSION}")
        self._mcap.add_metadata(INFO, {"format": FORMAT, **info})
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str, Role], int] = {}
        self.records = 0
        self.last = False
        self._closed = False

    def _channel(self, key: str, type_name: str, role: Role) -> int:
        channel = self._channels.get((key, type_name, role))
        if channel is None:
            schema = self._schemas.get(type_name)
            if schema is None:
                schema = self._mcap.register_schema(type_name, SchemaEncoding.SelfDescribing, b"")
                self._schemas[type_name] = schema
            channel = self._mcap.register_channel(
                key, MessageEncoding.MessagePack, schema, {"role": role}
            )
            self._channels[(key, type_name, role)] = channel
        return channel

    def _message(self, key: str, type_name: str, role: Role, data: bytes, t_ns: int, seq: int):
        channel = self._channel(key, type_name, role)
        self._mcap.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)

    def add(self, record: m.BusRecord) -> None:
        """Write one record: a publication, or a call's request and (if any) its reply."""
        first: Role = "publication" if record.kind == "publication" else "request"
        self._message(
            record.key, record.request_type, first, record.request, record.sent_ns, record.seq
        )
        if record.kind == "call" and record.reply_type:
            role: Role = "error" if record.reply_type == ERROR_TYPE else "reply"
            self._message(
                record.key, record.reply_type, role, record.reply, record.replied_ns, record.seq
            )
        self.records += 1
        self.last = self.last or record.last

    def close(self) -> None:
        """Write the ``torc.recording.end`` metadata and the MCAP summary; close the file."""
        if self._closed:
            return
        self._closed = True
        self._mcap.add_metadata(
            END, {"records": str(self.records), "complete": "yes" if self.last else "no"}
        )
        self._mcap.finish()
        if self._own:
            self._stream.close()


def read_recording(path: Path) -> Recording:
    """Read a recording written by `RecordingWriter`.

    Raises:
        ConfigError: the file is missing, not MCAP, not a torc recording (or of another
            format version), or truncated or corrupt (the message says which).
    """
    if not path.is_file():
        raise ConfigError(f"no recording at {path}")
    with path.open("rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise ConfigError(
                f"{path} is not an MCAP file (it does not begin with the MCAP magic bytes), "
                "so not a torc recording",
            )
        stream.seek(0)
        return _read(path, stream)


def _read(path: Path, stream: IO[bytes]) -> Recording:
    info: dict[str, str] | None = None
    end: dict[str, str] = {}
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, Role]] = {}
    messages: list[Recorded] = []
    footer = False
    try:
        for record in _records(stream):
            if isinstance(record, Header) and record.profile != PROFILE:
                raise ConfigError(
                    f"{path} is an MCAP file but not a torc recording "
                    f"(profile {record.profile!r}, written by {record.library!r})",
                )
            if isinstance(record, Metadata) and record.name == INFO:
                info = dict(record.metadata)
            elif isinstance(record, Metadata) and record.name == END:
                end = dict(record.metadata)
            elif isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                role = record.metadata.get("role", "")
                if role not in _ROLE_ORDER:
                    raise ConfigError(
                        f"{path} is corrupt: channel {record.topic} has role {role!r}"
                    )
                channels[record.id] = (record.topic, schemas.get(record.schema_id, ""), role)  # type: ignore[assignment]  # checked just above
            elif isinstance(record, Message):
                key, type_name, role = channels[record.channel_id]
                messages.append(
                    Recorded(key, type_name, role, record.data, record.log_time, record.sequence)
                )
            elif isinstance(record, Footer):
                footer = True
    except ConfigError:
        raise
    except (EndOfFile, _struct.error):
        raise ConfigError(
            f"{path} is truncated: it ends within a record after {len(messages)} messages "
            "(the recorder did not finish it)",
        ) from None
    except (McapError, CRCValidationError, KeyError, ValueError) as exc:
        raise ConfigError(f"{path} is corrupt: {exc}") from None
    if info is None:
        raise ConfigError(f"{path} is not a torc recording (no {INFO} metadata)")
    if info.get("format") != FORMAT:
        raise ConfigError(
            f"{path} is a torc recording of format {info.get('format')!r}; this build "
            f"reads format {FORMAT}",
        )
    if not footer:
        raise ConfigError(
            f"{path} is truncated: it ends after {len(messages)} messages without the MCAP "
            "footer (the recorder did not close it)",
        )
    messages.sort(key=lambda r: (r.time_ns, r.seq, _ROLE_ORDER[r.role]))
    return Recording(path=path, info=info, messages=tuple(messages), end=end)


def _records(stream: IO[bytes]) -> Iterator[object]:
    """Every MCAP record of `stream`, chunks opened, CRCs checked."""
    return StreamReader(stream, validate_crcs=True).records
