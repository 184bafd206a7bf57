"""The online planner's decision screen, compiled: interpolated saturated basin margins (issue 20).

For each ball the planner consults the restitution slices its estimate spans; per slice the
stacked margins ``(phases, orbits, nx, nv)`` (int8 cells, capped) are bilinearly interpolated at
the ball's measured state and divided by the cap, giving a score in 0..1 per orbit.  The slices
are either weighed (linear in e) or must agree (the least is kept).  One candidate decided per
call must cost well under the 0.1 ms real-time budget, which numpy's per-call overhead does not
allow; these kernels give the same numbers as the planner's numpy form, operation for operation.
"""

import math

import numpy as np

from ._numba import jit

__all__ = ["accumulate_screen", "best_assignment_scores"]


@jit
def accumulate_screen(stack, x0, dx, v0, dv, caps, phase_index, x, v, balls, weights, scores, least):
    """Add one restitution slice's screen scores of ``balls`` into ``scores`` (weighed) or ``least`` (agree).

    Args:
        stack: (phases, orbits, nx, nv) int8 capped margins [cells] of the slice.
        x0, dx, v0, dv: the grid's first node and spacing [m, m/s].
        caps: (orbits,) float margin caps [cells].
        phase_index: (n,) int64 phase of each candidate.
        x, v: (balls, n) measured states [m, m/s].
        balls: (m,) int64 rows of ``x`` that consult this slice; weights: (m,) their weights (NaN: take the least).
        scores, least: (balls, orbits, n) float accumulators, updated in place.
    """
    nx, nv = stack.shape[2], stack.shape[3]
    for r in range(balls.shape[0]):
        b = balls[r]
        w = weights[r]
        for k in range(x.shape[1]):
            fx = (x[b, k] - x0) / dx
            fv = (v[b, k] - v0) / dv
            # Compare in floats first: a state far off the grid must not overflow the index.
            inside = fx >= 0.0 and fv >= 0.0 and fx < nx - 1 and fv < nv - 1
            i = int(math.floor(fx)) if inside else 0
            j = int(math.floor(fv)) if inside else 0
            wx, wv = fx - i, fv - j
            w00, w10 = (1 - wx) * (1 - wv), wx * (1 - wv)
            w01, w11 = (1 - wx) * wv, wx * wv
            p = phase_index[k]
            for o in range(stack.shape[1]):
                m = 0.0
                if inside:
                    m = stack[p, o, i, j] * w00
                    m += stack[p, o, i + 1, j] * w10
                    m += stack[p, o, i, j + 1] * w01
                    m += stack[p, o, i + 1, j + 1] * w11
                    m = m / caps[o]
                if math.isnan(w):
                    least[b, o, k] = min(least[b, o, k], m)
                else:
                    scores[b, o, k] += w * m


@jit
def best_assignment_scores(scores, assignment_index, out):
    """Per candidate, the best assignment's least ball score: max over assignments of min over balls.

    Args:
        scores: (balls, orbits, n) screen scores; assignment_index: (assignments, balls) int64 orbit per ball.
        out: (n,) float, written.
    """
    for k in range(scores.shape[2]):
        best = -np.inf
        for a in range(assignment_index.shape[0]):
            low = np.inf
            for b in range(assignment_index.shape[1]):
                low = min(low, scores[b, assignment_index[a, b], k])
            best = max(best, low)
        out[k] = best
