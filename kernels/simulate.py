"""The exact next-impact solver, the orbit classifier and the simulation kernels (MODEL.md sections 1-5).

Every kernel takes the paddle as one tuple, ``paddle = (table, n_prefix, period, max_position)``
from :meth:`kernels.trajectory.Trajectory.kernel_args`, and the impact law lives once, in
:func:`bounce`.  Between impacts the ball-minus-paddle gap is a quadratic on each piece,
``d(tau) = d0 + dv tau - (g + a) tau^2 / 2``, so the next impact has a closed form:

* right after an impact (``d0 = 0``) the factored root ``tau = 2 dv / (g + a)``, never the
  generic formula, which cancels catastrophically;
* otherwise the cancellation-free quadratic root, the smallest one in (0, piece end] at which
  the ball approaches the paddle.

Two levers make it fast: the classifier stops at the deciding impact, and a ball above the
paddle's highest point jumps straight to the piece where it comes back down (found with one
``floor``), instead of scanning the pieces it flies over.
"""

import math

import numpy as np

from . import labels as L
from ._numba import jit

#: Safety bound on pieces visited in one flight; a flight below the height limit needs a few dozen.
MAX_PIECES_PER_FLIGHT = 1_000_000
#: A root this far [s] beyond a piece end still counts on that piece (continuity makes it exact to O(slack^2)).
BOUNDARY_SLACK = 1e-13

#: Columns of a certified region row (see :func:`classify_ball`).
REGION_COLUMNS = 9

# Termination codes of impact_sequence / the sampling kernel.
END_BUDGET, END_REST, END_TRAJECTORY = 0, 1, 2


@jit
def bounce(restitution, velocity_before, paddle_velocity):
    """Ball velocity [m/s] right after an impact: Newton's law v+ = -e v- + (1 + e) u (MODEL.md 1, thesis 2.8).

    Args:
        restitution: e in (0, 1).  velocity_before: v- [m/s].  paddle_velocity: u [m/s].

    The one home of the law, for every kernel and wrapper.  Keep this operation order: another
    one changes results in the last bit, and with them every stored atlas.
    """
    return -restitution * velocity_before + (1.0 + restitution) * paddle_velocity


@jit
def locate_piece(paddle, t):
    """Index of the piece containing time ``t`` [s], and the offset (whole periods [s]) to add to its start time."""
    table, n_prefix, period, _ = paddle
    n = table.shape[0]
    if period == 0.0 or (n_prefix > 0 and t < table[n_prefix, 0]):
        last = n if period == 0.0 else n_prefix
        i = 0
        while i + 1 < last and t >= table[i + 1, 0]:
            i += 1
        return i, 0.0
    offset = math.floor((t - table[n_prefix, 0]) / period) * period
    i = n_prefix
    while i + 1 < n and t >= table[i + 1, 0] + offset:
        i += 1
    if t >= table[n - 1, 0] + table[n - 1, 1] + offset:  # floor() rounded down across a period end
        i = n_prefix
        offset += period
    return i, offset


@jit
def next_piece(paddle, i, offset):
    """The piece after ``i``: ``(index, offset)``, or index -1 when a one-shot trajectory ends."""
    table, n_prefix, period, _ = paddle
    n = table.shape[0]
    i += 1
    if i == n:
        if period == 0.0:
            return -1, offset
        i = n_prefix
        offset += period
    return i, offset


@jit
def paddle_state(paddle, i, offset, t):
    """Paddle position [m] and velocity [m/s] at time ``t`` on piece ``i`` (shifted by ``offset``)."""
    table = paddle[0]
    dt = t - table[i, 0] - offset
    a = table[i, 4]
    return table[i, 2] + table[i, 3] * dt + 0.5 * a * dt * dt, table[i, 3] + a * dt


