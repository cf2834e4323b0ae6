"""Timing calls with ``perf_counter``: the residual choice and the benchmarks use it."""

from __future__ import annotations

import time

import numpy as np


def time_calls(fn, repeats: int, warmup: int = 20) -> np.ndarray:
    """Seconds taken by each of ``repeats`` calls of ``fn()`` after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out
