"""The online planner's decision screen, compiled: interpolated saturated basin margins, and the
balls' state estimates fused from their impact times and the measured states (issue 20).

For each ball the planner consults the restitution slices its estimate spans; per slice the
stacked margins ``(phases, orbits, nx, nv)`` (int8 cells, capped) are bilinearly interpolated at
the ball's measured state and divided by the cap, giving a score in 0..1 per orbit.  The slices
are either weighed (linear in e) or must agree (the least is kept).  One candidate decided per
call must cost well under the 0.1 ms real-time budget, which numpy's per-call overhead does not
allow; these kernels give the same numbers as the planner's numpy form, operation for operation.

:func:`fuse_impact_states` runs per candidate too, so it is compiled for the same reason: from the
precomputed terms of each ball's last observed flight (:mod:`atlas.ball_state`) it propagates the
flight to the candidate instant, linearises its covariance in the two impact times and e, and
fuses it with the measured state (a Kalman update of the state (x, v, e)).
"""

import math

import numpy as np

from ._numba import jit

__all__ = ["FLIGHT_COLUMNS", "FLIGHT_SUMS", "accumulate_screen", "best_assignment_scores", "fuse_impact_states"]

#: Columns of a ball's flight row (see :func:`fuse_impact_states`).
FLIGHT_COLUMNS = ("valid", "t1", "x1", "u1", "a1", "v_minus", "dv_minus_dt0", "dv_minus_dt1", "t_next", "e_mean",
                  "e_var")
#: Columns of a ball's flight sums (see :func:`fuse_impact_states`): the measurements seen in the flight,
#: and the normal equations A = [[a00, a01], [a01, a11]], b = (b0, b1) of its state at t1.
FLIGHT_SUMS = ("measurements", "a00", "a01", "a11", "b0", "b1")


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


