"""The exact impact map of an explicit periodic piecewise parabola (MODEL.md 10), for the orbit search and atlases.

A :class:`kernels.excitation.PiecewiseExcitation` is a periodic ``kernels.trajectory.Trajectory``, so
its impacts are the thesis kernels' (``kernels.simulate.next_impact``: the gap is a quadratic on each
piece, its first root exact) and its rest the ride-and-release of MODEL.md 3 (``release_time``: the
start of the next piece whose acceleration is below -g, which for pieces is the crossing of -g).

* :func:`piecewise_impact_step` - one step of the map (t_n, v_n+) -> (t_n+1, v_n+1+) with its
  Jacobian, from the implicit function theorem on gap(t_n+1) = 0 (for Newton on the exact map).
* :func:`piecewise_cycle_kernel` - ``impacts`` steps and the product Jacobian (``kernels.orbit_search``).
* :func:`classify_piecewise_ball` / :func:`piecewise_phase_tile_kernel` - MODEL.md 4's test over the
  pieces, with the catalogue of ``kernels.orbit_search`` (the same rules and order as
  ``kernels.sinusoid.classify_harmonic_ball``).

``paddle`` is ``PiecewiseExcitation.trajectory.kernel_args()``: ``(table, n_prefix, period, max_position)``.
"""

from __future__ import annotations

import math

from . import labels as L
from ._numba import jit
from .simulate import bounce, in_region, locate_piece, next_impact, paddle_state, release_time
from .sinusoid import catalogue_code, compose_step, periodic_streaks

__all__ = [
    "classify_piecewise_ball",
    "piecewise_cycle_kernel",
    "piecewise_impact_sequence_kernel",
    "piecewise_impact_step",
    "piecewise_phase_tile_kernel",
]


@jit
def piecewise_impact_step(paddle, gravity, restitution, t, v_post, out):
    """The next impact of a ball leaving the paddle at ``t`` [s] with ``v_post`` [m/s], and the map's Jacobian.

    Writes ``out[:6] = (t1, v1+, dt1/dt, dt1/dv, dv1+/dt, dv1+/dv)``; False when no impact is found
    or the ball does not approach the paddle at it (a grazing touch has no derivative).
    """
    i, offset = locate_piece(paddle, t)
    x0, paddle_v0 = paddle_state(paddle, i, offset, t)
    t1, i, offset, found = next_impact(paddle, gravity, t, x0, v_post, True, i, offset)
    if not found or not math.isfinite(t1):
        return False
    _, paddle_v1 = paddle_state(paddle, i, offset, t1)
    acceleration = paddle[0][i, 4]
    flight = t1 - t
    before = v_post - gravity * flight
    closing = before - paddle_v1  # d gap / d t1 at the impact, < 0
    if not closing < 0.0:
        return False
    # gap(t1; t, v) = x_p(t) + v (t1 - t) - g (t1 - t)^2 / 2 - x_p(t1) = 0
    dt1_dt = -(paddle_v0 - v_post + gravity * flight) / closing
    dt1_dv = -flight / closing
    out[0] = t1
    out[1] = bounce(restitution, before, paddle_v1)
    out[2] = dt1_dt
    out[3] = dt1_dv
    # v1+ = -e (v - g (t1 - t)) + (1 + e) u(t1), with du/dt1 = a(t1)
    out[4] = -restitution * (-gravity * (dt1_dt - 1.0)) + (1.0 + restitution) * acceleration * dt1_dt
    out[5] = -restitution * (1.0 - gravity * dt1_dv) + (1.0 + restitution) * acceleration * dt1_dv
    return True


@jit
def piecewise_cycle_kernel(paddle, gravity, restitution, t, v, impacts, step, out):
    """``impacts`` steps of the exact map from (t, v) with the product Jacobian (``step``: scratch of 6).

    Writes ``out[:] = (t_l, v_l, J11, J12, J21, J22, shortest flight [s])``; False when a step fails.
    """
    j11, j12, j21, j22 = 1.0, 0.0, 0.0, 1.0
    shortest = math.inf
    for _ in range(impacts):
        if not piecewise_impact_step(paddle, gravity, restitution, t, v, step):
            return False
        shortest = min(shortest, step[0] - t)
        j11, j12, j21, j22 = compose_step(step, j11, j12, j21, j22)
        t, v = step[0], step[1]
    out[0], out[1], out[2], out[3], out[4], out[5], out[6] = t, v, j11, j12, j21, j22, shortest
    return True


