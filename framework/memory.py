"""Keep freed image-sized buffers for reuse instead of returning them to the OS.

Every capture allocates and frees dozens of image-sized arrays (5-30 MB at 1280 x 1024). By
default glibc serves such blocks with ``mmap`` and unmaps them on ``free``, so the next capture
takes a page fault on every page it touches again: about a tenth of the pipeline's time on
this project's machine (measured: ``docs/results.md``). Raising malloc's mmap and trim
thresholds makes those blocks come from the heap and stay there, so later captures reuse
warm pages; the price is that the process keeps its peak memory. Linux/glibc only; a no-op
elsewhere, and with ``DEPAL_RETAIN_MEMORY=0`` in the environment.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's upper limit on 64-bit systems
_TRIM_THRESHOLD = 1 << 30

_applied: bool | None = None


def retain_freed_memory() -> bool:
    """Apply the malloc thresholds once per process; True when they are in effect."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if not sys.platform.startswith("linux") or os.environ.get("DEPAL_RETAIN_MEMORY", "1") == "0":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _applied = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
    return _applied