@jit
def next_impact(paddle, gravity, t0, x0, v0, contact, i, offset):
    """Time of the next impact of a ball in free flight from (t0 [s], x0 [m], v0 [m/s]).

    Args:
        paddle: ``(table, n_prefix, period, max_position)``; a ``max_position`` of inf turns off
            the jump over pieces the ball flies above (a baseline for benchmarks).
        contact: the ball is on the paddle at ``t0`` (right after an impact or a release), so the
            gap is exactly 0 there and the factored root applies.
        i, offset: the piece containing ``t0`` (:func:`locate_piece`).

    Returns:
        ``(t_impact, i, offset, found)``; ``found`` is False when a one-shot trajectory ends first.
    """
    table, _, period, max_position = paddle
    n = table.shape[0]
    s = t0
    first = contact
    for _ in range(MAX_PIECES_PER_FLIGHT):
        piece_end = table[i, 0] + offset + table[i, 1]
        flown = s - t0
        ball_x = x0 + v0 * flown - 0.5 * gravity * flown * flown
        ball_v = v0 - gravity * flown
        if not first and ball_x > max_position:
            # No contact while the ball is above the paddle's highest point: jump to where it comes back down.
            s = s + (ball_v + math.sqrt(ball_v * ball_v + 2.0 * gravity * (ball_x - max_position))) / gravity
            if s >= piece_end:
                i, offset = locate_piece(paddle, s)
                if period == 0.0 and s >= table[n - 1, 0] + table[n - 1, 1]:
                    return math.inf, i, offset, False
                piece_end = table[i, 0] + offset + table[i, 1]
            flown = s - t0
            ball_x = x0 + v0 * flown - 0.5 * gravity * flown * flown
            ball_v = v0 - gravity * flown
        paddle_x, paddle_v = paddle_state(paddle, i, offset, s)
        gap = ball_x - paddle_x
        closing = ball_v - paddle_v  # relative velocity dv; negative when approaching
        curvature = gravity + table[i, 4]  # g + a_i
        tau = -1.0
        if first or gap <= 0.0:
            # On the paddle (or a round-off below it at a piece boundary).
            if closing < 0.0:
                return s, i, offset, True
            if curvature > 0.0:
                tau = 2.0 * closing / curvature  # factored root; 0 when the ball cannot leave
        elif curvature > 0.0:
            root = math.sqrt(closing * closing + 2.0 * curvature * gap)
            if closing >= 0.0:
                tau = (closing + root) / curvature
            else:
                tau = 2.0 * gap / (root - closing)
        elif closing < 0.0:
            # Paddle falls faster than the ball: contact only if the ball catches up on this piece.
            disc = closing * closing + 2.0 * curvature * gap
            if disc >= 0.0:
                tau = 2.0 * gap / (math.sqrt(disc) - closing)
            elif disc > -1e-12 * closing * closing:
                tau = closing / curvature  # tangent contact, lost to round-off otherwise
        if tau >= 0.0 and s + tau <= piece_end + BOUNDARY_SLACK:
            return s + tau, i, offset, True
        first = False
        i, offset = next_piece(paddle, i, offset)
        if i < 0:
            return math.inf, i, offset, False
        s = table[i, 0] + offset
    return math.inf, i, offset, False


@jit
def release_time(paddle, gravity, t, i, offset):
    """Start of the first piece after time ``t`` whose acceleration is below -g (ride-and-release), or inf."""
    table = paddle[0]
    n = table.shape[0]
    for _ in range(2 * n + 1):  # one pass over the prefix and a whole cycle suffices
        i, offset = next_piece(paddle, i, offset)
        if i < 0:
            return math.inf, i, offset
        if table[i, 4] < -gravity:
            return table[i, 0] + offset, i, offset
    return math.inf, i, offset


@jit
def periodic_pair(t_new, v_new, t_old, v_old, inverse_period, inverse_velocity_scale, tol):
    """The k of one impact pair of MODEL.md section 4 (|dt/xi - k| < tol, |dv|/(g xi) < tol, k >= 1), or 0."""
    ratio = (t_new - t_old) * inverse_period
    k = math.floor(ratio + 0.5)
    if k < 1 or abs(ratio - k) >= tol or abs(v_new - v_old) * inverse_velocity_scale >= tol:
        return 0
    return k


