"""Benchmark of the query layer: batch throughput per core and single-state latency.

Run ``python -m benchmarks.query`` (a synthetic 512 x 512 slice) or
``python -m benchmarks.query --store PATH`` (the first slice of a real atlas).  It prints a
Markdown table: for each method, batch classification of ``--states`` random states
(median of ``--repeats`` runs, one thread, after a warm-up that compiles the kernels), batch
``predict`` throughput, and the median latency of one ``AtlasSlice.classify_one`` /
``predict_one`` call from Python.  The targets are >= 10 M states/s/core for NNA, WAA
and CA, >= 5 M for RA, and <= 5 us per single-state call.
"""

import argparse
import os
import statistics
import tempfile
import time

# Single-threaded by construction: pin numba's pool before numba is imported.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from basin_atlas.atlas.query import open_atlas  # noqa: E402
from basin_atlas.atlas.schema import DIMS as ATLAS_DIMS  # noqa: E402
from basin_atlas.kernels.interpolate import METHOD_IDS  # noqa: E402
from basin_atlas.kernels.params import GRAVITY  # noqa: E402

from ._timing import timed_runs

METHODS = tuple(METHOD_IDS)
TARGETS_MSTATES = {"nna": 10.0, "waa": 10.0, "ca": 10.0, "ra": 5.0, "margin": 5.0}
# A single-state AtlasSlice.classify_one / predict_one call measured about 2 us on the reference slice.
LATENCY_TARGET_US = 5.0


def synthetic_label_slice(nx=512, nv=512, *, stroke=0.03, height_limit=2.0, seed=0):
    """A realistic stand-in for a reference label slice: (labels int8 (nx, nv), x [m], v [m/s]).

    The grid and the OUTSIDE region are those of MODEL.md section 5.  Inside R, the labels are
    bands of the ball's apex height x + v^2/(2g), bent by a ripple in v so that basins interleave
    as in thesis Fig. 3.3, with 3 % speckle for fragmented boundaries.
    """
    rng = np.random.default_rng(seed)
    speed_limit = np.sqrt(2 * GRAVITY * (height_limit + stroke))
    x = np.linspace(-stroke, height_limit, nx)
    v = np.linspace(-speed_limit, speed_limit, nv)
    grid_x, grid_v = np.meshgrid(x, v, indexing="ij")
    apex = grid_x + grid_v**2 / (2 * GRAVITY)
    bands = np.sqrt(np.maximum(apex + stroke, 0.0)) * 9.0 + 0.6 * np.sin(3.0 * grid_v) + 0.3 * np.sign(grid_v)
    pattern = np.array([1, 2, 3, 1, 4, 5, 6, 7, 9, 0, 8, 10], dtype=np.int8)
    labels = pattern[np.floor(bands).astype(np.int64) % pattern.size]
    speckle = rng.random(labels.shape) < 0.03
    labels[speckle] = rng.integers(0, 11, size=int(speckle.sum()), dtype=np.int8)
    labels[np.abs(grid_v) >= np.sqrt(2 * GRAVITY * np.maximum(height_limit - grid_x, 0.0))] = -1
    return labels, x, v


def write_synthetic_atlas(path, nx=512, nv=512):
    """Write a one-slice atlas of :func:`synthetic_label_slice` to ``path`` (zarr v3); return path."""
    labels, x, v = synthetic_label_slice(nx, nv)
    shape = (1,) * 6 + labels.shape
    coords = {name: [value] for name, value in zip(ATLAS_DIMS[:6], (0.8, 0.1, -GRAVITY / 2, 0.03, 2 * GRAVITY, 0.75))}
    coords.update(x=x, v=v)
    dataset = xr.Dataset(
        {
            "label": (ATLAS_DIMS, labels.reshape(shape)),
            "steps": (ATLAS_DIMS, np.zeros(shape, dtype=np.int16)),
        },
        coords=coords,
    )
    dataset.to_zarr(path, mode="w", zarr_format=3, consolidated=False)
    return path


