"""Benchmark of ``basin-atlas metrics``: the MODEL.md section 8 metrics of a 16-slice 512 x 512 sweep.

Run ``python -m benchmarks.metrics`` (a synthesised store), ``python -m benchmarks.metrics --build`` (the
real sweep, built first: about a minute on 2 cores) or ``python -m benchmarks.metrics --store PATH``.
The target is <= 5 s on 2 cores for ``metrics`` on a 16-slice 512^2 sweep.

Building the real 16-slice 512^2 atlas takes about a minute on two cores, so by default the store is synthesised: the
pipeline's own store functions (``pipeline.metadata.initialize_store`` with a restitution-sweep spec and its
orbit catalogues, ``write_tile``, ``add_margin_array``, ``write_slice``, ``consolidate``) lay out a store of
exactly the atlas schema, and the labels of each slice are :func:`benchmarks.query.synthetic_label_slice`
(interleaved bands with 3 % speckle and the real OUTSIDE region), ``steps`` random deciding impacts, and
``margin`` computed by ``kernels.basin_margin`` as finalize does. The metrics read the same arrays, chunks and
codecs as in a built atlas.

It prints a Markdown table: the median over ``--repeats`` runs of ``atlas.metrics.atlas_metrics`` (reading
and computing every slice), of ``atlas.studies.write_metrics`` (that plus metrics.zarr, .csv, .md and the
continuation figure), and one run of the ``basin-atlas metrics`` command in a fresh process (that plus
interpreter start-up and imports), wall-clock and CPU seconds (CPU time is less sensitive to a loaded machine).
"""

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from basin_atlas.atlas.metrics import atlas_metrics
from basin_atlas.atlas.schema import MARGIN_LIMIT
from basin_atlas.atlas.studies import write_metrics
from basin_atlas.kernels import basin_margin, membership_table, orbit_catalogue
from basin_atlas.kernels.labels import LABEL_CODES, ORBIT_NAMES
from basin_atlas.pipeline import TilePlan, parse_spec
from basin_atlas.pipeline.chunks import write_slice, write_tile
from basin_atlas.pipeline.metadata import add_margin_array, consolidate, initialize_store

from ._timing import timed_runs
from .query import synthetic_label_slice

TARGET_S = 5.0


def sweep_spec(slices=16, n=512, tile=None):
    """The spec of a ``slices``-value restitution sweep (0.6 ... 0.9) of the reference setup on an ``n``^2 grid."""
    restitutions = ", ".join(f"{value:.4f}" for value in np.linspace(0.6, 0.9, slices))
    tile = tile or n
    return parse_spec(f"""
title = "synthetic {slices}-slice restitution sweep (benchmarks.metrics)"
[grid]
x = {{ n = {n} }}
v = {{ n = {n} }}
[tiles]
x = {tile}
v = {tile}
[sweep]
"model.restitution" = [{restitutions}]
""", source="benchmarks.metrics")


def synthetic_sweep_store(path, *, slices=16, n=512, seed=0):
    """Write a finalized-looking atlas of ``slices`` restitution values on an ``n`` x ``n`` grid; return path.

    See the module docstring: the layout is the pipeline's own, the data are synthetic.
    """
    spec = sweep_spec(slices, n)
    plan = TilePlan.from_spec(spec)
    catalogues = {index: orbit_catalogue(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()}
    initialize_store(path, spec, plan, catalogues)
    add_margin_array(path, plan)
    rng = np.random.default_rng(seed)
    for number, tile in enumerate(plan.tiles):
        labels, _, _ = synthetic_label_slice(n, n, seed=seed + number)
        steps = np.where(labels >= 0, rng.integers(1, 100, size=labels.shape), 0).astype(np.int16)
        write_tile(path, tile, labels, steps)
        margins = np.stack([basin_margin(labels, membership_table((LABEL_CODES[orbit],)), MARGIN_LIMIT)
                            for orbit in ORBIT_NAMES])
        region = (slice(None), *tile.region)
        write_slice(path, "margin", region, margins.reshape((len(ORBIT_NAMES),) + (1,) * 6 + (n, n)))
    consolidate(path)
    return path


def _cpu_timed(function, repeats):
    """:func:`timed_runs` plus the median CPU seconds of this process per run (less sensitive to a loaded machine)."""
    cpu = []

    def measured():
        start = time.process_time()
        result = function()
        cpu.append(time.process_time() - start)
        return result

    median, runs, result = timed_runs(measured, repeats)
    return median, runs, result, statistics.median(cpu)


def run(store=None, *, slices=16, n=512, repeats=5, build=False):
    """Measure; return (rows, shape description, seconds to make the store or NaN)."""
    with tempfile.TemporaryDirectory() as scratch:
        if store is None:
            start = time.perf_counter()
            store = os.path.join(scratch, "sweep.zarr")
            if build:
                from basin_atlas.pipeline import build as build_atlas

                build_atlas(sweep_spec(slices, n, tile=max(n // 2, 1)), store, progress=False)
            else:
                synthetic_sweep_store(store, slices=slices, n=n)
            synthesis_s = time.perf_counter() - start
        else:
            synthesis_s = float("nan")
        atlas_metrics(store)  # warm-up: numba kernels loaded from their cache, imports done
        compute_s, compute_runs, metrics, compute_cpu = _cpu_timed(lambda: atlas_metrics(store), repeats)
        out = os.path.join(scratch, "out")
        write_s, write_runs, _, write_cpu = _cpu_timed(lambda: write_metrics(store, out), repeats)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "basin_atlas.workflows", "metrics", str(store), "--out",
                        os.path.join(scratch, "cli"), "--no-progress"], check=True, capture_output=True)
        cli_s = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cli_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        count = int(metrics["points_in_region"].size)
        shape = f"{count} slices" + (f" of {n} x {n}" if synthesis_s == synthesis_s else f" of {store}")
        rows = [("atlas_metrics (read + compute every slice)", compute_s, compute_runs, compute_cpu),
                ("write_metrics (+ zarr, csv, md, figure)", write_s, write_runs, write_cpu),
                ("basin-atlas metrics, fresh process (1 run)", cli_s, [cli_s], cli_cpu)]
        return rows, shape, synthesis_s


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=None, help="an atlas to measure instead of the synthesised sweep")
    parser.add_argument("--slices", type=int, default=16)
    parser.add_argument("--n", type=int, default=512, help="grid points per axis of the synthesised sweep")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--build", action="store_true", help="build the real sweep atlas instead of synthesising it")
    args = parser.parse_args(argv)
    rows, shape, synthesis_s = run(args.store, slices=args.slices, n=args.n, repeats=args.repeats, build=args.build)
    verb = "built" if args.build else "synthesised"
    made = f" (store {verb} in {synthesis_s:.1f} s)" if args.store is None else ""
    print(f"Basin metrics, {shape}{made}, median of {args.repeats} runs, target <= {TARGET_S:g} s")
    print()
    print("| what | median wall [s] | runs [s] | median CPU [s] |")
    print("|---|---|---|---|")
    for name, median, runs, cpu in rows:
        print(f"| {name} | {median:.3f} | {', '.join(f'{value:.2f}' for value in runs)} | {cpu:.3f} |")


if __name__ == "__main__":
    main()
