"""The one timing loop of the benchmark scripts."""

import statistics
import time


def timed_runs(function, repeats):
    """Call ``function()`` ``repeats`` times: (median seconds, every run's seconds, the last result)."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, result