@jit
def piecewise_impact_sequence_kernel(paddle, gravity, restitution, t0, x0, v0, rest_interval, times, v_pre, v_post):
    """Up to ``times.shape[0]`` impacts of a ball in flight from (t0, x0, v0), riding and released at rest.

    Returns the number recorded (fewer when the ball rests and no piece releases it).
    """
    i, offset = locate_piece(paddle, t0)
    contact = False
    last = -math.inf
    for count in range(times.shape[0]):
        t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, contact, i, offset)
        if not found:
            return count
        paddle_x, paddle_v = paddle_state(paddle, i, offset, t_hit)
        before = v0 - gravity * (t_hit - t0)
        times[count], v_pre[count] = t_hit, before
        v_post[count] = bounce(restitution, before, paddle_v)
        if t_hit - last < rest_interval:
            t_release, i, offset = release_time(paddle, gravity, t_hit, i, offset)
            if t_release == math.inf:
                return count + 1
            t0 = t_release
            x0, v0 = paddle_state(paddle, i, offset, t_release)
            last = -math.inf
        else:
            t0, x0, v0 = t_hit, paddle_x, v_post[count]
            last = t_hit
        contact = True
    return times.shape[0]


@jit
def classify_piecewise_ball(paddle, rules, gravity, restitution, catalogue, t0, x0, v0):
    """Label code and deciding impact index of one ball in flight from (t0, x0, v0) over the pieces.

    ``kernels.sinusoid.classify_harmonic_ball``'s test and rest rule with the pieces' exact impacts:
    REST, lag 1, lag 2, TOO_HIGH; a declared P_l^k gets its ``catalogue`` row's code, or OTHER.
    """
    max_impacts, rest_interval, height_limit, tolerance = rules
    period = paddle[2]
    apex = x0 + 0.5 * v0 * v0 / gravity if v0 > 0.0 else x0
    if apex > height_limit:
        return L.TOO_HIGH, 0
    inverse_period = 1.0 / period
    inverse_velocity_scale = 1.0 / (gravity * period)
    t1 = v1 = t2 = v2 = 0.0
    streak1 = streak2 = 0
    k1 = k2 = 0
    seen = 0
    rests = 0
    contact = False
    i, offset = locate_piece(paddle, t0)
    for n in range(1, max_impacts + 1):
        t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, contact, i, offset)
        if not found:
            return L.UNRESOLVED, n - 1
        v_pre = v0 - gravity * (t_hit - t0)
        seen += 1
        if seen >= 2 and t_hit - t1 < rest_interval:
            rests += 1
            t_release, i, offset = release_time(paddle, gravity, t_hit, i, offset)
            if rests >= 2 or t_release == math.inf:
                return L.REST, n
            t0 = t_release
            x0, v0 = paddle_state(paddle, i, offset, t_release)
            contact = True
            seen = 0
            streak1 = streak2 = k1 = k2 = 0
            continue
        lag, k, streak1, streak2, k1, k2 = periodic_streaks(t_hit, v_pre, t1, v1, t2, v2, seen, streak1, streak2,
                                                            k1, k2, inverse_period, inverse_velocity_scale, tolerance)
        if lag > 0:
            return catalogue_code(catalogue, lag, k, t_hit, v_pre, period, gravity), n
        t2, v2 = t1, v1
        t1, v1 = t_hit, v_pre
        paddle_x, paddle_v = paddle_state(paddle, i, offset, t_hit)
        v_post = bounce(restitution, v_pre, paddle_v)
        if v_post > 0.0 and paddle_x + 0.5 * v_post * v_post / gravity > height_limit:
            return L.TOO_HIGH, n
        t0, x0, v0 = t_hit, paddle_x, v_post
        contact = True
    return L.UNRESOLVED, max_impacts


@jit
def piecewise_phase_tile_kernel(xs, vs, paddle, rules, gravity, restitution, catalogue, t0, label_out, steps_out):
    """Fill ``label_out[i, j]`` / ``steps_out[i, j]`` for balls at (xs[i], vs[j]) at ``t0`` [s] over the pieces.

    R is MODEL.md section 5's set with the paddle's position x_p(t0) as its floor (outside: OUTSIDE).
    """
    height_limit = rules[2]
    i, offset = locate_piece(paddle, t0)
    floor_position, _ = paddle_state(paddle, i, offset, t0)
    for a in range(xs.shape[0]):
        for b in range(vs.shape[0]):
            if not in_region(xs[a], vs[b], floor_position, height_limit, gravity):
                label_out[a, b] = L.OUTSIDE
                steps_out[a, b] = 0
                continue
            label_out[a, b], steps_out[a, b] = classify_piecewise_ball(
                paddle, rules, gravity, restitution, catalogue, t0, xs[a], vs[b]
            )
