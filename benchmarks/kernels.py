"""Kernel benchmark: impacts per second and grid points per second per core.

Run ``python -m benchmarks.kernels`` (add ``--repeats N``).  It times, in one process:

* the tile kernel on the reference 512 x 512 grid at phase 0.75, single-threaded (one core),
  counting OUTSIDE points, and with two threads on two halves of the grid (the kernels release
  the GIL, which is how dask threads run them);
* a baseline in the same run: the same exact solver with no early exit (always 100 impacts)
  and no skipping over pieces, i.e. the straightforward loop the issue compares against;
* the raw impact rate of one ball on the stabilizing trajectory.

Medians over the repeats are printed as a Markdown table.
"""

import argparse
import concurrent.futures
import math

import numpy as np

from basin_atlas.kernels import labels as L
from basin_atlas.kernels._numba import jit
from basin_atlas.kernels.balls import impact_sequence
from basin_atlas.kernels.designs import switched_paddle
from basin_atlas.kernels.simulate import bounce, in_region, locate_piece, next_impact, paddle_state
from basin_atlas.kernels.tile import default_grid, simulate_tile

from ._timing import timed_runs

# kernels.fingerprint.memoized_fingerprint: parsing and dumping the fingerprinted modules took about
# 0.1 s in every fresh interpreter, a tenth of a small build's start-up; the on-disk memo removes it.


@jit
def _baseline_tile(xs, vs, paddle, gravity, restitution, switch_position, height_limit, impacts, out):
    """Always simulate ``impacts`` impacts, scanning every piece (no jump), and record the last impact time."""
    for i in range(xs.shape[0]):
        for j in range(vs.shape[0]):
            if not in_region(xs[i], vs[j], switch_position, height_limit, gravity):
                out[i, j] = -1.0
                continue
            t0, x0, v0 = 0.0, xs[i], vs[j]
            p, offset = locate_piece(paddle, t0)
            contact = False
            for _ in range(impacts):
                t_hit, p, offset, found = next_impact(paddle, gravity, t0, x0, v0, contact, p, offset)
                if not found:
                    break
                px, pv = paddle_state(paddle, p, offset, t_hit)
                v_pre = v0 - gravity * (t_hit - t0)
                t0, x0, v0 = t_hit, px, bounce(restitution, v_pre, pv)
                contact = True
            out[i, j] = t0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--n", type=int, default=512, help="grid points per axis (default 512)")
    args = parser.parse_args(argv)

    x, v = default_grid(nx=args.n, nv=args.n)
    points = x.size * v.size
    paddle = switched_paddle(phase=0.75)
    table, n_prefix, period, _ = paddle.trajectory.kernel_args()
    no_skip = (table, n_prefix, period, math.inf)  # max_position inf: scan every piece

    simulate_tile(x[:4], v[:4])  # compile (or load from cache) outside the timings
    baseline_out = np.empty((x.size, v.size))
    _baseline_tile(x[:4], v[:4], no_skip, 9.81, 0.8, paddle.switch_position, 2.0, 100, baseline_out[:4, :4])

    label, steps = simulate_tile(x, v)
    inside = label != L.OUTSIDE
    one_core, one_runs, _ = timed_runs(lambda: simulate_tile(x, v), args.repeats)

    halves = (x[: x.size // 2], x[x.size // 2 :])
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        two_threads, _, _ = timed_runs(lambda: list(pool.map(lambda xs: simulate_tile(xs, v), halves)), args.repeats)

    baseline, _, _ = timed_runs(
        lambda: _baseline_tile(
            x, v, no_skip, 9.81, 0.8, paddle.switch_position, 2.0, 100, baseline_out
        ),
        max(1, args.repeats // 2),
    )

    design = paddle.design
    t_star = design.period / 2
    n_impacts = 1_000_000
    impact_sequence(design.trajectory, 0.0, 9.81 * t_star * 1.01, t0=0.0, max_impacts=10, rest_interval=0.0)
    impacts_time, _, _ = timed_runs(
        lambda: impact_sequence(design.trajectory, 0.0, 9.81 * t_star * 1.01, t0=0.0, max_impacts=n_impacts, rest_interval=0.0),
        args.repeats,
    )
    impacts_in_tile = int(steps[inside].sum())

    rows = [
        ("grid points / s / core (tile kernel, 1 thread)", points / one_core),
        ("grid points / s, 2 threads (2 cores)", points / two_threads),
        ("grid points / s / core, baseline (100 impacts always, piece scan)", points / baseline),
        ("speed-up over the baseline", baseline / one_core),
        ("impacts / s / core (single ball, stabilizing trajectory)", n_impacts / impacts_time),
        ("impacts / s / core inside the tile kernel (sum of steps / time)", impacts_in_tile / one_core),
        ("mean deciding impact over states in R", float(steps[inside].mean())),
        ("tile wall time, 1 thread [s]", one_core),
    ]
    print(f"Kernel benchmark: {args.n} x {args.n} reference grid at phase 0.75, median of {args.repeats} runs")
    print(f"(1-thread runs: {', '.join(f'{t:.3f}' for t in one_runs)} s)\n")
    print("| quantity | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value:,.3f} |" if value < 100 else f"| {name} | {value:,.0f} |")


if __name__ == "__main__":
    main()
