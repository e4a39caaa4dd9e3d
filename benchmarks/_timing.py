"""Timing helper shared by the benchmarks."""

from __future__ import annotations

import time

import numpy as np


def median_ms(fn, n: int = 30, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``n`` calls after ``warmup`` untimed ones, milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3
