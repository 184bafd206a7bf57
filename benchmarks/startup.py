"""Start-up benchmark: what a user waits for before basin-atlas does any work.

Run ``python -m benchmarks.startup --store reference.zarr`` (build it first with
``basin-atlas build reference --store reference.zarr``). Each measurement is a fresh interpreter,
timed end to end with ``time.perf_counter`` around ``subprocess.run``; medians of ``--repeats``:

* ``basin-atlas --help`` (target <= 0.5 s) and ``basin-atlas build --help`` (no numba: about the same);
* ``basin-atlas info STORE`` (target <= 1.5 s);
* ``import basin_atlas`` + ``basin_atlas.open(STORE)`` + one ``classify_one`` (target <= 1.5 s);
* ``basin-atlas build`` of a 64 x 64 atlas (the reference spec on a 64 x 64 grid) into a fresh
  store, interpreter start included (target <= 2.5 s);
* ``python -c pass``: the interpreter alone, the floor under all of them.

With ``--baseline DIR`` (a checkout of an earlier version: this layout, with ``basin_atlas/``
and the four package folders, e.g. ``git archive COMMIT | tar -x -C DIR``; or the layout before
it, with top-level ``kernels``, ``pipeline``, ``atlas`` and ``workflows``) the same commands are
timed for it in the same rounds, alternating, so the ratio is free of machine drift.

The build rows also count numba compilations (``NUMBA_DEBUG_CACHE``: "data saved" lines) after
round 0: with numba's on-disk cache warm, a build compiles nothing.
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"


def _first_slice(store: str) -> dict[str, float]:
    """The parameter and phase values of the store's first slice (read once, here, not in the timed runs)."""
    import xarray as xr

    dataset = xr.open_zarr(store, chunks=None)
    dims = ("restitution", "apex_height", "impact_acceleration", "stroke", "chaos_acceleration", "phase")
    return {dim: float(dataset[dim].values[0]) for dim in dims}


def _small_spec(directory: Path) -> str:
    """The reference spec on a 64 x 64 grid, written to ``directory``."""
    text = REFERENCE_SPEC.read_text(encoding="utf-8").replace("n = 512 }", "n = 64 }")
    path = directory / "reference-64.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


def _package_layout(baseline: str, scratch: Path) -> tuple[str, str]:
    """(PYTHONPATH, package prefix) that import ``baseline``'s code instead of this checkout's.

    A checkout of this layout maps ``basin_atlas.kernels`` to ``kernels/`` (pyproject
    package-dir); a folder of symlinks rebuilds that package from the checkout's files.
    """
    root = Path(baseline).resolve()
    if not (root / "basin_atlas" / "__init__.py").exists():
        return str(root), ""  # the layout before: top-level kernels, pipeline, atlas, workflows
    package = scratch / "baseline-package" / "basin_atlas"
    package.mkdir(parents=True, exist_ok=True)
    for name in ("__init__.py", "kernels", "pipeline", "atlas", "workflows"):
        link = package / name
        if not link.exists():
            link.symlink_to(root / "basin_atlas" / name if name == "__init__.py" else root / name)
    return str(package.parent), "basin_atlas."


def _query_code(store: str, package: str) -> str:
    opener = "import basin_atlas as b; a = b.open" if package == "basin_atlas" else "import atlas as b; a = b.open"
    return (f"{opener}({store!r}); s = a.slice(**{_first_slice(store)!r}); "
            "s.classify_one(0.05, -0.5, orbit='P11', method='ra')")


BUILD = "basin-atlas build (64 x 64 atlas)"


def commands(store: str, baseline: str | None, scratch: Path) -> dict[str, tuple[list[str], dict]]:
    """Name -> (argv, extra environment) of every measured command; ``{store}`` is a fresh store per run."""
    cli = shutil.which("basin-atlas") or str(Path(sys.executable).with_name("basin-atlas"))
    spec = _small_spec(scratch)
    build = ["--log-level", "warning", "build", spec, "--store", "{store}", "--no-progress"]
    table = {
        "python -c pass": ([sys.executable, "-c", "pass"], {}),
        "basin-atlas --help": ([cli, "--help"], {}),
        "basin-atlas build --help": ([cli, "build", "--help"], {}),
        "basin-atlas info STORE": ([cli, "info", store], {}),
        "import + open + classify_one": ([sys.executable, "-c", _query_code(store, "basin_atlas")], {}),
        BUILD: ([cli, *build], {}),
    }
    if baseline:
        path, prefix = _package_layout(baseline, scratch)
        old_cli = [sys.executable, "-c",
                   f"import sys; from {prefix}workflows.cli import main; sys.argv[0] = 'basin-atlas'; main()"]
        env = {"PYTHONPATH": path}
        table |= {
            "baseline: basin-atlas --help": ([*old_cli, "--help"], env),
            "baseline: basin-atlas build --help": ([*old_cli, "build", "--help"], env),
            "baseline: basin-atlas info STORE": ([*old_cli, "info", store], env),
            "baseline: import + open + classify_one": (
                [sys.executable, "-c", _query_code(store, "basin_atlas" if prefix else "atlas")], env),
        }
        if prefix:  # the layout before could not build in one command of this form
            table[f"baseline: {BUILD}"] = ([*old_cli, *build], env)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", required=True, help="a built atlas, e.g. reference.zarr")
    parser.add_argument("--repeats", type=int, default=7, help="rounds (default 7); the median is reported")
    parser.add_argument("--baseline", help="checkout of the previous layout to compare against in the same rounds")
    arguments = parser.parse_args()
    scratch_directory = tempfile.TemporaryDirectory(prefix="basin-atlas-startup-")
    scratch = Path(scratch_directory.name)
    table = commands(arguments.store, arguments.baseline, scratch)
    times: dict[str, list[float]] = {name: [] for name in table}
    compilations: dict[str, int] = {name: 0 for name in table if BUILD in name}
    stores = itertools.count()
    with scratch_directory:
        for round_number in range(arguments.repeats + 1):  # round 0 warms file caches and numba's cache
            order = list(table) if round_number % 2 else list(reversed(table))
            for name in order:
                argv, extra = table[name]
                argv = [part.replace("{store}", str(scratch / f"store-{next(stores)}.zarr")) for part in argv]
                environment = {**os.environ, **extra, **({"NUMBA_DEBUG_CACHE": "1"} if name in compilations else {})}
                started = time.perf_counter()
                result = subprocess.run(argv, env=environment, capture_output=True, text=True, cwd="/")
                elapsed = time.perf_counter() - started
                if result.returncode != 0:
                    raise SystemExit(f"{name} failed:\n{result.stderr}")
                if round_number:
                    times[name].append(elapsed)
                    if name in compilations:
                        compilations[name] += (result.stdout + result.stderr).count("[cache] data saved")
    print(f"Start-up times, median of {arguments.repeats} fresh interpreters [s]\n")
    print("| command | median [s] | runs [s] |\n|---|---|---|")
    for name, runs in times.items():
        print(f"| {name} | {statistics.median(runs):.3f} | {', '.join(f'{run:.2f}' for run in runs)} |")
    for name, count in compilations.items():
        print(f"\nnumba compilations in the timed runs of {name!r}: {count}")
    if arguments.baseline:
        print("\n| command | new / baseline |\n|---|---|")
        for name in table:
            if not name.startswith("baseline") and f"baseline: {name}" in times:
                ratio = statistics.median(times[name]) / statistics.median(times[f"baseline: {name}"])
                print(f"| {name} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
