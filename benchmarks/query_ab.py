"""A/B of the query layer against a previous commit, in one process (``python -m benchmarks.query_ab --baseline REV``).

The baseline's module of :class:`AtlasSlice` (``atlas/atlas_slice.py``, or ``atlas/query.py`` at
a revision that kept the class there) is read with ``git show`` and loaded as a sibling module of
the current one (its relative imports resolve to the current package), so only the slice's query
code differs. Both build an :class:`AtlasSlice` over the same synthetic 512 x 512
label slice; the batch ``classify`` (states per second) and the scalar ``classify_one`` (us per
call) run alternately, so machine drift hits both alike. Prints medians and the ratio new / old.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from basin_atlas.atlas import atlas_slice as current

REPOSITORY = Path(__file__).resolve().parents[1]


#: Where the baseline's AtlasSlice may live, newest layout first.
SLICE_MODULES = ("atlas/atlas_slice.py", "atlas/query.py")


def _baseline_module(revision: str):
    for name in SLICE_MODULES:
        shown = subprocess.run(["git", "-C", str(REPOSITORY), "show", f"{revision}:{name}"], capture_output=True,
                               text=True)
        if shown.returncode == 0:
            source = shown.stdout
            break
    else:
        raise SystemExit(f"revision {revision!r} has none of {list(SLICE_MODULES)}")
    path = Path(tempfile.mkdtemp()) / "query_baseline.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("basin_atlas.atlas._query_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _slice(module, labels):
    n = labels.shape[0]
    x = np.linspace(-0.03, 2.0, n)
    v = np.linspace(-6.3, 6.3, n)
    axes = [(values, float(values[0]), float(values[1] - values[0])) for values in (x, v)]
    return module.AtlasSlice(labels, axes[0], axes[1], {"phase": 0.75})


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="HEAD~1", help="git revision of the baseline (default HEAD~1)")
    parser.add_argument("--states", type=int, default=2_000_000, help="states per batch call")
    parser.add_argument("--calls", type=int, default=20_000, help="classify_one calls per timed run")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs of each version (median)")
    parser.add_argument("--method", default="waa")
    arguments = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    labels = rng.integers(-1, 11, size=(512, 512)).astype(np.int8)
    versions = {"current": current, f"baseline {arguments.baseline}": _baseline_module(arguments.baseline)}
    slices = {name: _slice(module, labels) for name, module in versions.items()}
    x = rng.uniform(-0.1, 2.1, arguments.states)
    v = rng.uniform(-7, 7, arguments.states)
    xs, vs = x[: arguments.calls].tolist(), v[: arguments.calls].tolist()
    batch = {name: [] for name in versions}
    scalar = {name: [] for name in versions}
    answers = {}
    for name, atlas_slice in slices.items():  # compile / load numba's cache
        answers[name] = atlas_slice.classify(x, v, orbit="P11", method=arguments.method)
        atlas_slice.classify_one(0.1, 0.0, orbit="P11", method=arguments.method)
    for repeat in range(arguments.repeats):
        for name in (list(versions) if repeat % 2 else list(reversed(versions))):
            atlas_slice = slices[name]
            started = time.perf_counter()
            atlas_slice.classify(x, v, orbit="P11", method=arguments.method)
            batch[name].append(arguments.states / (time.perf_counter() - started) / 1e6)
            one = atlas_slice.classify_one
            started = time.perf_counter()
            for xi, vi in zip(xs, vs):
                one(xi, vi, orbit="P11", method=arguments.method)
            scalar[name].append((time.perf_counter() - started) / arguments.calls * 1e6)
    (new, old) = answers.values()
    assert all(np.array_equal(a, b) for a, b in zip(new, old)), "the versions answer differently"
    rows = {name: (statistics.median(batch[name]), statistics.median(scalar[name])) for name in versions}
    (new_batch, new_one), (old_batch, old_one) = rows.values()
    print(f"Query A/B, method {arguments.method}, 512 x 512 slice, medians of {arguments.repeats} alternating runs:")
    print("| version | classify [M states/s] | classify_one [us] |")
    print("|---|---|---|")
    for name, (throughput, latency) in rows.items():
        print(f"| {name} | {throughput:.1f} | {latency:.2f} |")
    print(f"| ratio current / baseline | {new_batch / old_batch:.3f} | {new_one / old_one:.3f} |")
    return {"batch_ratio": new_batch / old_batch, "scalar_ratio": new_one / old_one}


if __name__ == "__main__":
    main()
