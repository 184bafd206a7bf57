"""Benchmark of ``basin-atlas metrics``: the MODEL.md section 8 metrics of a 16-slice 512 x 512 sweep.

Run ``python -m benchmarks.metrics`` (a synthesised store) or ``python -m benchmarks.metrics --store PATH``.
The issue's target is <= 5 s on 2 cores for ``metrics`` on a 16-slice 512^2 sweep.

Building a real 16-slice 512^2 atlas takes minutes on two cores, so by default the store is synthesised: the
pipeline's own store functions (``pipeline.store.initialize_store`` with a restitution-sweep spec and its
orbit catalogues, ``write_tile``, ``add_margin_array``, ``write_slice``, ``consolidate``) lay out a store of
exactly the atlas schema, and the labels of each slice are :func:`benchmarks.query.synthetic_label_slice`
(interleaved bands with 3 % speckle and the real OUTSIDE region), ``steps`` random deciding impacts, and
``margin`` computed by ``kernels.basin_margin`` as finalize does. The metrics read the same arrays, chunks and
codecs as in a built atlas.

It prints a Markdown table: the median over ``--repeats`` runs of ``atlas.metrics.atlas_metrics`` (reading
and computing every slice), of ``atlas.metrics.write_metrics`` (that plus metrics.zarr, .csv, .md and the
continuation figure), and one run of the ``basin-atlas metrics`` command in a fresh process (that plus
interpreter start-up and imports).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from basin_atlas.atlas.metrics import atlas_metrics, write_metrics
from basin_atlas.atlas.schema import MARGIN_LIMIT
from basin_atlas.kernels import basin_margin, membership_table, orbit_catalogue
from basin_atlas.kernels.labels import LABEL_CODES, ORBIT_NAMES
from basin_atlas.pipeline import TilePlan, parse_spec
from basin_atlas.pipeline import store as atlas_store

from ._timing import timed_runs
from .query import synthetic_label_slice

TARGET_S = 5.0


def synthetic_sweep_store(path, *, slices=16, n=512, seed=0):
    """Write a finalized-looking atlas of ``slices`` restitution values on an ``n`` x ``n`` grid; return path.

    See the module docstring: the layout is the pipeline's own, the data are synthetic.
    """
    restitutions = ", ".join(f"{value:.4f}" for value in np.linspace(0.6, 0.9, slices))
    spec = parse_spec(f"""
title = "synthetic {slices}-slice restitution sweep (benchmarks.metrics)"
[grid]
x = {{ n = {n} }}
v = {{ n = {n} }}
[tiles]
x = {n}
v = {n}
[sweep]
"model.restitution" = [{restitutions}]
""", source="benchmarks.metrics")
    plan = TilePlan.from_spec(spec)
    catalogues = {index: orbit_catalogue(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()}
    atlas_store.initialize_store(path, spec, plan, catalogues)
    atlas_store.add_margin_array(path, plan)
    rng = np.random.default_rng(seed)
    for number, tile in enumerate(plan.tiles):
        labels, _, _ = synthetic_label_slice(n, n, seed=seed + number)
        steps = np.where(labels >= 0, rng.integers(1, 100, size=labels.shape), 0).astype(np.int16)
        atlas_store.write_tile(path, tile, labels, steps)
        margins = np.stack([basin_margin(labels, membership_table((LABEL_CODES[orbit],)), MARGIN_LIMIT)
                            for orbit in ORBIT_NAMES])
        region = (slice(None), *tile.region)
        atlas_store.write_slice(path, "margin", region, margins.reshape((len(ORBIT_NAMES),) + (1,) * 6 + (n, n)))
    atlas_store.consolidate(path)
    return path


def run(store=None, *, slices=16, n=512, repeats=5):
    """Measure; return (rows, shape description)."""
    with tempfile.TemporaryDirectory() as scratch:
        if store is None:
            start = time.perf_counter()
            store = synthetic_sweep_store(os.path.join(scratch, "sweep.zarr"), slices=slices, n=n)
            synthesis_s = time.perf_counter() - start
        else:
            synthesis_s = float("nan")
        atlas_metrics(store)  # warm-up: numba kernels loaded from their cache, imports done
        compute_s, compute_runs, metrics = timed_runs(lambda: atlas_metrics(store), repeats)
        out = os.path.join(scratch, "out")
        write_s, write_runs, _ = timed_runs(lambda: write_metrics(store, out), repeats)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "basin_atlas.workflows", "metrics", str(store), "--out",
                        os.path.join(scratch, "cli"), "--no-progress"], check=True, capture_output=True)
        cli_s = time.perf_counter() - start
        count = int(metrics["points_in_region"].size)
        shape = f"{count} slices" + (f" of {n} x {n}" if synthesis_s == synthesis_s else f" of {store}")
        rows = [("atlas_metrics (read + compute every slice)", compute_s, compute_runs),
                ("write_metrics (+ zarr, csv, md, figure)", write_s, write_runs),
                ("basin-atlas metrics, fresh process (1 run)", cli_s, [cli_s])]
        return rows, shape, synthesis_s


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=None, help="an atlas to measure instead of the synthesised sweep")
    parser.add_argument("--slices", type=int, default=16)
    parser.add_argument("--n", type=int, default=512, help="grid points per axis of the synthesised sweep")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    rows, shape, synthesis_s = run(args.store, slices=args.slices, n=args.n, repeats=args.repeats)
    print(f"Basin metrics, {shape} (store synthesised in {synthesis_s:.1f} s), median of {args.repeats} runs, "
          f"target <= {TARGET_S:g} s")
    print()
    print("| what | median [s] | runs [s] |")
    print("|---|---|---|")
    for name, median, runs in rows:
        print(f"| {name} | {median:.3f} | {', '.join(f'{value:.2f}' for value in runs)} |")


if __name__ == "__main__":
    main()
