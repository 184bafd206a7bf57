"""Benchmark: each store job through public zarr and through its fast path (``python -m benchmarks.chunk_io``).

The jobs are those of a build of the reference spec (workflows/specs/reference.toml) with tiles
of ``--tile`` points (default 512: one tile per slice):

- template: :func:`pipeline.metadata.write_template` (zarr's metadata classes, whole files)
  against :func:`pipeline.metadata.create_template` (``zarr.create_group``, ``create_array``);
- tile write + read of ``label`` and ``steps``: :func:`pipeline.chunks.write_tile` and
  :func:`pipeline.chunks.read_tile` (:class:`pipeline.chunks.ChunkCodec`, whole objects) against
  zarr array slicing of the same region (:func:`pipeline.chunks.write_slice`, ``read_slice``);
- margin plane write (one orbit of one slice) and a re-hash row read, the same two paths;
- consolidation: :func:`pipeline.metadata.consolidate` (assembled from the arrays' documents)
  against :func:`pipeline.metadata.consolidate_through_zarr` (``zarr.consolidate_metadata``).

``--s3`` repeats every job on an s3:// store of a moto server in its own process
(benchmarks.object_store), where the fast paths go through obstore and zarr through s3fs. Every
measurement alternates the two paths (public first in even rounds, fast first in odd ones);
medians of ``--runs`` rounds after one untimed warm-up each. Prints a Markdown table with the
ratio fast / public and the time a reference build saves (calls per build x the difference),
against the median wall time of ``--build-runs`` reference builds.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from basin_atlas import pipeline
from basin_atlas.atlas.schema import ORBIT_NAMES
from basin_atlas.atlas.stores import StoreLocation
from basin_atlas.kernels import orbit_catalogue, simulate_tile
from basin_atlas.pipeline.chunks import read_plane, read_slice, read_tile, write_plane, write_slice, write_tile
from basin_atlas.pipeline.metadata import (
    consolidate,
    consolidate_through_zarr,
    create_template,
    initialize_store,
    template_contents,
    write_template,
)
from basin_atlas.pipeline.plan import TilePlan
from basin_atlas.pipeline.spec import AtlasSpec, load_spec, parse_spec

from ._timing import interleaved, timed_runs
from .object_store import start_moto

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"

# Measured on the 2-core development host, shared with other jobs (load 4 to 6: CPU time is the
# steadier figure), 2026-12-17, `python -m benchmarks.chunk_io --s3` (tiles 512^2, 15 rounds);
# fast / public as wall, CPU, and the wall time a reference build saves (its median: 2.56 s):
#   template            local 0.32, 0.17, 153 ms    s3 (moto) 0.11, 0.07, 2955 ms
#   tile write + read   local 0.78, 0.48,   6 ms    s3 (moto) 0.44, 0.28,   69 ms
#   margin plane (x7)   local 0.33, 0.53,  44 ms    s3 (moto) 0.49, 0.43,   92 ms
#   re-hash row read    local 0.34, 0.34,   2 ms    s3 (moto) 0.33, 0.16,   43 ms
#   consolidation       local 0.43, 0.26,  21 ms    s3 (moto) 0.03, 0.02,  703 ms
# With tiles 256^2 (the reference spec's own, 4 tiles) the tile job saves 21 ms a build locally
# (0.57 wall, 0.29 CPU). Every fast path costs well under the public path's CPU, and each saves
# wall time that shows in a build on one store kind at least, so each stays. On S3 the fast
# paths move whole objects through obstore (atlas.stores.StoreLocation.object_store): about
# 0.6 ms of CPU per request against s3fs's 2 ms on this host.


def reference_spec(tile: int) -> AtlasSpec:
    """The reference spec with tiles of ``tile`` x ``tile`` points."""
    text = load_spec(REFERENCE_SPEC).to_toml()
    return parse_spec(text.replace("[tiles]\nx = 256\nv = 256", f"[tiles]\nx = {tile}\nv = {tile}"))


def alternated(pairs: dict[str, tuple], runs: int) -> dict[str, dict[str, tuple[list[float], list[float]]]]:
    """Job -> path ("public", "fast") -> (wall seconds, CPU seconds of this process) of ``runs`` interleaved rounds.

    One untimed call of each path first. CPU time (every thread of this process: zarr's I/O loop
    and its file threads too) is what a shared, loaded machine disturbs least.
    """
    times = {}
    for job, (public, fast) in pairs.items():
        public(), fast()
        cpu = {"public": [], "fast": []}

        def on_cpu(function, into):
            def run():
                start = time.process_time()
                function()
                into.append(time.process_time() - start)
            return run

        wall = interleaved({path: on_cpu(function, cpu[path]) for path, function in
                            (("public", public), ("fast", fast))}, runs)
        times[job] = {path: (wall[path], cpu[path]) for path in ("public", "fast")}
    return times


def jobs(spec: AtlasSpec, root: str, storage_options: dict | None = None) -> tuple[dict[str, tuple], dict[str, int]]:
    """(job -> (public call, fast call), job -> calls per build of ``spec``) on stores under ``root``."""
    plan = TilePlan.from_spec(spec)
    catalogues = {index: orbit_catalogue(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()}
    contents = template_contents(spec, plan, catalogues)
    counter = itertools.count()

    def fresh(name: str) -> StoreLocation:
        return StoreLocation.of(f"{root}/{name}-{next(counter)}.zarr", storage_options)

    # Both paths run their tile, plane and consolidation jobs on one store each (their own array and codec caches).
    public_store = fresh("public").with_token("benchmark-public")
    fast_store = fresh("fast").with_token("benchmark-fast")
    members = {}
    for where in (public_store, fast_store):
        members = initialize_store(where, spec, plan, catalogues)
    tile = plan.tiles[0]
    shape = (tile.x_stop - tile.x_start, tile.v_stop - tile.v_start)
    # The data of a real tile (zstd's cost depends on it); a margin plane of the same structure.
    label, steps = simulate_tile(spec.x()[tile.x_start:tile.x_stop], spec.v()[tile.v_start:tile.v_stop],
                                 spec.parameters, spec.phases[0], spec.settings)
    lead = (1,) * (len(tile.region) - 2)
    slice_shape = plan.shape[-2:]
    margin = np.resize(np.minimum(steps, 100).astype(np.int8), slice_shape)
    leading = tile.chunk_coords[:-2]
    margin_region = (slice(0, 1), *(slice(c, c + 1) for c in leading), slice(None), slice(None))
    row = (tile.x_stop - tile.x_start, slice_shape[1])  # a re-hash row: one x block of tiles, every v block
    row_region = (*(slice(c, c + 1) for c in leading), slice(tile.x_start, tile.x_stop), slice(0, slice_shape[1]))
    for where in (public_store, fast_store):  # every tile chunk present, for the row reads
        for each in plan.tiles:
            write_tile(where, each, *(np.resize(block, (each.x_stop - each.x_start, each.v_stop - each.v_start))
                                      for block in (label, steps)))

    def public_tile():
        for name, block in (("label", label), ("steps", steps)):
            write_slice(public_store, name, tile.region, block.reshape(lead + shape))
        return [read_slice(public_store, name, tile.region) for name in ("label", "steps")]

    def fast_tile():
        write_tile(fast_store, tile, label, steps)
        return read_tile(fast_store, tile)

    pairs = {
        "template": (lambda: create_template(fresh("template-public"), contents),
                     lambda: write_template(fresh("template-fast"), contents)),
        "tile write + read (label, steps)": (public_tile, fast_tile),
        "margin plane write (one orbit)": (
            lambda: write_slice(public_store, "margin", margin_region, margin.reshape((1,) * (1 + len(leading)) + slice_shape)),
            lambda: write_plane(fast_store, "margin", (0, *leading), margin)),
        "re-hash row read (label, steps)": (
            lambda: [read_slice(public_store, name, row_region) for name in ("label", "steps")],
            lambda: [read_plane(fast_store, name, leading, row, origin=tile.chunk_coords[-2:]) for name in ("label", "steps")]),
        "consolidation": (lambda: consolidate_through_zarr(public_store),
                          lambda: consolidate(fast_store, members=members)),
    }
    rows_per_slice = -(-slice_shape[0] // (tile.x_stop - tile.x_start))
    slices = len(plan.slices())
    calls = {"template": 1, "tile write + read (label, steps)": len(plan.tiles),
             "margin plane write (one orbit)": len(ORBIT_NAMES) * slices,
             "re-hash row read (label, steps)": rows_per_slice * slices, "consolidation": 1}
    return pairs, calls


def build_seconds(spec: AtlasSpec, root: Path, runs: int, workers: int) -> float | None:
    """Median wall time of ``runs`` local builds of ``spec`` (after one untimed build); None for no runs."""
    if runs <= 0:
        return None
    counter = itertools.count()
    pipeline.build(spec, root / "warm.zarr", workers=workers, progress=False)  # numba's cache, file caches
    return timed_runs(lambda: pipeline.build(spec, root / f"build-{next(counter)}.zarr", workers=workers, progress=False),
                      runs)[0]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tile", type=int, default=512, help="tile edge (points per axis) of the reference spec")
    parser.add_argument("--runs", type=int, default=15, help="alternated rounds per job")
    parser.add_argument("--build-runs", type=int, default=3, help="reference builds timed for scale (0 skips them)")
    parser.add_argument("--workers", type=int, default=2, help="threads of those builds")
    parser.add_argument("--s3", action="store_true", help="also run every job on a moto S3 server")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    spec = reference_spec(arguments.tile)
    results = []
    with tempfile.TemporaryDirectory(prefix="basin-atlas-chunk-io-") as scratch:
        pairs, calls = jobs(spec, scratch)
        results.append(("local", alternated(pairs, arguments.runs), calls))
        built = build_seconds(spec, Path(scratch), arguments.build_runs, arguments.workers)
    if arguments.s3:
        server, endpoint = start_moto()
        try:
            options = {"key": "benchmark", "secret": "benchmark", "endpoint_url": endpoint}
            bucket = f"chunk-io-{int(time.time())}"
            StoreLocation(f"s3://{bucket}", options).filesystem()[0].mkdir(bucket)
            pairs, calls = jobs(spec, f"s3://{bucket}", options)
            results.append(("s3 (moto)", alternated(pairs, arguments.runs), calls))
        finally:
            server.stdin.close()
            server.wait(timeout=30)

    plan = TilePlan.from_spec(spec)
    print(f"Reference spec, {plan.shape[-2]} x {plan.shape[-1]} grid, tiles {arguments.tile}^2 ({len(plan.tiles)} per "
          f"build); medians of {arguments.runs} alternated rounds.")
    if built is not None:
        print(f"A local build of it ({arguments.workers} workers): median {built * 1e3:.0f} ms of "
              f"{arguments.build_runs}.")
    print("\n| job | store | public zarr, wall [ms] | fast path, wall [ms] | fast / public, wall | public, CPU [ms] | "
          "fast, CPU [ms] | fast / public, CPU | calls per build | wall saved per build [ms] | of a local build |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for store, times, job_calls in results:
        for job, paths in times.items():
            (public, public_cpu), (fast, fast_cpu) = ((statistics.median(wall), statistics.median(cpu))
                                                      for wall, cpu in (paths["public"], paths["fast"]))
            saved = job_calls[job] * (public - fast)
            share = f"{saved / built:.1%}" if built else "-"
            print(f"| {job} | {store} | {public * 1e3:.2f} | {fast * 1e3:.2f} | {fast / public:.2f} | "
                  f"{public_cpu * 1e3:.2f} | {fast_cpu * 1e3:.2f} | {fast_cpu / public_cpu:.2f} | {job_calls[job]} | "
                  f"{saved * 1e3:.1f} | {share} |")

if __name__ == "__main__":
    main()
