"""Benchmark: the end-to-end build against the bare kernel (``python -m benchmarks.pipeline``).

Measures, on this machine, with the reference spec (workflows/specs/reference.toml):

- the bare kernel over the 512 x 512 grid: one ``simulate_tile`` call (one thread), and the same
  tiles the pipeline uses run on a plain thread pool of ``--workers`` threads (ideal parallel);
- ``build()`` of the same atlas on the embedded LocalCluster with ``--workers`` threads, end to
  end in-process: cluster start, template, tiles, finalize (re-hash, margin, consolidation);
- the ``basin-atlas build`` command as a subprocess (adds interpreter start and imports);
- a 2048 x 2048 build (64 tiles of 256 x 256).

Every measurement runs once per round, rounds interleaved, so that the load of a shared machine
hits all of them alike; medians of ``--runs`` rounds (2048 x 2048: ``--large-runs``), a fresh
store each time. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import platform
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from basin_atlas.kernels import simulate_tile
from basin_atlas.pipeline.cluster import available_cores
from basin_atlas.pipeline.driver import build, compute_tile_eagerly
from basin_atlas.pipeline.plan import TilePlan
from basin_atlas.pipeline.spec import AtlasSpec, load_spec, parse_spec

from ._timing import timed_runs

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
            times[name].append(timed_runs(measurements[name], 1)[0])
    return times


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="threads of the local cluster and of the thread pool")
    parser.add_argument("--runs", type=int, default=5, help="rounds of the 512 x 512 measurements")
    parser.add_argument("--large-runs", type=int, default=1, help="rounds of the 2048 x 2048 measurements (0 skips them)")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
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

    def in_process(atlas_spec):
        return lambda: build(atlas_spec, Path(scratch.name) / f"atlas-{next(counter)}.zarr", workers=workers,
                             progress=False)

    def command_line():
        store = Path(scratch.name) / f"cli-{next(counter)}.zarr"
        subprocess.run([sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "--log-level", "warning",
                        "build", str(REFERENCE_SPEC), "--store", str(store), "--workers", str(workers),
                        "--no-progress"], check=True, stdout=subprocess.DEVNULL)

    with scratch:
        small = _interleaved({"bare": single_call(spec), "pooled": pooled(spec), "build": in_process(spec),
                              "cli": command_line}, arguments.runs)
        large_spec = _with_grid(spec, 2048)
        large = _interleaved({"bare": single_call(large_spec), "pooled": pooled(large_spec),
                              "build": in_process(large_spec)}, arguments.large_runs)

    cores = available_cores()
    print(f"Machine: {platform.machine()}, {cores} cores available, Python {platform.python_version()}. "
          f"Reference spec (tiles {spec.tile_x} x {spec.tile_v}), {workers} workers; medians of {arguments.runs} "
          f"interleaved rounds (2048 x 2048: {arguments.large_runs}).\n")
    print(f"| grid | measurement | median wall [s] | runs [s] | vs bare kernel, 1 thread | "
          f"vs bare kernel, same tiles on {workers} threads |")
    print("|---|---|---|---|---|---|")
    names = {
        "bare": "bare kernel, one `simulate_tile` call (1 thread)",
        "pooled": f"bare kernel, the build's tiles on a {workers}-thread pool",
        "build": f"`pipeline.build()` end to end, LocalCluster of {workers} threads",
        "cli": "`basin-atlas build` subprocess (adds interpreter start and imports)",
    }
    for grid, times in (("512 x 512", small), ("2048 x 2048", large)):
        if not times["bare"]:
            continue
        bare, pool = statistics.median(times["bare"]), statistics.median(times["pooled"])
        for name, values in times.items():
            median = statistics.median(values)
            print(f"| {grid} | {names[name]} | {median:.3f} | {', '.join(f'{t:.2f}' for t in values)} | "
                  f"{median / bare - 1:+.0%} | {median / pool - 1:+.0%} |")


if __name__ == "__main__":
    main()
