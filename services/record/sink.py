"""The client's side of recording: the record topic into one MCAP file per episode.

A client subscribes (`RecordTopic`) before it sends an `EpisodeRequest` with `record` set,
opens a file for that episode's id (`RecordTopic.recording`), and after the planner's
reply waits for the episode's last record (`EpisodeFile.wait_last`). Each file is written
by a thread of its own: the Zenoh callback only queues a record, so writing and
compressing never hold up the bus.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol import keys as K
from protocol import messages as m
from protocol.errors import ConfigError
from services.record.mcap_file import RecordingWriter

LAST_RECORD_WAIT_S = 10.0  # how long the last record may trail the planner's reply [s]


def info_of(request: m.EpisodeRequest, ns: str) -> dict[str, str]:
    """The ``torc.recording`` metadata of the recording of `request` in cell `ns`."""
    return {
        "episode_id": request.episode_id,
        "ns": ns,
        "scene": request.scene,
        "policy": request.policy,
        "seed": str(request.seed),
        "max_picks": str(request.max_picks),
    }


@dataclass(frozen=True)
class Written:
    """What an `EpisodeFile` wrote.

    Attributes:
        path: the file.
        records: `BusRecord`s written.
        complete: the episode's last record came (the file holds the whole episode).
        lost: indices of records that never came (gaps in the sequence).
        size_bytes: the file's size [bytes].
    """

    path: Path
    records: int
    complete: bool
    lost: tuple[int, ...]
    size_bytes: int

    def line(self) -> str:
        """One line for the user: where, how much, whether it is whole."""
        whole = "" if self.complete else " (incomplete: the episode's end did not come)"
        lost = f"; {len(self.lost)} records lost" if self.lost else ""
        return (
            f"recorded {self.records} calls and publications to {self.path} "
            f"({self.size_bytes / 1e6:.1f} MB){lost}{whole}"
        )


class EpisodeFile:
    """One episode's records, written to `path` by a thread of its own as they come.

    Args:
        path: the MCAP file (created or replaced; its folder is created).
        info: the recording's metadata (`info_of`).
        compression: of the MCAP chunks ("zstd", "lz4" or "none").

    Raises:
        ConfigError: the file cannot be created.
    """

    def __init__(self, path: Path, info: dict[str, str], compression: str = "zstd") -> None:
        self.path = path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = RecordingWriter(path, info, compression)
        except OSError as exc:
            raise ConfigError(f"cannot write the recording {path}: {exc}") from None
        self._queue: queue.Queue[m.BusRecord | None] = queue.Queue()
        self._last = threading.Event()
        self._next_seq = 0
        self._lost: list[int] = []
        self._error: OSError | None = None
        self._written: Written | None = None
        self._thread = threading.Thread(target=self._write, name=f"record-{path.name}")
        self._thread.start()

    def put(self, record: m.BusRecord) -> None:
        """Queue `record` for writing (called from the bus's subscriber thread)."""
        self._queue.put(record)

    def _write(self) -> None:
        while (record := self._queue.get()) is not None:
            self._lost.extend(range(self._next_seq, record.seq))
            self._next_seq = max(self._next_seq, record.seq + 1)
            if self._error is None:
                try:
                    self._writer.add(record)
                except OSError as exc:  # disk full, file removed: reported by `close`
                    self._error = exc
            if record.last:
                self._last.set()

    def wait_last(self, timeout_s: float = LAST_RECORD_WAIT_S) -> bool:
        """Wait until the episode's last record is written; False after `timeout_s` [s]."""
        return self._last.wait(timeout_s)

    def close(self) -> Written:
        """Write what is queued, close the file and say what it holds.

        Raises:
            ConfigError: the file could not be written.
        """
        if self._written is None:
            self._queue.put(None)
            self._thread.join()
            try:
                self._writer.close()
            except OSError as exc:
                self._error = self._error or exc
            if self._error is not None:
                raise ConfigError(f"could not write the recording {self.path}: {self._error}")
            self._written = Written(
                path=self.path,
                records=self._writer.records,
                complete=self._writer.last,
                lost=tuple(self._lost),
                size_bytes=self.path.stat().st_size,
            )
        return self._written


class RecordTopic:
    """The record topics of some cells, each record handed to the file of its episode.

    Subscribes once, when made; records of episodes with no open file (another client's)
    are dropped.

    Args:
        bus: the client's bus (anything with `subscribe`).
        namespaces: the cells whose record topics to follow.
    """

    def __init__(self, bus: Any, namespaces: Iterable[str]) -> None:
        self._files: dict[str, EpisodeFile] = {}
        self._lock = threading.Lock()
        self._bus = bus
        for ns in namespaces:
            self.follow(ns)

    def follow(self, ns: str) -> None:
        """Also follow cell `ns`'s record topic (a cell that joined later)."""
        self._bus.subscribe(K.Keys(ns).record(), m.BusRecord, self._on_record)

    def _on_record(self, record: m.BusRecord) -> None:
        with self._lock:
            file = self._files.get(record.episode_id)
        if file is not None:
            file.put(record)

    @contextlib.contextmanager
    def recording(
        self, episode_id: str, path: Path, info: dict[str, str], compression: str = "zstd"
    ) -> Iterator[EpisodeFile]:
        """Write the records of `episode_id` to `path` within the block; closed at its end
        (call `EpisodeFile.close` after the block for what it holds)."""
        file = EpisodeFile(path, info, compression)
        with self._lock:
            self._files[episode_id] = file
        try:
            yield file
        except BaseException:
            if file.close().records == 0:  # refused before it began: leave no empty file
                path.unlink(missing_ok=True)
            raise
        finally:
            with self._lock:
                self._files.pop(episode_id, None)
            file.close()


@contextlib.contextmanager
def record_episode(
    bus: Any, ns: str, request: m.EpisodeRequest, path: Path | None
) -> Iterator[EpisodeFile | None]:
    """Within the block, record `request`'s episode in cell `ns` to `path` (nothing when
    `path` is None); the request must have `record` set. Yields the file (None without
    `path`); `EpisodeFile.close` after the block says what it holds."""
    if path is None:
        yield None
        return
    with RecordTopic(bus, [ns]).recording(request.episode_id, path, info_of(request, ns)) as f:
        yield f
