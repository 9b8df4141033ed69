"""Process-wide allocator setting for the torch fast path (called by every script, ``config.run_task``).

Why: glibc's malloc serves a 5-15 MB tensor with a fresh mmap and unmaps it on free, so every training step
page-faults its working set in again (measured in docs/benchmarks.md); heap blocks that are never trimmed are
reused instead.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def keep_freed_memory(mmap_threshold: int = 1 << 30, trim_threshold: int = (1 << 31) - 1) -> bool:
    """Blocks below ``mmap_threshold`` bytes come from the heap, and up to ``trim_threshold`` bytes of
    free heap stay mapped. Returns whether the setting took (False off glibc, e.g. macOS, Windows)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, mmap_threshold)) and bool(mallopt(M_TRIM_THRESHOLD, trim_threshold))
