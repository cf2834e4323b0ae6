"""The C allocator of a process that makes many large temporary arrays (glibc's ``mallopt``).

glibc serves an allocation of 128 kB or more (a threshold it raises, up to
32 MB, as such blocks are freed) with a fresh ``mmap`` and returns it with
``munmap``, and returns the heap's free top above a trim threshold.  A block
given back is paged in again on its next use: every 1-10 MB NumPy temporary
(a training batch's 241 sample-position rows, a frame's conversions) then
costs a page fault per 4 kB.  With glibc's thresholds fixed high
(:func:`keep_freed_memory`) freed blocks stay in the heap for the next array:
a person model's training takes a third less time, and a whole
``glaam track`` command 10-20% (``benchmarks/time_phases.py``), for up to
the trim threshold of memory kept.

``glaam`` commands and batch workers call :func:`keep_freed_memory` first
thing; the Python API leaves the caller's process as it is.
"""

from __future__ import annotations

import ctypes
import os
import sys

#: glibc's ``mallopt`` parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3

#: the largest mmap threshold glibc takes (``HEAP_MAX_SIZE / 2`` on 64 bits): arrays up to a 1080p
#: float frame stay in the heap
MMAP_THRESHOLD = 32 << 20
#: free memory the heap keeps at its top before giving it back
TRIM_THRESHOLD = 256 << 20


def keep_freed_memory(mmap_threshold: int = MMAP_THRESHOLD, trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Fix glibc's mmap and trim thresholds (see the module docstring); True where they were set.

    Nothing changes off Linux, with another C library, or where the user set
    ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` (glibc's own
    environment variables, read at start-up).
    """
    if not sys.platform.startswith("linux") or any(
            k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, mmap_threshold)) & bool(mallopt(M_TRIM_THRESHOLD, trim_threshold))
