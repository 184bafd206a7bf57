"""Start-up benchmark: what a user waits for before basin-atlas does any work.

Run ``python -m benchmarks.startup --store reference.zarr`` (build it first with
``basin-atlas build reference --store reference.zarr``). Each measurement is a fresh interpreter,
timed end to end with ``time.perf_counter`` around ``subprocess.run``; medians of ``--repeats``:

* ``basin-atlas --help`` (target <= 0.5 s);
* ``basin-atlas info STORE`` (target <= 1.5 s);
* ``import basin_atlas`` + ``basin_atlas.open(STORE)`` + one ``classify_one`` (target <= 1.5 s);
* ``python -c pass``: the interpreter alone, the floor under all three.

With ``--baseline DIR`` (a checkout of the previous layout, with top-level ``kernels``,
``pipeline``, ``atlas`` and ``workflows``) the same three are timed for it in the same rounds,
alternating, so the ratio is free of machine drift.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path


def _first_slice(store: str) -> dict[str, float]:
    """The parameter and phase values of the store's first slice (read once, here, not in the timed runs)."""
    import xarray as xr

    dataset = xr.open_zarr(store, chunks=None)
    dims = ("restitution", "apex_height", "impact_acceleration", "stroke", "chaos_acceleration", "phase")
    return {dim: float(dataset[dim].values[0]) for dim in dims}


def _query_code(store: str, package: str) -> str:
    opener = "import basin_atlas as b; a = b.open" if package == "basin_atlas" else "import atlas as b; a = b.open"
    return (f"{opener}({store!r}); s = a.slice(**{_first_slice(store)!r}); "
            "s.classify_one(0.05, -0.5, orbit='P11', method='ra')")


def commands(store: str, baseline: str | None) -> dict[str, tuple[list[str], dict]]:
    """Name -> (argv, extra environment) of every measured command."""
    cli = shutil.which("basin-atlas") or str(Path(sys.executable).with_name("basin-atlas"))
    table = {
        "python -c pass": ([sys.executable, "-c", "pass"], {}),
        "basin-atlas --help": ([cli, "--help"], {}),
        "basin-atlas info STORE": ([cli, "info", store], {}),
        "import + open + classify_one": ([sys.executable, "-c", _query_code(store, "basin_atlas")], {}),
    }
    if baseline:
        old_cli = [sys.executable, "-c", "import sys; from workflows.cli import main; sys.argv[0] = 'basin-atlas'; main()"]
        env = {"PYTHONPATH": baseline}
        table |= {
            "baseline: basin-atlas --help": ([*old_cli, "--help"], env),
            "baseline: basin-atlas info STORE": ([*old_cli, "info", store], env),
            "baseline: import + open + classify_one": ([sys.executable, "-c", _query_code(store, "atlas")], env),
        }
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", required=True, help="a built atlas, e.g. reference.zarr")
    parser.add_argument("--repeats", type=int, default=7, help="rounds (default 7); the median is reported")
    parser.add_argument("--baseline", help="checkout of the previous layout to compare against in the same rounds")
    arguments = parser.parse_args()
    table = commands(arguments.store, arguments.baseline)
    times: dict[str, list[float]] = {name: [] for name in table}
    for round_number in range(arguments.repeats + 1):  # round 0 warms file caches and numba's cache
        order = list(table) if round_number % 2 else list(reversed(table))
        for name in order:
            argv, extra = table[name]
            started = time.perf_counter()
            result = subprocess.run(argv, env={**os.environ, **extra}, capture_output=True, text=True, cwd="/")
            elapsed = time.perf_counter() - started
            if result.returncode != 0:
                raise SystemExit(f"{name} failed:\n{result.stderr}")
            if round_number:
                times[name].append(elapsed)
    print(f"Start-up times, median of {arguments.repeats} fresh interpreters [s]\n")
    print("| command | median [s] | runs [s] |\n|---|---|---|")
    for name, runs in times.items():
        print(f"| {name} | {statistics.median(runs):.3f} | {', '.join(f'{run:.2f}' for run in runs)} |")
    if arguments.baseline:
        print("\n| command | new / baseline |\n|---|---|")
        for name in table:
            if not name.startswith("baseline") and f"baseline: {name}" in times:
                ratio = statistics.median(times[name]) / statistics.median(times[f"baseline: {name}"])
                print(f"| {name} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
