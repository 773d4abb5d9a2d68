"""Wall-clock medians of repeated calls, the JIT warm-up outside the timed region."""
from __future__ import annotations

import statistics
import time


def median_time(fn, repeats: int, warmup: int = 1):
    """Run ``fn`` warmup + repeats times; return (last result, median seconds)."""
    result = None
    for _ in range(warmup):
        result = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return result, statistics.median(times)
