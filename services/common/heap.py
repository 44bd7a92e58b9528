"""Give the heap memory a request freed back to the system (glibc's ``malloc_trim``).

A request that builds large temporaries (grasp planning: tens of MB of NumPy arrays) frees
them at its end, but glibc keeps freed chunks below its mmap threshold in the heap, and
that threshold rises with every large block freed; the process's resident memory then
grows over the first episodes and stays there. Trimming after each request returns the
free pages at once. Fixing the threshold instead (``MALLOC_MMAP_THRESHOLD_=131072``) also
stops the growth, but maps and faults every large temporary anew: grasp planning was a
third slower with it. Where the C library has no ``malloc_trim`` (not glibc), nothing is
done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable
from typing import Any

_libc_name = ctypes.util.find_library("c")
_trim = getattr(ctypes.CDLL(_libc_name), "malloc_trim", None) if _libc_name else None


def release() -> bool:
    """Return free heap pages to the system; whether the C library could."""
    if _trim is None:
        return False
    _trim(0)
    return True


def releasing(handler: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """`handler`, then `release` after every call (whether it returned or raised)."""

    def run(request: Any) -> Any:
        try:
            return handler(request)
        finally:
            release()

    return run
