"""Benchmark: the end-to-end build against the bare kernel (``python -m benchmarks.pipeline``).

Measures, on this machine, with the reference spec (workflows/specs/reference.toml):

- the bare kernel over the 512 x 512 grid: one ``simulate_tile`` call (one thread), and the same
  tiles the pipeline uses run on a plain thread pool of ``--workers`` threads (ideal parallel);
- ``build()`` of the same atlas with ``--workers`` threads, end to end in-process: executor
  start, template, tiles, finalize (re-hash, margin, consolidation), on the executor the build
  chooses (``pipeline.schedule.runs_in_process``: the in-process pool up to 2**22 points per
  thread) and, for comparison, forced onto the embedded LocalCluster (``--local-cluster``);
- the ``basin-atlas build`` command as a subprocess (adds interpreter start and imports);
- a 2048 x 2048 build (64 tiles of 256 x 256).

The issue-12 targets are the last column of the ``build()`` rows: within 10 % of the pool at
512 x 512 and within 5 % at 2048 x 2048.

Every measurement runs once per round, rounds interleaved, so that the load of a shared machine
hits all of them alike; medians of ``--runs`` rounds (2048 x 2048: ``--large-runs``), a fresh
store each time. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from basin_atlas.kernels import simulate_tile
from basin_atlas.pipeline import schedule
from basin_atlas.pipeline.cluster import available_cores
from basin_atlas.pipeline.driver import build
from basin_atlas.pipeline.plan import TilePlan
from basin_atlas.pipeline.schedule import runs_in_process
from basin_atlas.pipeline.spec import AtlasSpec, load_spec, parse_spec
from basin_atlas.pipeline.tasks import compute_tile_eagerly

from ._timing import timed_runs

# Measurements behind the pipeline's constants (this machine class, December 2026):
# - schedule.IN_PROCESS_POINTS_PER_THREAD = 2**22: 2048 x 2048 points on one thread are about 10 s of
#   kernel; importing and starting a LocalCluster costs about 0.5 s, over 5 % of a build below that
#   size and under 5 % above it.
# - tasks.MARGIN_THREADS = 2: the margin of one 2048^2 slice takes 0.11 s on one thread, 0.05 s on two.
# - schedule.prefetch_first_tiles: an object store's template is about 60 PUTs, a third of a
#   1024 x 1024 build on moto; a directory's takes about 10 ms.
# - ledger.Ledger.append: one fsync per tile cost about 1 ms of the driver's thread per tile.

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"


def _with_grid(spec: AtlasSpec, n: int) -> AtlasSpec:
    """The same spec on an n x n grid (same ranges and tiles)."""
    text = spec.to_toml()
    for axis in (spec.grid_x, spec.grid_v):
        text = text.replace(f"n = {axis.n} }}", f"n = {n} }}")
    return parse_spec(text)


def _interleaved(measurements: dict, runs: int) -> dict[str, list[float]]:
    """Run every measurement once per round, ``runs`` rounds: drift of a shared machine hits all alike.

    The order alternates between rounds (forward, then backward), so that a machine that slows
    down under sustained load does not always penalize the same measurement.
    """
    times: dict[str, list[float]] = {name: [] for name in measurements}
    names = list(measurements)
    for round_number in range(runs):
        for name in names if round_number % 2 == 0 else names[::-1]:
            started = _cpu_seconds()
            times[name].append(timed_runs(measurements[name], 1)[0])
            CPU_TIMES.setdefault(id(times), {}).setdefault(name, []).append(_cpu_seconds() - started)
    return times


#: id(times of _interleaved) -> name -> CPU seconds of each run (this process's threads and its children).
CPU_TIMES: dict[int, dict[str, list[float]]] = {}


def _cpu_seconds() -> float:
    """CPU time of this process (every thread) plus its finished children: robust where wall time is not.

    On a shared, overloaded machine wall time measures the load; the CPU a build adds on top of
    its kernel is the pipeline's own cost.
    """
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="threads of the local cluster and of the thread pool")
    parser.add_argument("--runs", type=int, default=5, help="rounds of the 512 x 512 measurements")
    parser.add_argument("--large-runs", type=int, default=1, help="rounds of the 2048 x 2048 measurements (0 skips them)")
    parser.add_argument("--local-cluster", action="store_true",
                        help="also time build() forced onto the embedded LocalCluster")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if arguments.local_cluster:  # imported here, distributed would log its cluster starts at INFO through the root
        import distributed  # noqa: F401

        logging.getLogger("distributed").setLevel(logging.WARNING)
    workers = arguments.workers

    spec = load_spec(REFERENCE_SPEC)
    simulate_tile(spec.x()[:8], spec.v()[:8], spec.parameters, spec.phases[0], spec.settings)  # load the numba cache
    scratch = tempfile.TemporaryDirectory(prefix="basin-atlas-bench-")
    counter = itertools.count()

    def single_call(atlas_spec):
        return lambda: simulate_tile(atlas_spec.x(), atlas_spec.v(), atlas_spec.parameters, atlas_spec.phases[0],
                                     atlas_spec.settings)

    def pooled(atlas_spec):
        tiles = TilePlan.from_spec(atlas_spec).tiles

        def run():
            with ThreadPoolExecutor(workers) as pool:
                list(pool.map(lambda tile: compute_tile_eagerly(atlas_spec, tile), tiles))
        return run

    def in_process(atlas_spec, local_cluster=False):
        def run():
            threshold = schedule.IN_PROCESS_POINTS_PER_THREAD
            schedule.IN_PROCESS_POINTS_PER_THREAD = 0 if local_cluster else threshold
            try:
                build(atlas_spec, Path(scratch.name) / f"atlas-{next(counter)}.zarr", workers=workers, progress=False)
            finally:
                schedule.IN_PROCESS_POINTS_PER_THREAD = threshold
        return run

    def builds(atlas_spec):
        measured = {"build": in_process(atlas_spec)}
        if arguments.local_cluster:
            measured["build-cluster"] = in_process(atlas_spec, local_cluster=True)
        return measured

    def command_line():
        store = Path(scratch.name) / f"cli-{next(counter)}.zarr"
        subprocess.run([sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "--log-level", "warning",
                        "build", str(REFERENCE_SPEC), "--store", str(store), "--workers", str(workers),
                        "--no-progress"], check=True, stdout=subprocess.DEVNULL)

    with scratch:
        in_process(spec)()  # warm-up, untimed: numba's cached catalogue and margin kernels, file caches
        small = _interleaved({"bare": single_call(spec), "pooled": pooled(spec), **builds(spec),
                              "cli": command_line}, arguments.runs)
        large_spec = _with_grid(spec, 2048)
        large = _interleaved({"bare": single_call(large_spec), "pooled": pooled(large_spec), **builds(large_spec)},
                             arguments.large_runs)

    cores = available_cores()
    print(f"Machine: {platform.machine()}, {cores} cores available, Python {platform.python_version()}. "
          f"Reference spec (tiles {spec.tile_x} x {spec.tile_v}), {workers} workers; medians of {arguments.runs} "
          f"interleaved rounds (2048 x 2048: {arguments.large_runs}).\n")
    print(f"| grid | measurement | median wall [s] | runs [s] | vs bare kernel, 1 thread | "
          f"vs the same tiles on a bare {workers}-thread pool (median of same-round ratios) | median CPU [s] | "
          "CPU vs the pool (same-round ratios) |")
    print("|---|---|---|---|---|---|---|---|")
    def executor(atlas_spec):
        chosen = runs_in_process(atlas_spec, TilePlan.from_spec(atlas_spec), workers=workers)
        return f"in-process pool of {workers} threads" if chosen else f"LocalCluster of {workers} threads"

    for grid, times, atlas_spec in (("512 x 512", small, spec), ("2048 x 2048", large, large_spec)):
        if not times["bare"]:
            continue
        names = {
            "bare": "bare kernel, one `simulate_tile` call (1 thread)",
            "pooled": f"bare kernel, the build's tiles on a {workers}-thread pool",
            "build": f"`pipeline.build()` end to end, {executor(atlas_spec)} (the build's choice)",
            "build-cluster": f"`pipeline.build()` end to end, forced onto a LocalCluster of {workers} threads",
            "cli": "`basin-atlas build` subprocess (adds interpreter start and imports)",
        }
        bare = statistics.median(times["bare"])
        cpu = CPU_TIMES[id(times)]
        for name, values in times.items():
            median = statistics.median(values)
            # Same-round ratios: each run against the pool run of its own round, then their median.
            to_pool = statistics.median(value / pool for value, pool in zip(values, times["pooled"]))
            cpu_to_pool = statistics.median(value / pool for value, pool in zip(cpu[name], cpu["pooled"]))
            print(f"| {grid} | {names[name]} | {median:.3f} | {', '.join(f'{t:.2f}' for t in values)} | "
                  f"{median / bare - 1:+.0%} | {to_pool - 1:+.1%} | {statistics.median(cpu[name]):.3f} | "
                  f"{cpu_to_pool - 1:+.1%} |")


if __name__ == "__main__":
    main()
