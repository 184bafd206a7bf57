"""A/B of the working tree against a git revision: kernel, build and query speed through the public API.

``python -m benchmarks.ab --baseline REV [--rounds 5]``

Each version is laid out as it installs (``tests/import_contract.py``: the package folders copied
into ``basin_atlas/``) in a folder of its own, the baseline from ``git archive REV``. Every
measurement runs in a fresh interpreter whose ``PYTHONPATH`` is that folder, so the two versions
never share a module, and only the public API is called (``basin_atlas.kernels.simulate_tile``,
``basin_atlas.build``, ``basin_atlas.open(...).slice(...).classify``), which a refactor keeps. The
versions alternate within each round, and the round order reverses every other round, so machine
drift hits both alike. Reported: the median of each version over the rounds and the median of the
same-round ratios current / baseline (1.00 = unchanged; below 1 = faster).

Workloads (each interpreter warms up untimed first: numba's cache, imports, file caches):

- ``kernel``: one ``simulate_tile`` call over the reference 512 x 512 grid, one numba thread;
- ``build``: ``basin_atlas.build`` of the reference atlas (512 x 512) into a fresh store, 2 workers;
- ``query``: batch ``classify`` of 1,000,000 states (RA, P11) and 20,000 scalar ``classify_one`` calls
  on one slice of a reference atlas built once per version.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]

#: The code each fresh interpreter runs: argv[1] the workload, argv[2] a scratch folder; prints seconds as JSON.
WORKLOAD = r'''
import json, sys, time, uuid
from pathlib import Path
import numpy as np
import basin_atlas
from basin_atlas import kernels

workload, scratch, repeats = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
spec = basin_atlas.load_spec("reference")

def median_seconds(function, repeats):
    function()  # warm-up, untimed
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return sorted(times)[len(times) // 2]

result = {}
if workload == "kernel":
    grid = kernels.default_grid()
    result["kernel_s"] = median_seconds(lambda: kernels.simulate_tile(*grid), repeats)
elif workload == "build":
    # A fresh store name every call: a name reused across interpreters would time a resume.
    result["build_s"] = median_seconds(
        lambda: basin_atlas.build(spec, scratch / f"atlas-{uuid.uuid4().hex}.zarr", workers=2, progress=False),
        repeats)
elif workload == "query":
    store = scratch / "query.zarr"
    if not store.exists():
        basin_atlas.build(spec, store, workers=2, progress=False)
    atlas_slice = basin_atlas.open(store).slice(phase=spec.phases[0])
    rng = np.random.default_rng(0)
    x, v = rng.uniform(0.0, 1.5, 1_000_000), rng.uniform(-5.0, 5.0, 1_000_000)
    result["classify_batch_s"] = median_seconds(lambda: atlas_slice.classify(x, v, orbit="P11", method="ra"), repeats)
    points = list(zip(x[:20_000].tolist(), v[:20_000].tolist()))
    result["classify_one_20k_s"] = median_seconds(
        lambda: [atlas_slice.classify_one(a, b, orbit="P11", method="ra") for a, b in points], repeats)
print(json.dumps(result))
'''


def _lay_out_package():
    """``lay_out_package(source_root, destination)`` of tests/import_contract.py (the one copy of the layout rule)."""
    spec = importlib.util.spec_from_file_location("import_contract", REPOSITORY / "tests" / "import_contract.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.lay_out_package


def prepare(baseline: str, scratch: Path) -> dict[str, Path]:
    """Lay out the working tree and ``baseline`` (a git revision) as installed packages under ``scratch``."""
    lay_out = _lay_out_package()
    source = scratch / "baseline-source"
    source.mkdir()
    archive = subprocess.run(["git", "-C", str(REPOSITORY), "archive", baseline], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(source)], input=archive, check=True)
    versions = {"current": REPOSITORY, f"baseline {baseline}": source}
    layouts = {}
    for name, root in versions.items():
        layouts[name] = scratch / f"layout-{len(layouts)}"
        lay_out(layouts[name], root=root)
    return layouts


def run_workload(layout: Path, workload: str, scratch: Path, repeats: int) -> dict[str, float]:
    """Run ``workload`` once in a fresh interpreter on the package laid out in ``layout``."""
    environment = {**os.environ, "PYTHONPATH": str(layout), "NUMBA_NUM_THREADS": "1"}
    scratch.mkdir(exist_ok=True)
    output = subprocess.run([sys.executable, "-c", WORKLOAD, workload, str(scratch), str(repeats)], cwd=layout,
                            env=environment, check=True, capture_output=True, text=True).stdout
    return json.loads(output.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="HEAD~1", help="git revision of the baseline (default HEAD~1)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds (fresh interpreters) per workload")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls inside each interpreter (their median)")
    parser.add_argument("--workloads", default="kernel,build,query", help="comma-separated: kernel, build, query")
    arguments = parser.parse_args(argv)
    workloads = arguments.workloads.split(",")
    with tempfile.TemporaryDirectory(prefix="basin-atlas-ab-") as folder:
        scratch = Path(folder)
        layouts = prepare(arguments.baseline, scratch)
        names = list(layouts)
        runs: dict[str, dict[str, list[float]]] = {name: {} for name in names}
        for workload in workloads:
            for round_number in range(arguments.rounds):
                for name in names if round_number % 2 == 0 else names[::-1]:
                    result = run_workload(layouts[name], workload, scratch / f"{workload}-{names.index(name)}",
                                          arguments.repeats)
                    for key, seconds in result.items():
                        runs[name].setdefault(key, []).append(seconds)
    current, baseline = names
    print(f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"{arguments.rounds} interleaved rounds, median of {arguments.repeats} calls per round.\n")
    print(f"| measurement | {current} median [s] | {baseline} median [s] | same-round ratio current / baseline |")
    print("|---|---|---|---|")
    summary = {}
    for key in runs[current]:
        ratio = statistics.median(a / b for a, b in zip(runs[current][key], runs[baseline][key]))
        summary[key] = {"current": runs[current][key], "baseline": runs[baseline][key], "ratio": ratio}
        print(f"| {key} | {statistics.median(runs[current][key]):.4f} | {statistics.median(runs[baseline][key]):.4f} "
              f"| {ratio:.3f} |")
    return summary


if __name__ == "__main__":
    main()
