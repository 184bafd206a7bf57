"""Benchmark of the Chapter 2 and 4 studies: the feasibility sweep and one continuation branch.

Run ``python -m benchmarks.thesis``.  It prints a Markdown table of medians over ``--repeats`` runs
(after a warm-up that compiles the kernels): the feasibility sweep of ``--frequencies`` x ``--drops``
balls (drops, Newton refinement of every reached orbit and the catalogue cross-check; the
target is <= 30 s for 200 x 1000), and one P11 continuation branch of ``--steps`` steps over a_p
with its period doubling located (target <= 2 s for 1000 steps).
"""

import argparse

import numpy as np

from basin_atlas.atlas.feasibility import FEASIBILITY_KEYS, feasibility_study
from basin_atlas.atlas.study_spec import parse_study_spec
from basin_atlas.kernels.continuation import continue_orbit, orbit_fixed_point

from ._timing import timed_runs

FEASIBILITY_TARGET_S = 30.0
BRANCH_TARGET_S = 2.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frequencies", type=int, default=200)
    parser.add_argument("--drops", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    spec = parse_study_spec(f"[feasibility]\nfrequencies = {args.frequencies}\ndrops = {args.drops}\n",
                            {"feasibility": FEASIBILITY_KEYS})
    warm = parse_study_spec("[feasibility]\nfrequencies = 2\ndrops = 20\n", {"feasibility": FEASIBILITY_KEYS})
    feasibility_study(warm)
    sweep, _, result = timed_runs(lambda: feasibility_study(spec), args.repeats)
    start = orbit_fixed_point()
    values = np.linspace(-4.905, -12.0, args.steps)
    continue_orbit(start, "impact_acceleration", values[:10])
    branch_time, _, branch = timed_runs(lambda: continue_orbit(start, "impact_acceleration", values), args.repeats)
    print("| benchmark | median [s] | target [s] |")
    print("|---|---|---|")
    print(f"| feasibility sweep {args.frequencies} x {args.drops} drops | {sweep:.3f} | "
          f"{FEASIBILITY_TARGET_S * args.frequencies * args.drops / 200_000:.3f} |")
    print(f"| continuation branch {args.steps} steps (P11 over a_p) | {branch_time:.3f} | "
          f"{BRANCH_TARGET_S * args.steps / 1000:.3f} |")
    print(f"| problems in the sweep | {len(result.problems)} | 0 |")
    print(f"| events located on the branch | {len(branch.events)} | 1 |")


if __name__ == "__main__":
    main()
