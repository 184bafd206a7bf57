"""Benchmark: the end-to-end build against the bare kernel (``python -m pipeline.bench``).

Measures, on this machine, with the reference spec (workflows/specs/reference.toml):

- the bare kernel over the 512 x 512 grid: one ``simulate_tile`` call (one thread), and the same
  tiles the pipeline uses run on a plain thread pool of ``--workers`` threads (ideal parallel);
- ``build()`` of the same atlas on the embedded LocalCluster with ``--workers`` threads, end to
  end in-process: cluster start, template, tiles, finalize (re-hash, margin, consolidation);
- the ``basin-atlas build`` command as a subprocess (adds interpreter start and imports);
- a 2048 x 2048 build (64 tiles of 256 x 256).

Medians of ``--runs`` repetitions (the 2048 x 2048 build: ``--large-runs``); a fresh store each
time. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from kernels import simulate_tile
from pipeline.driver import build, compute_tile_eagerly
from pipeline.plan import TilePlan
from pipeline.spec import AtlasSpec, load_spec

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"


def _median_seconds(function, runs: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times), times


def _with_grid(spec: AtlasSpec, n: int) -> AtlasSpec:
    text = spec.to_toml()
    text = text.replace(f"n = {spec.grid_x.n} }}", f"n = {n} }}").replace(f"n = {spec.grid_v.n} }}", f"n = {n} }}")
    from pipeline.spec import parse_spec

    return parse_spec(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="threads of the local cluster and of the thread pool")
    parser.add_argument("--runs", type=int, default=5, help="repetitions of the 512 x 512 measurements")
    parser.add_argument("--large-runs", type=int, default=1, help="repetitions of the 2048 x 2048 build (0 skips it)")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    spec = load_spec(REFERENCE_SPEC)
    plan = TilePlan.from_spec(spec)
    x, v = spec.x(), spec.v()
    simulate_tile(x[:8], v[:8], spec.parameters, spec.phases[0], spec.settings)  # load the numba cache

    bare, _ = _median_seconds(lambda: simulate_tile(x, v, spec.parameters, spec.phases[0], spec.settings), arguments.runs)

    def pooled():
        with ThreadPoolExecutor(arguments.workers) as pool:
            list(pool.map(lambda tile: compute_tile_eagerly(spec, tile), plan.tiles))

    bare_pooled, _ = _median_seconds(pooled, arguments.runs)

    with tempfile.TemporaryDirectory(prefix="basin-atlas-bench-") as scratch:
        counter = iter(range(10**6))

        def in_process(atlas_spec=spec):
            build(atlas_spec, Path(scratch) / f"atlas-{next(counter)}.zarr", workers=arguments.workers, progress=False)

        pipeline_time, pipeline_times = _median_seconds(in_process, arguments.runs)

        def command_line():
            store = Path(scratch) / f"cli-{next(counter)}.zarr"
            subprocess.run([sys.executable, "-c", "from workflows.cli import main; main()", "--log-level", "warning",
                            "build", str(REFERENCE_SPEC), "--store", str(store), "--workers", str(arguments.workers),
                            "--no-progress"], check=True, stdout=subprocess.DEVNULL)

        cli_time, _ = _median_seconds(command_line, max(1, arguments.runs // 2))
        large_time = None
        if arguments.large_runs:
            large = _with_grid(spec, 2048)
            large_time, _ = _median_seconds(lambda: in_process(large), arguments.large_runs)

    cores = len(os.sched_getaffinity(0))
    print(f"Machine: {platform.machine()} {platform.processor() or ''}, {cores} cores, Python {platform.python_version()}; "
          f"reference spec, {len(plan.tiles)} tiles of {spec.tile_x} x {spec.tile_v}; medians of {arguments.runs} runs "
          f"(CLI: {max(1, arguments.runs // 2)}, 2048 x 2048: {arguments.large_runs}).\n")
    print("| measurement | wall time [s] | vs bare kernel, 1 thread | vs bare kernel, same tiles on "
          f"{arguments.workers} threads |")
    print("|---|---|---|---|")

    def row(name, seconds):
        print(f"| {name} | {seconds:.3f} | {seconds / bare:.2f}x | {seconds / bare_pooled - 1:+.1%} |")

    row("bare kernel, 512 x 512, one `simulate_tile` call", bare)
    row(f"bare kernel, 512 x 512, {len(plan.tiles)} tiles on {arguments.workers} threads", bare_pooled)
    row(f"`build()` 512 x 512, LocalCluster {arguments.workers} threads, end to end", pipeline_time)
    row(f"`basin-atlas build` 512 x 512 subprocess, {arguments.workers} workers", cli_time)
    if large_time is not None:
        print(f"| `build()` 2048 x 2048 (64 tiles), {arguments.workers} workers | {large_time:.3f} | "
              f"{large_time / (16 * bare):.2f}x of 16 x bare | {large_time / (16 * bare_pooled) - 1:+.1%} of 16 x pooled |")
    print(f"\nIndividual `build()` 512 x 512 runs [s]: {', '.join(f'{t:.3f}' for t in pipeline_times)}")


if __name__ == "__main__":
    main()
