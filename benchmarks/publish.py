"""Benchmark of publication (``python -m benchmarks.publish``): publish time, and reading over HTTP.

With the reference spec (workflows/specs/reference.toml, 512 x 512; ``--n`` for another grid size)
built once into a scratch directory, it measures:

- ``publish()`` without figures (the read copy, its check against the store, zip, DataCite, STAC,
  card, manifest; the store's own verify included), median of ``--runs`` runs, and the figure
  time of one run with figures. Target: <= 3 s plus figure time.
- opening the publication and classifying ``--states`` random states (NNA, one slice) from the
  local directory and over a local HTTP server with Range support (aiohttp, 127.0.0.1), rounds
  interleaved; the ratio HTTP / directory. Target: <= 1.5.
- the HTTP requests one slice costs (after opening), for the publication and for the build store.

Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from basin_atlas.atlas.query import open_atlas
from basin_atlas.pipeline.driver import build
from basin_atlas.pipeline.spec import load_spec, parse_spec
from basin_atlas.publication import publish

from ._timing import timed_runs

# Measured figures: each basin figure of the data card (publication.card.MAX_FIGURES of them at
# most) costs about 0.3 s on the 2-core machine, which is why the card draws only the first slices.
REPOSITORY = Path(__file__).resolve().parents[1]
REFERENCE_SPEC = REPOSITORY / "workflows" / "specs" / "reference.toml"
CREATOR = "Benchmark Runner <bench@example.org>"


def _spec(n: int):
    spec = load_spec(REFERENCE_SPEC)
    if n == spec.grid_x.n:
        return spec
    text = spec.to_toml()
    for axis in (spec.grid_x, spec.grid_v):
        text = text.replace(f"n = {axis.n} }}", f"n = {n} }}")
    return parse_spec(text)


def _classify(location: str, x: np.ndarray, v: np.ndarray):
    atlas = open_atlas(location)
    return atlas.slice().classify(x, v, orbit="P11", method="nna")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=512, help="grid points per axis (default 512, the reference)")
    parser.add_argument("--runs", type=int, default=5, help="runs per median")
    parser.add_argument("--states", type=int, default=1_000_000, help="states classified per open")
    arguments = parser.parse_args()
    logging.getLogger("basin_atlas").setLevel(logging.WARNING)
    sys.path.insert(0, str(REPOSITORY / "tests"))
    from servers import static_http_server

    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        store = scratch / "reference.zarr"
        build(_spec(arguments.n), store, progress=False)
        counter = iter(range(10**6))

        def publish_once(figures=False, zip_copy=True):
            return publish(store, scratch / f"pub{next(counter)}", zip_copy=zip_copy, creators=[CREATOR],
                           figures=figures)

        publish_once()  # warm-up: imports, numba caches
        median, times, _ = timed_runs(publish_once, arguments.runs)
        with_figures = publish_once(figures=True)
        published = Path(with_figures.out)
        rng = np.random.default_rng(0)
        dataset = open_atlas(published).dataset
        x = rng.uniform(float(dataset.x[0]), float(dataset.x[-1]), arguments.states)
        v = rng.uniform(float(dataset.v[0]), float(dataset.v[-1]), arguments.states)
        _classify(str(published / "atlas.zarr"), x, v)  # compile the kernels
        with static_http_server(scratch) as (url, requests):
            remote = f"{url}/{published.name}/atlas.zarr"
            np.testing.assert_array_equal(_classify(remote, x, v)[0], _classify(str(published / "atlas.zarr"), x, v)[0])
            local_times, http_times = [], []
            for round_number in range(arguments.runs):
                pair = [("local", str(published / "atlas.zarr")), ("http", remote)]
                for name, location in pair if round_number % 2 == 0 else pair[::-1]:
                    (local_times if name == "local" else http_times).append(
                        timed_runs(lambda location=location: _classify(location, x, v), 1)[0])
            slice_requests = {}
            for name, location in (("publication", remote), ("build store", f"{url}/{store.name}")):
                atlas = open_atlas(location)
                requests.clear()
                atlas.slice().classify(x[:10], v[:10], orbit="P11", method="margin")
                slice_requests[name] = requests.total()
        local, http = statistics.median(local_times), statistics.median(http_times)
    print(f"| publication benchmark ({arguments.n} x {arguments.n}, medians of {arguments.runs}) | value | target |")
    print("|---|---|---|")
    print(f"| publish() without figures [s] | {median:.2f} | <= 3 |")
    print(f"| figures, drawn in one more run [s] | {with_figures.figure_seconds:.2f} | (added) |")
    print(f"| open + classify {arguments.states:,} states, local directory [s] | {local:.3f} | |")
    print(f"| open + classify {arguments.states:,} states, local HTTP [s] | {http:.3f} | |")
    print(f"| ratio HTTP / directory | {http / local:.2f} | <= 1.5 |")
    for name, count in slice_requests.items():
        print(f"| HTTP requests for one slice (label + margin), {name} | {count} | O(1) |")


if __name__ == "__main__":
    main()