def _median_call_microseconds(call, calls, rounds=21):
    """Median over ``rounds`` of the mean time of ``calls`` consecutive calls, in microseconds."""
    per_round = calls // rounds
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(per_round):
            call()
        times.append((time.perf_counter() - start) / per_round * 1e6)
    return statistics.median(times)


def run(store=None, *, states=10_000_000, repeats=5, calls=200_000, orbit="P11", seed=1):
    """Measure every method; return a list of result rows (dicts)."""
    with tempfile.TemporaryDirectory() as scratch:
        if store is None:
            store = write_synthetic_atlas(os.path.join(scratch, "synthetic.zarr"))
        atlas = open_atlas(store)
        selection = {name: atlas.dataset[name].values[0] for name in ATLAS_DIMS[:6]}
        atlas_slice = atlas.slice(**selection)
        rng = np.random.default_rng(seed)
        xs = rng.uniform(atlas_slice.x[0], atlas_slice.x[-1], states)
        vs = rng.uniform(atlas_slice.v[0], atlas_slice.v[-1], states)
        one_x, one_v = float(xs[0]), float(vs[0])
        rows = []
        for method in METHODS:
            options = dict(orbit=orbit, method=method)
            atlas_slice.classify(xs[:10], vs[:10], **options)  # compile and build tables
            atlas_slice.predict(xs[:10], vs[:10], method=method)
            classify_s = timed_runs(lambda: atlas_slice.classify(xs, vs, **options), repeats)[0]
            predict_s = timed_runs(lambda: atlas_slice.predict(xs, vs, method=method), repeats)[0]
            member, unknown = atlas_slice.classify(xs, vs, **options)
            classify_us = _median_call_microseconds(lambda: atlas_slice.classify_one(one_x, one_v, **options), calls)
            predict_us = _median_call_microseconds(lambda: atlas_slice.predict_one(one_x, one_v, method=method), calls)
            rows.append(
                dict(
                    method=method,
                    classify_mstates=states / classify_s / 1e6,
                    predict_mstates=states / predict_s / 1e6,
                    classify_one_us=classify_us,
                    predict_one_us=predict_us,
                    member_fraction=float(member.mean()),
                    unknown_fraction=float(unknown.mean()),
                )
            )
        return rows, atlas_slice.labels.shape


def markdown_table(rows, shape, states):
    lines = [
        f"Query benchmark: {shape[0]} x {shape[1]} slice, {states:,} random states, one thread, medians.",
        "",
        "| method | classify [M states/s] | target | predict [M states/s] | classify_one [us] | predict_one [us] "
        "| member | unknown |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        target = TARGETS_MSTATES[row["method"]]
        verdict = "ok" if row["classify_mstates"] >= target else "MISSED"
        latency_ok = max(row["classify_one_us"], row["predict_one_us"]) <= LATENCY_TARGET_US
        lines.append(
            f"| {row['method']} | {row['classify_mstates']:.1f} | >= {target:g} ({verdict}) "
            f"| {row['predict_mstates']:.1f} | {row['classify_one_us']:.2f} | {row['predict_one_us']:.2f}"
            f"{'' if latency_ok else ' (MISSED)'} | {row['member_fraction']:.3f} | {row['unknown_fraction']:.3f} |"
        )
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", help="atlas path or fsspec URL (default: a synthetic 512 x 512 slice)")
    parser.add_argument("--states", type=int, default=10_000_000, help="states per batch run")
    parser.add_argument("--repeats", type=int, default=5, help="batch runs per method (median)")
    parser.add_argument("--calls", type=int, default=200_000, help="single-state calls per method (median)")
    parser.add_argument("--orbit", default="P11", help="orbit asked about by classify")
    arguments = parser.parse_args(argv)
    rows, shape = run(
        arguments.store,
        states=arguments.states,
        repeats=arguments.repeats,
        calls=arguments.calls,
        orbit=arguments.orbit,
    )
    print(markdown_table(rows, shape, arguments.states))


if __name__ == "__main__":
    main()