@jit
def orbit_label(lag, k, impact_time, join_time, period):
    """Label code of a P_lag^k orbit decided at ``impact_time``; phase counted from the join (MODEL.md 4)."""
    if lag == 1:
        if k == 1:
            return L.P11
        m = math.floor((impact_time - join_time) / period)
        if k == 2:
            return L.P12A if m % 2 == 0 else L.P12B
        if k == 3:
            phase = m % 3
            return L.P13A if phase == 0 else (L.P13B if phase == 1 else L.P13C)
        return L.OTHER
    return L.P21 if k == 1 else L.OTHER


@jit
def classify_ball(paddle, rules, gravity, restitution, join_time, stabilizing_period, regions, t0, x0, v0):
    """Label code and deciding impact index of one ball in flight from (t0, x0, v0) (MODEL.md sections 3-4).

    ``paddle`` is ``Trajectory.kernel_args()``; ``rules`` is ``SimulationSettings.kernel_args()``
    (max_impacts, rest_interval [s], height_limit [m], orbit tolerance).  ``regions`` holds the
    certified trapping regions (``kernels.certify.kernel_regions``, MODEL.md 9), one row
    ``[theta*, w*, C00, C01, C10, C11, r^2, l, k]`` each; with zero rows (mode "model") this is
    MODEL.md section 4 exactly.  Otherwise, after the tests below, an impact on the stabilizing
    trajectory whose state (time since the start of its stabilizing period, post-impact velocity)
    satisfies |C (z - z*)|^2 <= r^2 decides P_l^k, with the phase index m of that impact, unless
    the impact's lag-2 pair passed (section 4 then keeps precedence until that streak breaks).

    Order of tests after impact n: REST (interval to impact n-1 below ``rest_interval``), then the
    periodic test for lag 1 then lag 2, then TOO_HIGH for the flight that impact n starts.  A ball
    still unclassified after ``max_impacts`` impacts is UNRESOLVED with ``steps = max_impacts``.
    """
    max_impacts, rest_interval, height_limit, tolerance = rules
    apex = x0 + 0.5 * v0 * v0 / gravity if v0 > 0.0 else x0
    if apex > height_limit:
        return L.TOO_HIGH, 0
    # The test of MODEL.md 4 asks that the last 2l impact pairs at lag l all match with one k.
    # Each impact adds one pair per lag, so a running streak of matching pairs (same k) is the
    # same test at a fraction of the cost: P_l^k is declared when the lag-l streak reaches 2l.
    inverse_period = 1.0 / stabilizing_period
    inverse_velocity_scale = 1.0 / (gravity * stabilizing_period)
    t1 = v1 = t2 = v2 = 0.0  # impacts n-1 and n-2
    n_regions = regions.shape[0]
    streak1 = streak2 = 0
    k1 = k2 = 0
    i, offset = locate_piece(paddle, t0)
    contact = False
    for n in range(1, max_impacts + 1):
        t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, contact, i, offset)
        if not found:
            return L.UNRESOLVED, n - 1
        v_pre = v0 - gravity * (t_hit - t0)
        if n >= 2:
            if t_hit - t1 < rest_interval:
                return L.REST, n
            k = periodic_pair(t_hit, v_pre, t1, v1, inverse_period, inverse_velocity_scale, tolerance)
            streak1 = 0 if k == 0 else (streak1 + 1 if k == k1 else 1)
            k1 = k
            if streak1 >= 2:
                return orbit_label(1, k, t_hit, join_time, stabilizing_period), n
        if n >= 3:
            k = periodic_pair(t_hit, v_pre, t2, v2, inverse_period, inverse_velocity_scale, tolerance)
            streak2 = 0 if k == 0 else (streak2 + 1 if k == k2 else 1)
            k2 = k
            if streak2 >= 4:
                return orbit_label(2, k, t_hit, join_time, stabilizing_period), n
        t2, v2 = t1, v1
        t1, v1 = t_hit, v_pre
        paddle_x, paddle_v = paddle_state(paddle, i, offset, t_hit)
        v_post = bounce(restitution, v_pre, paddle_v)
        if v_post > 0.0 and paddle_x + 0.5 * v_post * v_post / gravity > height_limit:
            return L.TOO_HIGH, n
        # A region decides only while the lag-2 streak is 0: then a later lag-2 decision of section 4 rests on
        # pairs of impacts inside the region, where the certificate proves section 4 agrees (certify.agreement_bounds).
        if n_regions > 0 and streak2 == 0 and t_hit >= join_time:
            m = math.floor((t_hit - join_time) / stabilizing_period)
            theta = (t_hit - join_time) - m * stabilizing_period
            for r in range(n_regions):
                dt = theta - regions[r, 0]
                dw = v_post - regions[r, 1]
                y0 = regions[r, 2] * dt + regions[r, 3] * dw
                y1 = regions[r, 4] * dt + regions[r, 5] * dw
                if y0 * y0 + y1 * y1 <= regions[r, 6]:
                    return orbit_label(int(regions[r, 7]), int(regions[r, 8]), t_hit, join_time, stabilizing_period), n
        t0, x0, v0 = t_hit, paddle_x, v_post
        contact = True
    return L.UNRESOLVED, max_impacts


