"""Benchmark: an S3 build against the local-directory build of the same spec (``python -m benchmarks.object_store``).

The S3 endpoint is moto's standalone server in its own process on 127.0.0.1 (a free port), so
it does not share the driver's interpreter. Both builds run in-process on the embedded
LocalCluster with ``--workers`` threads, end to end (template, tiles, finalize, consolidation),
a fresh store (directory or prefix) each time; the rounds interleave the two (forward, then
backward) so that the load of a shared machine hits both alike. Prints a Markdown table with the
medians and their ratio; the target is S3 / local <= 1.3.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from basin_atlas import pipeline
from basin_atlas.atlas.stores import StoreLocation
from basin_atlas.pipeline.spec import load_spec, parse_spec

from ._timing import interleaved

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"
#: Target of the ratio of medians (issue 10).
TARGET = 1.3

_SERVER = """
import logging, sys, time
from moto.server import ThreadedMotoServer
logging.getLogger("werkzeug").setLevel(logging.ERROR)
server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
server.start()
print("%s:%d" % server.get_host_and_port(), flush=True)
sys.stdin.read()
"""


def start_moto() -> tuple[subprocess.Popen, str]:
    """A moto S3 server in a child process; returns it and its endpoint URL (it stops when stdin closes)."""
    process = subprocess.Popen([sys.executable, "-c", _SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
    address = process.stdout.readline().strip()
    if not address:
        raise RuntimeError("the moto server did not start")
    return process, f"http://{address}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1024, help="grid points per axis")
    parser.add_argument("--tile", type=int, default=256, help="tile edge")
    parser.add_argument("--workers", type=int, default=2, help="threads of the local cluster")
    parser.add_argument("--runs", type=int, default=5, help="interleaved rounds")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    text = load_spec(REFERENCE_SPEC).to_toml()
    text = text.replace("n = 512 }", f"n = {arguments.n} }}").replace("x = 256\nv = 256",
                                                                        f"x = {arguments.tile}\nv = {arguments.tile}")
    spec = parse_spec(text)
    server, endpoint = start_moto()
    options = {"key": "benchmark", "secret": "benchmark", "endpoint_url": endpoint}
    bucket = f"bench-{int(time.time())}"
    StoreLocation(f"s3://{bucket}", options).filesystem()[0].mkdir(bucket)
    counter = itertools.count()
    try:
        with tempfile.TemporaryDirectory(prefix="basin-atlas-s3-bench-") as scratch:
            pipeline.build(spec, Path(scratch) / "warm.zarr", workers=arguments.workers, progress=False)  # numba cache, imports
            measurements = {
                "local": lambda: pipeline.build(spec, Path(scratch) / f"local-{next(counter)}.zarr", workers=arguments.workers,
                                       progress=False),
                "s3": lambda: pipeline.build(spec, f"s3://{bucket}/atlas-{next(counter)}.zarr", workers=arguments.workers,
                                    progress=False, storage_options=options),
            }
            times = interleaved(measurements, arguments.runs)
    finally:
        server.stdin.close()
        server.wait(timeout=30)
    import statistics

    local, s3 = statistics.median(times["local"]), statistics.median(times["s3"])
    tiles = (-(-arguments.n // arguments.tile)) ** 2
    print(f"Reference spec at {arguments.n} x {arguments.n}, {tiles} tiles of {arguments.tile}^2, "
          f"{arguments.workers} threads; moto S3 server in its own process; medians of {arguments.runs} "
          "interleaved rounds.\n")
    print("| store | median wall [s] | runs [s] | vs local |")
    print("|---|---|---|---|")
    for name, label in (("local", "local directory"), ("s3", "s3:// (moto on 127.0.0.1)")):
        median = statistics.median(times[name])
        runs = ", ".join(f"{value:.2f}" for value in times[name])
        print(f"| {label} | {median:.2f} | {runs} | {median / local:.2f} |")
    verdict = "meets" if s3 / local <= TARGET else "misses"
    print(f"\nS3 / local = {s3 / local:.2f} ({verdict} the target <= {TARGET}).")


if __name__ == "__main__":
    main()
