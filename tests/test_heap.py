"""glibc's allocator thresholds (glaam.io.heap): freed large arrays stay in the heap."""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys

import pytest

from glaam.io import heap

PROBE = r"""
import ctypes, sys
import numpy as np
from glaam.io import heap

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
tuned = heap.keep_freed_memory() if sys.argv[1] == "tuned" else False
before = libc.mallinfo2().hblkhd
a = np.ones(16 << 20, np.uint8)  # 16 MB: glibc mmaps it by default (its threshold starts at 128 kB)
mapped = libc.mallinfo2().hblkhd - before
del a
print(int(tuned), mapped)
"""


def _glibc_with_mallinfo2() -> bool:
    try:
        return hasattr(ctypes.CDLL("libc.so.6"), "mallinfo2")
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux") or not _glibc_with_mallinfo2(),
                    reason="glibc 2.33 or later (mallinfo2) is needed to see where an array lives")
def test_a_large_array_comes_from_the_heap_once_thresholds_are_fixed():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    runs = {}
    for mode in ("default", "tuned"):
        out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, env=env,
                             check=True).stdout.split()
        runs[mode] = (int(out[0]), int(out[1]))
    assert runs["default"][1] >= 16 << 20  # mmapped, by glibc's default threshold
    assert runs["tuned"] == (1, 0)  # set, and the same array is a heap block


def test_the_users_own_glibc_settings_are_left_alone(monkeypatch):
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "131072")
    assert heap.keep_freed_memory() is False
