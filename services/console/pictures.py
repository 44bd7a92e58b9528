"""The console's step pictures, kept in files of a private temporary folder up to a byte
budget, the oldest going first: the history stays long without the console's memory
growing with it (a 640x480 step picture is about 160 kB).

The folder is made under the system's temporary folder (``TMPDIR`` when set) and removed
when the store is closed or collected. Its name carries the process id, so that a new store
removes the folders of consoles that were killed before they could (`_remove_orphans`).
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import threading
import weakref
from collections import OrderedDict
from collections.abc import Hashable
from pathlib import Path

PREFIX = "torc-console-"

log = logging.getLogger("torc.console")


class PictureStore:
    """Pictures by key, in files, at most `max_bytes` of them (always the newest one).

    Args:
        max_bytes: the pictures' total size kept [bytes].
        root: folder to make the store's own folder in (None = the temporary folder).
    """

    def __init__(self, max_bytes: int, root: Path | None = None) -> None:
        if max_bytes < 1:
            raise ValueError(f"max_bytes must be >= 1, got {max_bytes}")
        self.max_bytes = max_bytes
        _remove_orphans(Path(root) if root is not None else Path(tempfile.gettempdir()))
        self.folder = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-", dir=root))
        self._remove = weakref.finalize(self, shutil.rmtree, self.folder, True)
        self._lock = threading.Lock()
        self._files: OrderedDict[Hashable, tuple[Path, int]] = OrderedDict()
        self._bytes = 0
        self._written = 0  # file names are a counter: a replaced picture gets a new file
        self._closed = False

    @property
    def total_bytes(self) -> int:
        with self._lock:
            return self._bytes

    def __len__(self) -> int:
        with self._lock:
            return len(self._files)

    def put(self, key: Hashable, data: bytes) -> bool:
        """Keep `data` under `key` (replacing what it held); the oldest pictures go while
        the total is over the budget. False when the file could not be written (disk full,
        folder removed) or the store is closed: the picture is then not kept, and the store
        is unchanged."""
        with self._lock:
            if self._closed:
                return False
            self._written += 1
            path = self.folder / f"{self._written}.png"
        try:
            path.write_bytes(data)
        except OSError as exc:
            log.warning("step picture not kept: %s", exc)
            path.unlink(missing_ok=True)
            return False
        gone: list[Path] = []
        with self._lock:
            old = self._files.pop(key, None)
            if old is not None:
                gone.append(old[0])
                self._bytes -= old[1]
            self._files[key] = (path, len(data))
            self._bytes += len(data)
            while self._bytes > self.max_bytes and len(self._files) > 1:
                oldest, size = self._files.popitem(last=False)[1]
                gone.append(oldest)
                self._bytes -= size
        for p in gone:
            p.unlink(missing_ok=True)
        return True

    def get(self, key: Hashable) -> bytes | None:
        """The picture under `key`, or None (never kept, dropped, or dropped while read)."""
        with self._lock:
            entry = self._files.get(key)
        if entry is None:
            return None
        try:
            return entry[0].read_bytes()
        except OSError:
            return None

    def close(self) -> None:
        """Remove the folder and every picture in it."""
        with self._lock:
            self._closed = True
            self._files.clear()
            self._bytes = 0
        self._remove()


def _remove_orphans(root: Path) -> None:
    """Remove the picture folders in `root` whose console process no longer runs."""
    for folder in root.glob(f"{PREFIX}*-*"):
        pid = folder.name[len(PREFIX) :].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True