@jit
def in_region(x, v, floor_position, height_limit, gravity):
    """Whether (x, v) lies in R = {floor <= x <= h_max, |v| < sqrt(2 g (h_max - x))} (MODEL.md 5)."""
    if not (x >= floor_position and x <= height_limit):
        return False
    return abs(v) < math.sqrt(2.0 * gravity * (height_limit - x))


@jit
def tile_kernel(xs, vs, paddle, rules, gravity, restitution, join_time, stabilizing_period, switch_position,
                regions, label_out, steps_out):  # fmt: skip
    """Fill ``label_out[i, j]`` (int8) and ``steps_out[i, j]`` (int16) for the states (xs[i], vs[j]) at t = 0.

    States outside R (``switch_position`` is the paddle's position x_c at the switch) are OUTSIDE.
    ``regions``: certified regions of :func:`classify_ball` (zero rows: mode "model").
    """
    height_limit = rules[2]
    for i in range(xs.shape[0]):
        for j in range(vs.shape[0]):
            if not in_region(xs[i], vs[j], switch_position, height_limit, gravity):
                label_out[i, j] = L.OUTSIDE
                steps_out[i, j] = 0
                continue
            label_out[i, j], steps_out[i, j] = classify_ball(
                paddle, rules, gravity, restitution, join_time, stabilizing_period, regions, 0.0, xs[i], vs[j]
            )


@jit
def classify_states_kernel(t0s, xs, vs, restitutions, paddle, rules, gravity, join_time, stabilizing_period,
                           label_out, steps_out):  # fmt: skip
    """Classify balls in flight from (t0s[b], xs[b], vs[b]) with their own restitutions (no R test; mode "model")."""
    regions = np.empty((0, REGION_COLUMNS))
    for b in range(xs.shape[0]):
        label_out[b], steps_out[b] = classify_ball(
            paddle, rules, gravity, restitutions[b], join_time, stabilizing_period, regions, t0s[b], xs[b], vs[b]
        )


