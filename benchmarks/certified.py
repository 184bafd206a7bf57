"""Certified vs model classification, same run (``python -m benchmarks.certified``).

Times ``simulate_tile`` on one thread over the reference grid at phase 0.75 and over a 4-slice
restitution sweep (e = 0.6, 0.7, 0.8, 0.9), alternating the two modes call by call so machine
drift hits both alike; prints medians, grid points/s/core, the same-run ratio, the mean ``steps``,
and the prover's wall and CPU time per parameter point (uncached, median of ``--prover-repeats``).  It checks MODEL.md 9 on the way: labels are
identical wherever "model" decides, and differ elsewhere only by a certified orbit.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from basin_atlas import kernels
from basin_atlas.kernels import ModelParameters, SimulationSettings, default_grid, simulate_tile
from basin_atlas.kernels.certify import prove_certificates

MODES = {"model": SimulationSettings(), "certified": SimulationSettings(classification="certified")}
SWEEP = (0.6, 0.7, 0.8, 0.9)


def _check(model, certified):
    unresolved = model[0] == kernels.LABEL_CODES["UNRESOLVED"]
    if not np.array_equal(model[0][~unresolved], certified[0][~unresolved]):
        raise SystemExit("certified labels differ from model labels where model decides")
    orbits = [kernels.LABEL_CODES[name] for name in kernels.ORBIT_NAMES] + [kernels.LABEL_CODES["UNRESOLVED"]]
    if not np.all(np.isin(certified[0][unresolved], orbits)):
        raise SystemExit("certified gives a non-orbit label where model is UNRESOLVED")


def _case(name, params_list, n, repeats):
    x, v = default_grid(nx=n, nv=n)
    for params in params_list:  # prove and compile outside the timings
        for settings in MODES.values():
            simulate_tile(x[:2], v[:2], params, 0.75, settings)
    runs = {mode: [] for mode in MODES}
    results = {}
    for repeat in range(repeats):
        for mode in (list(MODES) if repeat % 2 else list(reversed(MODES))):
            started = time.perf_counter()
            results[mode] = [simulate_tile(x, v, params, 0.75, MODES[mode]) for params in params_list]
            runs[mode].append(time.perf_counter() - started)
    for model, certified in zip(results["model"], results["certified"], strict=True):
        _check(model, certified)
    points = n * n * len(params_list)
    print(f"\n{name}: {len(params_list)} slice(s) of {n} x {n}, 1 thread, {repeats} alternating calls per mode\n")
    print("| mode | median [s] | k points/s/core | mean steps (in R) |\n|---|---|---|---|")
    for mode, times in runs.items():
        steps = np.concatenate([s[lab >= 0] for lab, s in results[mode]])
        print(f"| {mode} | {statistics.median(times):.3f} | {points / statistics.median(times) / 1e3:.0f} | "
              f"{steps.mean():.1f} |")
    ratio = statistics.median(runs["model"]) / statistics.median(runs["certified"])
    print(f"\nspeed-up certified / model (same run): {ratio:.2f}x")
    return ratio


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=512, help="grid points per axis (default 512)")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per mode (default 5)")
    parser.add_argument("--prover-repeats", type=int, default=3, help="uncached proofs per parameter point (median)")
    arguments = parser.parse_args()
    print("| restitution | prover wall [s] | prover CPU [s] | certified orbits (radius) |\n|---|---|---|---|")
    for e in SWEEP:
        params = ModelParameters(restitution=e)
        kernels.orbit_catalogue(params, MODES["certified"])
        walls, cpus = [], []
        for _ in range(arguments.prover_repeats):
            started, cpu = time.perf_counter(), time.process_time()
            certificates = prove_certificates(params, MODES["certified"])
            walls.append(time.perf_counter() - started)
            cpus.append(time.process_time() - cpu)
        elapsed, cpu = statistics.median(walls), statistics.median(cpus)
        proven = ", ".join(f"{c.orbit}/{c.impact} ({c.radius:.3g})" for c in certificates if c.radius > 0)
        print(f"| {e} | {elapsed:.2f} | {cpu:.2f} | {proven} |")
    _case("reference (e = 0.8, phase 0.75)", [ModelParameters()], arguments.n, arguments.repeats)
    _case("restitution sweep e = 0.6-0.9", [ModelParameters(restitution=e) for e in SWEEP], arguments.n,
          max(1, arguments.repeats // 2))


if __name__ == "__main__":
    main()
