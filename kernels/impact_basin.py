"""The non-local basin of a periodic orbit on the stabilizing trajectory's impact piece (thesis Sec. 4.2, Fig. 4.3).

An initial condition is the ball's state at its first impact on the stabilizing trajectory, in the
thesis's normalised coordinates (4.19, 4.20) relative to the orbit's impact:
``tau = t - t_bar`` [s] and ``w = (v^- - v_bar^-) / g`` [s].  It is iterated with the exact impact
map; it *converges at iteration i* when ``|tau_i| + |w_i| < epsilon`` for the first time (4.23),
measured against the nearest impact of the orbit's cycle (times folded by the paddle period).  The
bound (4.22) holds throughout: every impact must land on one of the pieces the orbit's own impacts
are on (for P1k the impact piece), and a rest (two impacts closer than the rest interval) or a
flight above the height limit is unstable as well.

Imports numpy, numba and math only, like every kernel.
"""

import math

import numpy as np

from ._numba import jit
from .simulate import bounce, locate_piece, next_impact, paddle_state

__all__ = ["NOT_AN_IMPACT", "LEFT_PIECE", "NOT_CONVERGED", "first_impact_kernel", "impact_basin_kernel"]

#: Codes of :func:`impact_basin_kernel` (iterations to converge are >= 0).
NOT_CONVERGED = -1   # stayed on the pieces but never within epsilon
LEFT_PIECE = -2      # an impact off the allowed pieces, a rest, or a flight above the height limit
NOT_AN_IMPACT = -3   # the initial condition is not an impact (the ball does not approach the paddle)


@jit
def _fold(t, start, period):
    return start + (t - start) - math.floor((t - start) / period) * period


@jit
def _distance(t, v_pre, orbit_times, orbit_v_pre, gravity, period):
    best = math.inf
    for j in range(orbit_times.shape[0]):
        tau = t - orbit_times[j]
        tau -= math.floor(tau / period + 0.5) * period
        d = abs(tau) + abs(v_pre - orbit_v_pre[j]) / gravity
        best = min(best, d)
    return best


@jit
def _allowed(t, windows, start, period):
    s = _fold(t, start, period)
    for j in range(windows.shape[0]):
        if s >= windows[j, 0] and s <= windows[j, 1]:
            return True
    return False


@jit
def impact_basin_kernel(paddle, gravity, restitution, rest_interval, height_limit, period, orbit_times, orbit_v_pre,
                        windows, taus, ws, epsilon, max_iterations, out):  # fmt: skip
    """``out[i, j]``: iterations until (taus[i], ws[j]) converges to the orbit, or a negative code (module docstring).

    ``paddle`` is the periodic stabilizing trajectory's ``kernel_args()`` (phase-0 frame, starting
    at ``windows``' frame start ``paddle[0][0, 0]``); ``orbit_times`` [s] / ``orbit_v_pre`` [m/s] the
    cycle's impacts; ``windows`` (m, 2) the allowed [start, end] impact times within one period.
    """
    start = paddle[0][0, 0]
    t_bar, v_bar = orbit_times[0], orbit_v_pre[0]
    for a in range(taus.shape[0]):
        for b in range(ws.shape[0]):
            t = t_bar + taus[a]
            v_pre = v_bar + gravity * ws[b]
            i, offset = locate_piece(paddle, t)
            x, u = paddle_state(paddle, i, offset, t)
            if not v_pre < u or not _allowed(t, windows, start, period):
                out[a, b] = NOT_AN_IMPACT
                continue
            code = NOT_CONVERGED
            if _distance(t, v_pre, orbit_times, orbit_v_pre, gravity, period) < epsilon:
                code = 0
            n = 1
            while code == NOT_CONVERGED and n <= max_iterations:
                v_post = bounce(restitution, v_pre, u)
                if v_post > 0.0 and x + 0.5 * v_post * v_post / gravity > height_limit:
                    code = LEFT_PIECE
                    break
                t_next, i, offset, found = next_impact(paddle, gravity, t, x, v_post, True, i, offset)
                if not found or t_next - t < rest_interval:
                    code = LEFT_PIECE
                    break
                v_pre = v_post - gravity * (t_next - t)
                t = t_next
                x, u = paddle_state(paddle, i, offset, t)
                if not _allowed(t, windows, start, period):
                    code = LEFT_PIECE
                    break
                if _distance(t, v_pre, orbit_times, orbit_v_pre, gravity, period) < epsilon:
                    code = n
                n += 1
            out[a, b] = code


@jit
def first_impact_kernel(paddle, gravity, xs, vs, out_time, out_velocity):
    """First impact [s] and pre-impact velocity [m/s] of balls in flight from (xs, vs) at t = 0 (inf, NaN if none)."""
    i0, offset0 = locate_piece(paddle, 0.0)
    for b in range(xs.shape[0]):
        t_hit, _, _, found = next_impact(paddle, gravity, 0.0, xs[b], vs[b], False, i0, offset0)
        if found:
            out_time[b] = t_hit
            out_velocity[b] = vs[b] - gravity * t_hit
        else:
            out_time[b] = np.inf
            out_velocity[b] = np.nan
