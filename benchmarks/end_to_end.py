"""End to end: certified against model classification as whole CLI builds, wall time, in one run.

``python -m benchmarks.end_to_end`` times ``basin-atlas build`` (a fresh interpreter each, interpreter
start included, ``--workers 1``, a fresh store each) of the reference spec in both modes:

* 64 x 64 and 512 x 512 (one parameter point);
* a 16-slice restitution sweep (e = 0.6 .. 0.9) at 512 x 512 (``--sweep-n`` to shrink it);
* ``python -c "import numpy, numba, zarr, xarray, dask"``: the bare import of the stack, the floor of
  the 64 x 64 build (target: that build within 0.8 s of it).

Rounds alternate the order of the measurements (forward, then backward) so that the drift of a
shared machine hits each alike; medians of ``--repeats`` rounds after one untimed warm-up round,
which also fills numba's on-disk cache and the certificate cache.  Certified builds read their
certificates from the user cache (``pipeline.certificates``: paid once per parameter point and
kernels version); the ``certified, cold`` rows give each build an empty cache of its own, so they
pay every proof (on the driver, or as parallel tasks on the build's pool).

Targets (issue 25): certified >= 2x model at 512^2, >= 2.5x on the sweep, never slower at 64^2; the
64^2 build within 0.8 s of the bare import.  Only ratios and differences measured in this same run
mean anything on a loaded machine.  The CPU column (user + system time of the child process) is
printed beside the wall medians: other processes' load inflates wall time far more than CPU time.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ._timing import interleaved

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"
SWEEP = tuple(round(0.6 + 0.02 * i, 2) for i in range(16))
BARE_IMPORT = "import numpy, numba, zarr, xarray, dask"


def _spec(directory: Path, name: str, n: int, classification: str, sweep: tuple = ()) -> Path:
    """The reference spec on an n x n grid in the given mode (and restitution sweep), written to ``directory``."""
    text = REFERENCE_SPEC.read_text(encoding="utf-8").replace("n = 512 }", f"n = {n} }}")
    text = text.replace('classification = "model"', f'classification = "{classification}"')
    if sweep:
        text = text.replace("[sweep]", '[sweep]\n"model.restitution" = [' + ", ".join(map(str, sweep)) + "]", 1)
    path = directory / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _command(spec: Path, store: Path) -> list[str]:
    executable = Path(sys.executable).with_name("basin-atlas")
    prefix = [str(executable)] if executable.exists() else [sys.executable, "-m", "basin_atlas.workflows.cli"]
    return [*prefix, "--log-level", "warning", "build", str(spec), "--store", str(store), "--workers", "1",
            "--no-progress"]


def _runner(command_for, environment, cpu: list):
    """A measurement: one fresh process, a fresh store (and, for cold runs, a fresh cache) each call.

    Each call appends the child's CPU seconds (user + system) to ``cpu``.
    """
    counter = iter(range(1_000_000))

    def run():
        command = command_for(next(counter))
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(command, env=environment(), capture_output=True, text=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        if done.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed:\n{done.stdout}\n{done.stderr}")

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (default 3)")
    parser.add_argument("--small-n", type=int, default=64, help="grid points per axis of the small build (default 64)")
    parser.add_argument("--large-n", type=int, default=512, help="grid points per axis of the large build (default 512)")
    parser.add_argument("--sweep-n", type=int, default=512, help="grid points per axis of the sweep (default 512)")
    parser.add_argument("--no-cold", action="store_true", help="skip the cold-cache certified rows")
    arguments = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="basin-atlas-e2e-"))
    cache = scratch / "cache"
    base_environment = {**os.environ, "BASIN_ATLAS_CACHE_DIR": str(cache)}
    cold_dirs = iter(range(1_000_000))
    try:
        small, large = f"{arguments.small_n}^2", f"{arguments.large_n}^2"
        cases = {small: (arguments.small_n, ()), large: (arguments.large_n, ()),
                 f"sweep 16 x {arguments.sweep_n}^2": (arguments.sweep_n, SWEEP)}
        cpu: dict[str, list] = {}
        measurements = {"bare import": _runner(lambda i: [sys.executable, "-c", BARE_IMPORT], lambda: base_environment,
                                               cpu.setdefault("bare import", []))}
        for label, (n, sweep) in cases.items():
            for mode in ("model", "certified"):
                spec = _spec(scratch, f"{'sweep' if sweep else 'one'}-{n}-{mode}", n, mode, sweep)
                measurements[f"{label} {mode}"] = _runner(
                    lambda i, spec=spec: _command(spec, scratch / f"{spec.stem}-{i}.zarr"), lambda: base_environment,
                    cpu.setdefault(f"{label} {mode}", []))
                if mode == "certified" and not arguments.no_cold:
                    measurements[f"{label} certified, cold"] = _runner(
                        lambda i, spec=spec: _command(spec, scratch / f"{spec.stem}-cold-{i}.zarr"),
                        lambda: {**base_environment, "BASIN_ATLAS_CACHE_DIR": str(scratch / f"cold-{next(cold_dirs)}")},
                        cpu.setdefault(f"{label} certified, cold", []))
        started = time.perf_counter()
        interleaved(measurements, 1)  # warm-up: numba's cache, the certificate cache, the page cache
        load_before = os.getloadavg()[0]
        for values in cpu.values():
            values.clear()
        times = interleaved(measurements, arguments.repeats)
        median = {name: statistics.median(values) for name, values in times.items()}
        cpu_median = {name: statistics.median(values) for name, values in cpu.items()}
        print(f"\n{arguments.repeats} alternating rounds after a warm-up round, --workers 1, "
              f"{os.cpu_count()} cores, load average {load_before:.1f} before the timed rounds and "
              f"{os.getloadavg()[0]:.1f} after, {time.perf_counter() - started:.0f} s in all\n")
        print("| build | median wall [s] | median CPU [s] | runs, wall [s] |\n|---|---|---|---|")
        for name, values in times.items():
            print(f"| {name} | {median[name]:.2f} | {cpu_median[name]:.2f} | {', '.join(f'{t:.2f}' for t in values)} |")
        print("\n| comparison (same run) | value | target |\n|---|---|---|")
        for label in cases:
            ratio = median[f"{label} model"] / median[f"{label} certified"]
            target = {small: ">= 1.0", large: ">= 2.0"}.get(label, ">= 2.5")
            print(f"| {label}: model / certified | {ratio:.2f}x | {target} |")
            cpu_ratio = cpu_median[f"{label} model"] / cpu_median[f"{label} certified"]
            print(f"| {label}: model / certified, CPU time | {cpu_ratio:.2f}x | (for comparison) |")
            if not arguments.no_cold:
                cold = median[f"{label} model"] / median[f"{label} certified, cold"]
                print(f"| {label}: model / certified (cold certificate cache) | {cold:.2f}x | (paid once) |")
        for mode in ("model", "certified"):
            difference = median[f"{small} {mode}"] - median["bare import"]
            print(f"| {small} {mode} build - bare import | {difference:+.2f} s | <= 0.8 s |")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
