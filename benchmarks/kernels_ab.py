"""A/B of the tile kernel against another checkout, in one process (``python -m benchmarks.kernels_ab --baseline DIR``).

DIR is another checkout, e.g. ``git worktree add /tmp/baseline <commit>``; its ``kernels`` folder
is imported as a package of its own name, ``baseline_kernels`` (the kernels use relative imports only,
so nothing of it resolves to the current package). Both kernels compute the reference
512 x 512 grid at phase 0.75 on one thread, alternating in the same process, so machine drift hits
both alike; the script checks that labels and steps are bit-identical and prints the medians and
their ratio.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="checkout of the baseline (its kernels/ folder is imported)")
    parser.add_argument("--repeats", type=int, default=12, help="timed calls of each kernel (default 12)")
    arguments = parser.parse_args()
    folder = Path(arguments.baseline) / "kernels"
    spec = importlib.util.spec_from_file_location("baseline_kernels", folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    previous = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = previous
    spec.loader.exec_module(previous)
    from basin_atlas import kernels as current

    versions = {"basin_atlas.kernels": current, "previous kernels": previous}
    grids = {name: module.default_grid() for name, module in versions.items()}
    results, runs = {}, {name: [] for name in versions}
    for name, module in versions.items():  # compile or load from numba's cache first
        results[name] = module.simulate_tile(*grids[name])
    for repeat in range(arguments.repeats):
        for name in (list(versions) if repeat % 2 else list(reversed(versions))):
            started = time.perf_counter()
            results[name] = versions[name].simulate_tile(*grids[name])
            runs[name].append(time.perf_counter() - started)
    (label, steps), (old_label, old_steps) = results.values()
    identical = np.array_equal(label, old_label) and np.array_equal(steps, old_steps)
    print(f"512 x 512 reference tile, 1 thread, {arguments.repeats} alternating calls each; bit-identical: {identical}\n")
    print("| kernels | median [s] | runs [s] |\n|---|---|---|")
    for name, times in runs.items():
        print(f"| {name} | {statistics.median(times):.3f} | {', '.join(f'{t:.3f}' for t in times)} |")
    ratio = statistics.median(runs["basin_atlas.kernels"]) / statistics.median(runs["previous kernels"])
    print(f"\ntime ratio current / previous: {ratio:.3f}")
    if not identical:
        raise SystemExit("labels or steps differ from the previous kernels")


if __name__ == "__main__":
    main()
