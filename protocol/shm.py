"""Large payloads in Zenoh shared memory, so that a process of the same host reads them
where they were written.

Zenoh copies the Python bytes of a message into a buffer of its own before it sends
them. `payload` copies the encoded bytes into a buffer of this process's shared-memory
pool instead, which a session of the same host then reads in place (`make bench-bus`:
"raw get, SHM reply" against "raw zenoh get"). A peer on another host, or a session with
shared memory disabled, gets the same bytes over the network: Zenoh copies the buffer
into its messages there.

The pool is made on the first large payload of the process (`POOL_BYTES`, touched only as
buffers are used). When it cannot be made (no ``/dev/shm``), or holds no free buffer of the
size asked (readers still hold the others), the bytes go as they are.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import zenoh
import zenoh.shm

log = logging.getLogger(__name__)

MIN_BYTES = 1 << 16  # payloads this large or larger go in shared memory [bytes]
POOL_BYTES = 16 << 20  # this process's pool (Zenoh's own are as large): 4 observations [bytes]
# Reclaim the buffers readers dropped, then defragment, before giving up on an allocation.
_POLICY = zenoh.shm.GarbageCollect(zenoh.shm.Defragment())

_lock = threading.Lock()
_provider: Any = None
_unavailable = False


def _pool() -> Any:
    """This process's provider, made on first use; None when it cannot be made."""
    global _provider, _unavailable
    with _lock:
        if _provider is None and not _unavailable:
            try:
                _provider = zenoh.shm.ShmProvider.default_backend(POOL_BYTES)
            except zenoh.ZError as exc:
                _unavailable = True
                log.warning("no Zenoh shared-memory pool (%s): large payloads go as bytes", exc)
        return _provider


def payload(data: bytes | bytearray) -> Any:
    """What to hand Zenoh for `data`: a shared-memory buffer holding a copy of it when it is
    at least `MIN_BYTES` and a buffer is free, else `data` itself."""
    if len(data) < MIN_BYTES:
        return data
    pool = _pool()
    if pool is None:
        return data
    try:
        buffer = pool.alloc(len(data), _POLICY)
    except zenoh.ZError:
        return data  # the pool is full: readers still hold its buffers
    buffer[0 : len(data)] = data
    return buffer