@jit
def impact_sequence_kernel(
    paddle,
    gravity,
    restitution,
    t0,
    x0,
    v0,
    rest_interval,
    release_at_rest,
    times,
    positions,
    v_pre,
    v_post,
):
    """Record up to ``times.shape[0]`` impacts of one ball from (t0, x0, v0) in flight.

    At rest (two impacts closer than ``rest_interval``) the ball either stops (``release_at_rest``
    False: the stabilizing rule) or rides the paddle until the start of the next piece with
    acceleration below -g, then flies off with the paddle's state (the chaos rule).

    Returns:
        ``(count, end)``: impacts recorded, and why it stopped (END_BUDGET, END_REST, END_TRAJECTORY).
    """
    budget = times.shape[0]
    i, offset = locate_piece(paddle, t0)
    contact = False
    last = -math.inf
    count = 0
    while count < budget:
        t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, contact, i, offset)
        if not found:
            return count, END_TRAJECTORY
        paddle_x, paddle_v = paddle_state(paddle, i, offset, t_hit)
        before = v0 - gravity * (t_hit - t0)
        after = bounce(restitution, before, paddle_v)
        times[count] = t_hit
        positions[count] = paddle_x
        v_pre[count] = before
        v_post[count] = after
        count += 1
        if t_hit - last < rest_interval:
            if not release_at_rest:
                return count, END_REST
            t_release, i, offset = release_time(paddle, gravity, t_hit, i, offset)
            if t_release == math.inf:
                return count, END_REST
            t0 = t_release
            x0, v0 = paddle_state(paddle, i, offset, t_release)
            last = -math.inf
        else:
            t0, x0, v0 = t_hit, paddle_x, after
            last = t_hit
        contact = True
    return count, END_BUDGET


@jit
def sample_states_kernel(
    paddle,
    gravity,
    restitutions,
    rest_interval,
    flight,
    resting,
    sample_times,
    x_out,
    v_out,
    rest_out,
    impacts_out,
):
    """Advance N balls under a paddle and sample their states at ascending ``sample_times``.

    Args:
        flight: (N, 5) in/out ball state [t0 s, x0 m, v0 m/s, previous impact time s (-inf if none),
            contact (1.0 if the ball is on the paddle at t0, else 0.0)]: free flight from (t0, x0, v0);
            while ``resting[b]``, t0 is the release time instead.
        resting: (N,) in/out bool, ball riding the paddle (ride-and-release rule of MODEL.md 3).
        x_out, v_out, rest_out: (N, M) states at the sample times.
        impacts_out: (N,) number of impacts each ball made (added to).

    The state arrays are updated so that a later call continues exactly where this one ended.
    """
    n_balls = flight.shape[0]
    for b in range(n_balls):
        t0, x0, v0, last = flight[b, 0], flight[b, 1], flight[b, 2], flight[b, 3]
        contact = flight[b, 4] != 0.0
        at_rest = resting[b]
        e = restitutions[b]
        i, offset = 0, 0.0
        t_hit, found = math.inf, False
        if not at_rest:
            i, offset = locate_piece(paddle, t0)
            t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, contact, i, offset)
        for m in range(sample_times.shape[0]):
            t_sample = sample_times[m]
            while True:
                if at_rest:
                    if t0 > t_sample:
                        break
                    # Released at t0 with the paddle's state.
                    i, offset = locate_piece(paddle, t0)
                    x0, v0 = paddle_state(paddle, i, offset, t0)
                    at_rest = False
                    contact = True
                    last = -math.inf
                    t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, True, i, offset)
                    continue
                if not found or t_hit > t_sample:
                    break
                paddle_x, paddle_v = paddle_state(paddle, i, offset, t_hit)
                before = v0 - gravity * (t_hit - t0)
                impacts_out[b] += 1
                if t_hit - last < rest_interval:
                    at_rest = True
                    t0, i, offset = release_time(paddle, gravity, t_hit, i, offset)
                    continue
                last = t_hit
                contact = True
                t0, x0, v0 = t_hit, paddle_x, bounce(e, before, paddle_v)
                t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, True, i, offset)
            if at_rest:
                j, off = locate_piece(paddle, t_sample)
                x_out[b, m], v_out[b, m] = paddle_state(paddle, j, off, t_sample)
                rest_out[b, m] = True
            else:
                flown = t_sample - t0
                x_out[b, m] = x0 + v0 * flown - 0.5 * gravity * flown * flown
                v_out[b, m] = v0 - gravity * flown
                rest_out[b, m] = False
        flight[b, 0], flight[b, 1], flight[b, 2], flight[b, 3] = t0, x0, v0, last
        flight[b, 4] = 1.0 if contact else 0.0
        resting[b] = at_rest
