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


def interleaved(measurements, runs):
    """Name -> seconds of each of ``runs`` rounds, every measurement (name -> function) run once per round.

    The order alternates between rounds (forward, then backward), so that the drift of a shared
    machine hits every measurement alike.
    """
    times = {name: [] for name in measurements}
    names = list(measurements)
    for round_number in range(runs):
        for name in names if round_number % 2 == 0 else names[::-1]:
            times[name].append(timed_runs(measurements[name], 1)[0])
    return times
