"""The C allocator's settings for processes that run the geometry stages.

glibc's malloc serves every block of 128 KiB or more with its own ``mmap`` and hands it
back to the OS when it is freed, and trims the heap's top once 128 KiB of it is free.
A hairstyle's stages allocate a few hundred arrays of 0.1-2 MB (one column of 30K
vertices is 240 KB), so every one of them was paid for again in page faults: fresh
pages are zeroed by the kernel on first touch. ``python -m benchmarks.geometry`` times
the real files both ways in one run: 11.81 -> 10.91 and 12.19 -> 11.24 ms per file (two
runs, 1.08x).

With these settings blocks under ``MMAP_THRESHOLD`` come from the heap, and up to
``TRIM_THRESHOLD`` of free heap is kept for the next file. Both are bounded and far under
a worker's memory budget (workers peaked at 264-364 MiB in ``benchmarks.build`` with
them), so a process keeps at most that much more than it uses.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: blocks at least this large still get their own mapping (and go back to the OS)
MMAP_THRESHOLD = 32 * 2**20
#: free memory at the heap's top kept before it is trimmed
TRIM_THRESHOLD = 256 * 2**20
#: extra memory asked of the OS whenever the heap grows
TOP_PAD = 16 * 2**20

#: the same settings for a process not yet started (Dask's workers), read by glibc
ENVIRON = {
    "MALLOC_MMAP_THRESHOLD_": MMAP_THRESHOLD,
    "MALLOC_TRIM_THRESHOLD_": TRIM_THRESHOLD,
    "MALLOC_TOP_PAD_": TOP_PAD,
}

# mallopt's parameter numbers (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3

_tuned = False


def tune_allocator() -> bool:
    """Apply the settings to this process (once); False where malloc is not glibc's."""
    global _tuned
    if _tuned:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = all(
        mallopt(param, value) == 1
        for param, value in (
            (_M_MMAP_THRESHOLD, MMAP_THRESHOLD),
            (_M_TRIM_THRESHOLD, TRIM_THRESHOLD),
            (_M_TOP_PAD, TOP_PAD),
        )
    )
    _tuned = ok
    return ok