@jit
def fuse_impact_states(flights, times, x, v, measurement_var, time_var, guard_after, guard_before, gravity,
                       mean_out, chol_out, used_out, sums, accumulate, average):
    """Each ball's state (x [m], v [m/s], e) at each candidate: its last flight fused with the measured state.

    Args:
        flights: (balls, 11) rows of :data:`FLIGHT_COLUMNS`: ``valid`` (1.0 when the flight into
            the last impact t1 started at the impact before it, t0, so both are free-flight ends),
            t1 [s] and the paddle's position, velocity and acceleration there [m, m/s, m/s^2], the
            arrival velocity v- at t1 [m/s] and its derivatives in t0 and t1 [m/s^2], the predicted
            next impact [s] and the restitution estimate (mean, variance).
        times: (n,) candidate instants [s]; x, v: (balls, n) measured states [m, m/s].
        measurement_var: variance of a measured position [m^2] and velocity [m^2/s^2]; 0: exact
            (the measurement is kept), inf: none (the impact estimate alone, where it applies).
        time_var: variance [s^2] of an observed impact time.
        guard_after, guard_before: the flight estimate is used only from ``guard_after`` [s] after
            t1 to ``guard_before`` [s] before the predicted next impact (an impact not observed yet).
        mean_out: (balls, n, 3) written: the mean of (x, v, e).
        chol_out: (balls, n, 6) written: its covariance's lower Cholesky factor (L00, L10, L11, L20, L21, L22).
        used_out: (balls, n) bool written: whether the flight estimate entered.
        sums: (balls, 6) the flight's earlier measurements, as normal-equation sums of its state at t1
            (:data:`FLIGHT_SUMS`); ``accumulate`` True adds this call's measurements to them (the
            planner's decisions), False leaves them as they were (a look).
        average: False: each instant's own measurement alone (``sums`` unused).

    The flight: v+ = -e v- + (1 + e) u1 (MODEL.md 1), x(t) = x1 + v+ s - g s^2 / 2, v(t) = v+ - g s,
    s = t - t1; its covariance is J diag(time_var, time_var, e_var) J^T with J the exact Jacobian
    in (t0, t1, e).  Without a usable flight the state is the measurement (covariance
    ``measurement_var``) and e its estimate.

    Every measurement taken during the flight is an observation of the same free flight, so the
    update uses all of them, not only the one at ``t``: the least-squares flight
    (x1', v1') = argmin sum_j |(x_j, v_j) - (x1' + v1' s_j - g s_j^2 / 2, v1' - g s_j)|^2 over the
    measurements j up to and including this candidate, propagated to ``t``, with covariance
    ``measurement_var`` F A^-1 F^T (A the normal matrix, F the propagation; one measurement gives
    the measurement itself).  Measurement noise independent between instants (a camera's frames)
    is averaged down by the square root of their number.
    """
    g = gravity
    averaged = math.isfinite(measurement_var) and measurement_var > 0.0
    for b in range(flights.shape[0]):
        valid = flights[b, 0] != 0.0
        t1, x1, u1, a1 = flights[b, 1], flights[b, 2], flights[b, 3], flights[b, 4]
        v_minus, dvm0, dvm1 = flights[b, 5], flights[b, 6], flights[b, 7]
        t_next, e, e_var = flights[b, 8], flights[b, 9], flights[b, 10]
        n_seen, a00, a01, a11, b0, b1 = sums[b, 0], sums[b, 1], sums[b, 2], sums[b, 3], sums[b, 4], sums[b, 5]
        for k in range(times.shape[0]):
            t = times[k]
            zx, zv = x[b, k], v[b, k]
            used = valid and t >= t1 + guard_after and t <= t_next - guard_before
            if used:
                v_plus = -e * v_minus + (1.0 + e) * u1
                s = t - t1
                mx = x1 + v_plus * s - 0.5 * g * s * s
                mv = v_plus - g * s
                me = e
                dvp0 = -e * dvm0
                dvp1 = -e * dvm1 + (1.0 + e) * a1
                dvpe = u1 - v_minus
                j0x, j0v = s * dvp0, dvp0
                j1x, j1v = u1 - mv + s * dvp1, dvp1 + g
                jex, jev = s * dvpe, dvpe
                p00 = time_var * (j0x * j0x + j1x * j1x) + e_var * jex * jex
                p01 = time_var * (j0x * j0v + j1x * j1v) + e_var * jex * jev
                p11 = time_var * (j0v * j0v + j1v * j1v) + e_var * jev * jev
                p02, p12, p22 = e_var * jex, e_var * jev, e_var
                if measurement_var == 0.0:
                    # An exact measurement: the state is the measurement; e keeps its estimate.
                    mx, mv = zx, zv
                    p00, p01, p11, p02, p12 = 0.0, 0.0, 0.0, 0.0, 0.0
                elif averaged:
                    # The flight's measurements so far (this one included) as one measurement of (x, v) at t.
                    if not average:
                        n_seen, a00, a01, a11, b0, b1 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
                    yx, yv = zx + 0.5 * g * s * s, zv + g * s  # = x1' + v1' s and v1'
                    n_seen += 1.0
                    a00 += 1.0
                    a01 += s
                    a11 += s * s + 1.0
                    b0 += yx
                    b1 += s * yx + yv
                    det_a = a00 * a11 - a01 * a01
                    n00, n01, n11 = a11 / det_a, -a01 / det_a, a00 / det_a
                    fx = n00 * b0 + n01 * b1
                    fv = n01 * b0 + n11 * b1
                    zx, zv = fx + fv * s - 0.5 * g * s * s, fv - g * s
                    r00 = measurement_var * (n00 + 2.0 * s * n01 + s * s * n11)
                    r01 = measurement_var * (n01 + s * n11)
                    r11 = measurement_var * n11
                    # Kalman update of (x, v, e) with the measured (x, v): S = P_xv + R, K = P[:, xv] S^-1.
                    s00, s01, s11 = p00 + r00, p01 + r01, p11 + r11
                    det = s00 * s11 - s01 * s01
                    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
                    k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
                    k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
                    k20, k21 = p02 * i00 + p12 * i01, p02 * i01 + p12 * i11
                    rx, rv = zx - mx, zv - mv
                    mx, mv, me = mx + k00 * rx + k01 * rv, mv + k10 * rx + k11 * rv, me + k20 * rx + k21 * rv
                    # P' = P - K P[xv, :]
                    q00 = p00 - (k00 * p00 + k01 * p01)
                    q01 = p01 - (k00 * p01 + k01 * p11)
                    q11 = p11 - (k10 * p01 + k11 * p11)
                    q02 = p02 - (k00 * p02 + k01 * p12)
                    q12 = p12 - (k10 * p02 + k11 * p12)
                    q22 = p22 - (k20 * p02 + k21 * p12)
                    p00, p01, p11, p02, p12, p22 = q00, q01, q11, q02, q12, q22
            else:
                mx, mv, me = zx, zv, e
                var = measurement_var if math.isfinite(measurement_var) else 0.0
                p00, p01, p11, p02, p12, p22 = var, 0.0, var, 0.0, 0.0, e_var
            mean_out[b, k, 0], mean_out[b, k, 1], mean_out[b, k, 2] = mx, mv, me
            used_out[b, k] = used
            # Cholesky of the 3x3 covariance; a non-positive pivot (a variance of 0) gives a zero column.
            l00 = math.sqrt(p00) if p00 > 0.0 else 0.0
            l10 = p01 / l00 if l00 > 0.0 else 0.0
            l20 = p02 / l00 if l00 > 0.0 else 0.0
            d = p11 - l10 * l10
            l11 = math.sqrt(d) if d > 0.0 else 0.0
            l21 = (p12 - l20 * l10) / l11 if l11 > 0.0 else 0.0
            d = p22 - l20 * l20 - l21 * l21
            l22 = math.sqrt(d) if d > 0.0 else 0.0
            chol_out[b, k, 0], chol_out[b, k, 1], chol_out[b, k, 2] = l00, l10, l11
            chol_out[b, k, 3], chol_out[b, k, 4], chol_out[b, k, 5] = l20, l21, l22
        if accumulate and average:
            sums[b, 0], sums[b, 1], sums[b, 2], sums[b, 3], sums[b, 4], sums[b, 5] = n_seen, a00, a01, a11, b0, b1
