"""Allocator settings for a node process: blocks reuse freed memory instead of fresh pages.

A node receives, converts and sends blocks of hundreds of kB, tens of times per simulated
second. glibc's malloc serves an allocation above its mmap threshold with a fresh mapping
and gives the top of its heap back to the system once more than its trim threshold is free,
so with the defaults a block stream pays, for every block, the page faults and the zeroing of
new pages (about a tenth of the CPU time of the five-process graph). Fixed thresholds keep
freed blocks in the heap, where the next block of the same size reuses them; the resident
size stays at the peak that the stream needs.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "keep_freed_blocks"]

MMAP_THRESHOLD = 32 * 1024 * 1024
"""Allocations up to this size come from the heap (glibc's largest allowed value)."""
TRIM_THRESHOLD = 64 * 1024 * 1024
"""Free memory at the top of the heap kept before any is returned to the system."""

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")


def keep_freed_blocks() -> bool:
    """Set glibc's mmap and trim thresholds for this process; True where they were set.

    Nothing is changed where the C library is not glibc or where the user chose malloc
    settings through the environment (``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``,
    ``GLIBC_TUNABLES``).
    """
    if any(name in os.environ for name in _USER_SETTINGS):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
