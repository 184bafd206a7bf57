"""Benchmarks of the reliability study and the planner on a real atlas.

Run ``python -m benchmarks.planning --store reference.zarr`` (build it first with
``basin-atlas build workflows/specs/reference.toml --store reference.zarr``).  It measures:

* the full Table 3.1 evaluation (100 trials x 5 orbits x 5 methods, no noise), median of runs;
* planning one 4-ball pattern with an atlas method: compute time per simulated second covered
  (target < 1 %), over several seeds;
* one "direct" decision for 4 balls (simulate each ball's candidate switch), against the 0.22 s
  between chaos bottom points;
* optionally (``--patterns``) the 125-pattern study with 20 seeds (target < 10 minutes).
"""

import argparse
import statistics
import time

import numpy as np

from basin_atlas import atlas, kernels
from basin_atlas.atlas.evaluation import reliability_study
from basin_atlas.atlas.model import atlas_model
from basin_atlas.atlas.patterns import pattern_study
from basin_atlas.atlas.planner import plan
from basin_atlas.atlas.switching import SwitchPoint

from ._timing import timed_runs


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", required=True)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--patterns", action="store_true", help="also time the 125-pattern x 20-seed study")
    args = parser.parse_args(argv)
    opened = atlas.open(args.store)
    rows = []

    reliability_study(opened, trials=5, give_up=10.0)  # compile and load the slice first
    evaluation_time, _, study = timed_runs(lambda: reliability_study(opened, trials=100, seed=0), args.repeats)
    rows.append(("Table 3.1 evaluation, 100 trials x 5 orbits x 5 methods, no noise [s]", evaluation_time))

    pattern = "P11,P12A,P12B,P13"
    ratios, plan_times = [], []
    for seed in range(8):
        start = time.perf_counter()
        result = plan(opened, pattern, method="ra", seed=seed)
        elapsed = time.perf_counter() - start
        covered = result.attempts[-1].switch_time if result.attempts else result.chaos_start + result.give_up
        ratios.append(elapsed / covered)
        plan_times.append(elapsed)
    rows.append((f"plan {pattern} (RA): compute / simulated time, median of 8 seeds [%]", 100 * statistics.median(ratios)))
    rows.append((f"plan {pattern} (RA): compute per plan, median [s]", statistics.median(plan_times)))

    selection = opened.slice(phase=0.75).selection
    params, settings = atlas_model(opened, selection)
    switch = SwitchPoint(params, settings, 0.75)
    rng = np.random.default_rng(0)
    xs = -params.stroke + rng.uniform(0.05, 1.0, (200, 4))
    vs = rng.uniform(-2, 2, (200, 4))
    switch.outcome(xs[0], vs[0])
    start = time.perf_counter()
    for x, v in zip(xs, vs):
        switch.outcome(x, v)
    direct = (time.perf_counter() - start) / len(xs)
    chaos_period = kernels.chaos_trajectory(params.stroke, params.chaos_acceleration).period
    rows.append(("one direct decision for 4 balls (simulate 4 switches) [ms]", 1e3 * direct))
    rows.append(("  as a fraction of the time between chaos bottom points (0.22 s) [%]", 100 * direct / chaos_period))

    if args.patterns:
        start = time.perf_counter()
        patterns = pattern_study(opened, seeds=20, method="ra")
        rows.append(("125 patterns x 20 seeds (RA) [s]", time.perf_counter() - start))
        rows.append(("  patterns with success rate >= 0.5", sum(r.success_rate >= 0.5 for r in patterns.rows)))

    print(f"Planning benchmarks on {args.store} (median of {args.repeats} runs where repeated)\n")
    print("| quantity | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value:.3g} |")
    print("\nTable 3.1 (reliability / mean switching time [s]):\n")
    print(study.to_markdown())


if __name__ == "__main__":
    main()
