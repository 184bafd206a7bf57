"""The exact impact solver for a sinusoid or a sum of harmonics, and its simulation kernels (MODEL.md section 10).

The paddle is ``exc = Harmonics.kernel_args()``: a term table ``[A_j, n_j omega, phi_j]``, the
period T, the bounds ``sum A_j (n_j omega)^p`` for p = 2, 3, 4, the highest paddle position and
the release instants in [0, T).  A ball in flight has gap(t) = x_b(t) - x_p(t), with

    gap'' = -g - x_p''  >=  -(g + sum A_j (n_j omega)^2) = -M      and      |gap'''| <= J.

**Why the first root is never passed (the proof).**  At a time s with gap(s) > 0 and gap'(s) = d,
Taylor's theorem gives gap(s + tau) >= P(tau) = gap(s) + d tau - M tau^2 / 2 for every tau >= 0,
so gap has no root before the first positive root tau* of P.  The solver steps s <- s + tau*:
it never crosses a root, and next to a simple root the step is a Newton step from the safe side
(quadratic convergence).  The same bound with the local curvature, m_h = gap''(s) - J h over a
window [s, s + h], is tried on doubling windows and taken when its root lies beyond the window;
it is valid there, and it lets the solver cross grazing stretches (gap' ~ 0, gap'' > 0) in a few
steps.  While closing, a probe at the cubic Taylor root (one evaluation) brackets the root or
proves its stretch root-free where gap'' keeps its sign, and Halley's step refines a bracket.
This is MODEL.md 10's bound (gap > M h^2 / 8 at both ends of an interval clears it; the
one-sided Taylor form used here is the same inequality anchored at one end, which is what an
advancing solver needs).  A ball above the paddle's highest point jumps in closed form to where
it comes back down to it.  The root is accepted when the gap is within :data:`CONTACT_GAP` of 0
(the round-off of a position) while closing, or when the step falls below the resolution of t.

**Rest and release.**  Two impacts closer than ``rest_interval`` mean the impacts accumulate
(complete chattering): the ball sticks and rides the paddle while x_p'' >= -g, and leaves at the
next exact instant x_p'' falls below -g (for a sinusoid sin(omega t + phi0) = 1/Gamma), with the
paddle's state.  At that instant gap = gap' = gap'' = 0 and gap''' > 0, so the first step uses
the quartic bound gap(tau) >= gap''' tau^3 / 6 - S tau^4 / 24 (S = sum A_j (n_j omega)^4).

Imports numpy, numba and math only, like every kernel.
"""

import math

import numpy as np

from . import labels as L
from ._numba import jit
from .simulate import bounce, in_region, periodic_pair

__all__ = [
    "CATALOGUE_COLUMNS",
    "CONTACT_GAP",
    "bifurcation_kernel",
    "catalogue_code",
    "classify_harmonic_ball",
    "compose_step",
    "harmonic_impact_sequence_kernel",
    "harmonic_impact_step",
    "harmonic_phase_tile_kernel",
    "harmonic_state",
    "harmonic_tile_kernel",
    "next_harmonic_impact",
    "next_harmonic_impact_state",
    "periodic_streaks",
    "release_after",
]

#: A gap [m] this small while closing is an impact: below the round-off of the positions themselves.
CONTACT_GAP = 1e-15
#: Steps of one flight before the solver gives up (never reached in the tests; a flight takes ~10).
MAX_STEPS = 100_000
#: Doublings of the local-curvature window tried per step.
WINDOW_DOUBLINGS = 8
#: How the ball starts its flight: anywhere above the paddle, right after an impact (gap 0,
#: closing speed > 0), or released from a ride (gap, relative speed and relative acceleration 0).
FLIGHT, CONTACT, RELEASE = 0, 1, 2
#: Columns of a catalogue row: label code, l, k, impact time modulo k T [s], pre-impact velocity [m/s].
CATALOGUE_COLUMNS = 5
#: A ball declared P_l^k matches a catalogue orbit within this fraction of T in time and g T in velocity.
MATCH_TOLERANCE = 1e-2


@jit(inline="always")
def _paddle_state(terms, t):
    """:func:`harmonic_state` and x_p'''(t) [m/s^3], from the same sines and cosines."""
    x = v = a = jerk = 0.0
    for j in range(terms.shape[0]):
        amplitude, rate, phase = terms[j, 0], terms[j, 1], terms[j, 2]
        angle = rate * t + phase
        s = math.sin(angle)
        c = math.cos(angle)
        x += amplitude * s
        v += amplitude * rate * c
        a -= amplitude * rate * rate * s
        jerk -= amplitude * rate * rate * rate * c
    return x, v, a, jerk


@jit
def harmonic_state(terms, t):
    """Paddle position [m], velocity [m/s] and acceleration [m/s^2] of ``sum A sin(w t + phi)`` at ``t`` [s]."""
    x, v, a, _ = _paddle_state(terms, t)  # the jerk is dead code here, which the compiler drops
    return x, v, a


@jit
def harmonic_jerk(terms, t):
    """x_p'''(t) [m/s^3]."""
    jerk = 0.0
    for j in range(terms.shape[0]):
        amplitude, rate, phase = terms[j, 0], terms[j, 1], terms[j, 2]
        jerk -= amplitude * rate * rate * rate * math.cos(rate * t + phase)
    return jerk


@jit(inline="always")
def _first_root(gap, d, m):
    """Smallest tau > 0 with gap + d tau + m tau^2 / 2 = 0 (gap >= 0), cancellation-free; inf if none."""
    if m < 0.0:
        root = math.sqrt(d * d - 2.0 * m * gap)
        if d >= 0.0:
            return (d + root) / (-m)
        return 2.0 * gap / (root - d)
    if d >= 0.0:
        return math.inf
    disc = d * d - 2.0 * m * gap
    if disc < 0.0:
        return math.inf
    return 2.0 * gap / (math.sqrt(disc) - d)


@jit
def next_harmonic_impact(exc, gravity, t0, x0, v0, start):
    """Time [s] of the first impact of a ball in free flight from (t0 [s], x0 [m], v0 [m/s]).

    ``start`` is FLIGHT (any state above the paddle), CONTACT (on the paddle right after an
    impact) or RELEASE (leaving a ride at a release instant).  Returns ``(t_impact, found)``;
    ``found`` is False only if :data:`MAX_STEPS` steps did not reach a root (never seen).
    """
    xp, vp, ap = harmonic_state(exc[0], t0)
    t_impact, found, _, _, _ = next_harmonic_impact_state(exc, gravity, t0, x0, v0, start, xp, vp, ap)
    return t_impact, found


@jit
def next_harmonic_impact_state(exc, gravity, t0, x0, v0, start, xp0, vp0, ap0):
    """:func:`next_harmonic_impact` given the paddle state at ``t0`` (xp0 [m], vp0 [m/s], ap0 [m/s^2], as
    :func:`harmonic_state` gives it); returns ``(t_impact, found, xp, vp, ap)`` with the paddle state at the
    impact.  A simulation passes each impact's state on to the next flight: two paddle evaluations fewer
    per impact, with the same values (NaN state when not found)."""
    terms, _, acceleration_bound, jerk_bound, snap_bound, max_position, _ = exc
    bound = gravity + acceleration_bound  # M
    s = t0
    jumped = False
    cached = False  # the paddle state at s is already in (xp, vp, ap)
    fresh = False  # on the paddle at t0 and leaving: the gap is exactly 0 there, not an impact
    xp, vp, ap = xp0, vp0, ap0
    jp = 0.0  # x_p''' [m/s^3] at s once evaluated here (the caller's state at t0 has none: it starts no probe)
    if start != FLIGHT:
        d = v0 - vp
        c = -gravity - ap
        if start == RELEASE or d <= 0.0:
            # Leaving with zero relative speed: the gap grows as c tau^2/2 (c > 0) or gap''' tau^3/6.
            jerk = -harmonic_jerk(terms, s)  # gap'''
            tau = 0.0
            if c > 0.0:
                tau = 1.5 * c / jerk_bound  # c tau^2/2 - J tau^3/6 >= c tau^2/4 > 0
            if start == RELEASE and jerk > 0.0:
                tau = max(tau, 2.0 * jerk / snap_bound)  # jerk tau^3/6 - S tau^4/24 >= jerk tau^3/12 > 0
            if tau <= 0.0:
                return s, True, xp, vp, ap  # the paddle pushes the ball: an impact at once (the caller sees a rest)
            s = s + tau
        else:
            fresh = True
    for _ in range(MAX_STEPS):
        flown = s - t0
        ball_x = x0 + v0 * flown - 0.5 * gravity * flown * flown
        ball_v = v0 - gravity * flown
        if not jumped and ball_x > max_position:
            # No contact above the paddle's highest point: jump to where the ball comes back down to it.
            s = s + (ball_v + math.sqrt(ball_v * ball_v + 2.0 * gravity * (ball_x - max_position))) / gravity
            jumped = True
            cached = False  # a probe's paddle state belongs to the old s
            continue
        if fresh:  # at t0 itself: the paddle state is known and the gap is exactly 0, the ball leaving
            fresh = False
            gap = 0.0
            d = ball_v - vp
        else:
            if not cached:
                xp, vp, ap, jp = _paddle_state(terms, s)
            cached = False
            gap = ball_x - xp
            d = ball_v - vp
            if gap <= 0.0 or (gap <= CONTACT_GAP and d <= 0.0):
                return s, True, xp, vp, ap
        c = -gravity - ap
        if d < 0.0 and c > -bound:
            # Closing: try the Taylor root with the true curvature c first (before the windows: when it
            # decides, they are not needed). Where gap'' keeps the sign of c on [s, s + guess]
            # (|c| > J guess), one evaluation there either brackets the only root of that stretch
            # (beyond s + tau, which is root-free) or proves it root-free (concave, or convex and
            # still closing at its end).  Any guess with |c| > J guess is valid; c > -M puts it beyond
            # the proven step tau, which is computed only when needed (it costs a square root).
            guess = _first_root(gap, d, c)
            if guess < math.inf:
                # One Newton step on the cubic Taylor polynomial (gap''' = -x_p''', from the same sines and
                # cosines as the state) from the quadratic root moves the guess towards the root: fewer
                # root-free probes and bracket steps.  It only moves the guess; the proof is unchanged.
                jerk = -jp
                slope = d + c * guess + 0.5 * jerk * guess * guess
                if slope < 0.0:
                    refined = guess - jerk * guess * guess * guess / (6.0 * slope)
                    if refined > 0.0:
                        guess = refined
            b = s + guess
            # b > s: a guess below the resolution of t would evaluate s again and never advance.
            if guess < math.inf and abs(c) > jerk_bound * guess and b > s:
                xq, vq, aq, jq = _paddle_state(terms, b)
                flown = b - t0
                fb = x0 + v0 * flown - 0.5 * gravity * flown * flown - xq
                db = v0 - gravity * flown - vq
                if fb <= 0.0 or (fb <= CONTACT_GAP and db <= 0.0):
                    low = min(s + _first_root(gap, d, -bound), b)
                    t_root, xr, vr, ar = _bracketed_root(terms, gravity, t0, x0, v0, low, b, fb, db, xq, vq, aq)
                    return t_root, True, xr, vr, ar
                if c < 0.0 or db < 0.0:
                    s, xp, vp, ap, jp = b, xq, vq, aq, jq
                    cached = True
                    continue
        tau = _first_root(gap, d, -bound)  # the proven step with the global bound M
        h = 2.0 * tau
        for _ in range(WINDOW_DOUBLINGS):
            m = c - jerk_bound * h  # a lower bound of gap'' on [s, s + h]
            if m <= -bound:
                break
            r = _first_root(gap, d, m)
            if r >= h:
                tau = h
                h *= 2.0
            else:
                if r > tau:
                    tau = r
                break
        following = s + tau
        if following == s:
            return s, True, xp, vp, ap
        s = following
    return math.inf, False, math.nan, math.nan, math.nan


@jit(inline="always")
def _bracketed_root(terms, gravity, t0, x0, v0, low, high, gap_high, closing_high, xh, vh, ah):
    """The one root of the gap in [low, high] (gap(low) > 0 >= gap(high) or within CONTACT_GAP): Newton from
    ``high``, kept inside the bracket (bisection where a step leaves it).  (xh, vh, ah) is the paddle state at
    ``high``; returns the root and the paddle state there."""
    t, gap, closing = high, gap_high, closing_high
    xt, vt, at = xh, vh, ah
    for _ in range(200):
        if abs(gap) <= CONTACT_GAP:
            return t, xt, vt, at
        if closing < 0.0:
            # Halley's step (the Newton step corrected by the known curvature gap'' = -g - x_p''): cubic
            # convergence, so the root is usually reached in one step from the probe.
            newton = gap / closing
            denominator = closing + 0.5 * (gravity + at) * newton
            z = t - gap / denominator if denominator < 0.0 else t - newton
        else:
            z = 0.5 * (low + high)
        if not (low < z < high):
            z = 0.5 * (low + high)
        if z == low or z == high:
            return high, xh, vh, ah
        xt, vt, at = harmonic_state(terms, z)
        flown = z - t0
        gap = x0 + v0 * flown - 0.5 * gravity * flown * flown - xt
        closing = v0 - gravity * flown - vt
        if gap > 0.0:
            low = z
        else:
            high = z
            xh, vh, ah = xt, vt, at
        t = z
    return high, xh, vh, ah


@jit
def release_after(exc, gravity, t):
    """The release instant [s] of a ball resting on the paddle at ``t``: ``t`` itself if x_p''(t) < -g, else the
    next instant x_p'' falls below -g; inf if it never does (Gamma <= 1 for a sinusoid)."""
    terms, period, _, _, _, _, releases = exc
    if releases.shape[0] == 0:
        return math.inf
    _, _, a = harmonic_state(terms, t)
    if a < -gravity:
        return t
    cycles = math.floor(t / period)
    phase = t - cycles * period
    for j in range(releases.shape[0]):
        if releases[j] >= phase:
            return cycles * period + releases[j]
    return (cycles + 1.0) * period + releases[0]


@jit(inline="always")
def _release_state(terms, t_release):
    """A released ball's flight start (t0 [s], x0 [m], v0 [m/s], the paddle's x, v, a, start=RELEASE):
    at the release instant the ball leaves with the paddle's own position and velocity."""
    x, v, a = harmonic_state(terms, t_release)
    return t_release, x, v, x, v, a, RELEASE


@jit
def harmonic_impact_step(exc, gravity, restitution, t, v_post, out):
    """One step of the exact impact map from a ball leaving the paddle at ``t`` [s] with ``v_post`` [m/s].

    Writes ``out[:] = (t_next, v_post_next, j11, j12, j21, j22)`` with the exact Jacobian of
    (t, v_post) -> (t_next, v_post_next) by implicit differentiation of gap(t_next) = 0 (the same
    formula as :mod:`kernels.chaos`'s step: d tau/dt = -(u - u') / (w - u'), d tau/dv = -tau / (w - u'),
    w the pre-impact velocity, u, u' the paddle velocities at t, t_next).  Returns False if not found.
    """
    terms = exc[0]
    x, u_before, a_before = harmonic_state(terms, t)
    t_next, found, _, u_after, a_after = next_harmonic_impact_state(exc, gravity, t, x, v_post, CONTACT,
                                                                    x, u_before, a_before)
    if not found:
        return False
    tau = t_next - t
    v_pre = v_post - gravity * tau
    approach = v_pre - u_after
    if approach >= 0.0:
        return False  # a tangent contact: the map is not differentiable there
    dtau_dt = -(u_before - u_after) / approach
    dtau_dv = -tau / approach
    j11 = 1.0 + dtau_dt
    j12 = dtau_dv
    kick = (1.0 + restitution) * a_after
    out[0] = t_next
    out[1] = bounce(restitution, v_pre, u_after)
    out[2] = j11
    out[3] = j12
    out[4] = restitution * gravity * dtau_dt + kick * j11
    out[5] = -restitution * (1.0 - gravity * dtau_dv) + kick * j12
    return True


@jit
def _catalogue_match(catalogue, lag, k, t_hit, v_pre, period, gravity):
    """The code of the catalogue row of P_lag^k that (t_hit, v_pre) lies on, or -1."""
    cycle = k * period
    for r in range(catalogue.shape[0]):
        if int(catalogue[r, 1]) != lag or int(catalogue[r, 2]) != k:
            continue
        dt = t_hit - catalogue[r, 3]
        dt -= math.floor(dt / cycle + 0.5) * cycle
        if abs(dt) < MATCH_TOLERANCE * period and abs(v_pre - catalogue[r, 4]) < MATCH_TOLERANCE * gravity * period:
            return int(catalogue[r, 0])
    return -1


@jit
def catalogue_code(catalogue, lag, k, t_hit, v_pre, period, gravity):
    """The code of the catalogue orbit a ball declared P_lag^k at (t_hit, v_pre) is on, else OTHER."""
    code = _catalogue_match(catalogue, lag, k, t_hit, v_pre, period, gravity)
    if code < 0 and lag == 2 and k % 2 == 0:
        # A ball converging to a P_1^(k/2) orbit near its flip (eigenvalue near -1) passes the lag-2 test
        # first; its impacts are on that orbit.
        code = _catalogue_match(catalogue, 1, k // 2, t_hit, v_pre, period, gravity)
    return L.OTHER if code < 0 else code


@jit
def compose_step(step, j11, j12, j21, j22):
    """The product Jacobian after one more impact-map step: ``[[step[2], step[3]], [step[4], step[5]]] @ J``.

    ``step`` is an impact step's output (t1, v1, dt1/dt, dt1/dv, dv1/dt, dv1/dv); J = [[j11, j12], [j21, j22]].
    """
    return (step[2] * j11 + step[3] * j21, step[2] * j12 + step[3] * j22,
            step[4] * j11 + step[5] * j21, step[4] * j12 + step[5] * j22)


@jit
def periodic_streaks(t_hit, v_pre, t1, v1, t2, v2, seen, streak1, streak2, k1, k2, inverse_period,
                     inverse_velocity_scale, tolerance):
    """MODEL.md section 4's two tests at one impact, in their order: lag 1 (against the previous impact, twice
    in a row) and lag 2 (against the one before, four times in a row), with ``seen`` impacts since the start.

    Returns ``(lag, k, streak1, streak2, k1, k2)``: ``lag`` 1 or 2 and its ``k`` when that test has passed
    (the ball is declared P_lag^k), else 0; the streaks and their k carry on to the next impact.
    """
    if seen >= 2:
        k = periodic_pair(t_hit, v_pre, t1, v1, inverse_period, inverse_velocity_scale, tolerance)
        streak1 = 0 if k == 0 else (streak1 + 1 if k == k1 else 1)
        k1 = k
        if streak1 >= 2:
            return 1, k, streak1, streak2, k1, k2
    if seen >= 3:
        k = periodic_pair(t_hit, v_pre, t2, v2, inverse_period, inverse_velocity_scale, tolerance)
        streak2 = 0 if k == 0 else (streak2 + 1 if k == k2 else 1)
        k2 = k
        if streak2 >= 4:
            return 2, k, streak1, streak2, k1, k2
    return 0, 0, streak1, streak2, k1, k2


@jit
def classify_harmonic_ball(exc, rules, gravity, restitution, catalogue, t0, x0, v0):
    """Label code and deciding impact index of one ball in flight from (t0, x0, v0) over a harmonic paddle.

    MODEL.md section 4's test with xi = T (``rules`` = max_impacts, rest_interval, height_limit,
    tolerance), in the order of :func:`kernels.simulate.classify_ball`: REST, lag 1, lag 2,
    TOO_HIGH.  A declared P_l^k gets the code of the ``catalogue`` row it matches (module
    constants), or OTHER.  A rest (two impacts closer than ``rest_interval``) rides the paddle
    to the release instant and the test starts afresh; a ball that never leaves (no release
    instant) or rests a second time (after a release every ball follows the same path, so it is
    then on the one sticking cycle) is REST.
    """
    max_impacts, rest_interval, height_limit, tolerance = rules
    terms, period = exc[0], exc[1]
    apex = x0 + 0.5 * v0 * v0 / gravity if v0 > 0.0 else x0
    if apex > height_limit:
        return L.TOO_HIGH, 0
    inverse_period = 1.0 / period
    inverse_velocity_scale = 1.0 / (gravity * period)
    t1 = v1 = t2 = v2 = 0.0
    streak1 = streak2 = 0
    k1 = k2 = 0
    seen = 0  # impacts since the start or the last release
    rests = 0
    start = FLIGHT
    xp, vp, ap = harmonic_state(terms, t0)  # the paddle at t0: each flight hands its impact's state on
    for n in range(1, max_impacts + 1):
        t_hit, found, paddle_x, paddle_v, paddle_a = next_harmonic_impact_state(exc, gravity, t0, x0, v0, start,
                                                                                xp, vp, ap)
        if not found:
            return L.UNRESOLVED, n - 1
        v_pre = v0 - gravity * (t_hit - t0)
        seen += 1
        if seen >= 2 and t_hit - t1 < rest_interval:
            rests += 1
            t_release = release_after(exc, gravity, t_hit)
            if rests >= 2 or t_release == math.inf:
                return L.REST, n
            t0, x0, v0, xp, vp, ap, start = _release_state(terms, t_release)
            seen = 0
            streak1 = streak2 = k1 = k2 = 0
            continue
        lag, k, streak1, streak2, k1, k2 = periodic_streaks(t_hit, v_pre, t1, v1, t2, v2, seen, streak1, streak2,
                                                            k1, k2, inverse_period, inverse_velocity_scale, tolerance)
        if lag > 0:
            return catalogue_code(catalogue, lag, k, t_hit, v_pre, period, gravity), n
        t2, v2 = t1, v1
        t1, v1 = t_hit, v_pre
        v_post = bounce(restitution, v_pre, paddle_v)
        if v_post > 0.0 and paddle_x + 0.5 * v_post * v_post / gravity > height_limit:
            return L.TOO_HIGH, n
        t0, x0, v0 = t_hit, paddle_x, v_post
        xp, vp, ap = paddle_x, paddle_v, paddle_a
        start = CONTACT
    return L.UNRESOLVED, max_impacts


@jit
def harmonic_tile_kernel(xs, vs, exc, rules, gravity, restitution, catalogue, label_out, steps_out):
    """Fill ``label_out[i, j]`` / ``steps_out[i, j]`` for balls at (xs[i], vs[j]) at t = 0 (outside R: OUTSIDE).

    R is MODEL.md section 5's set with the paddle's position x_p(0) as its floor.
    """
    harmonic_phase_tile_kernel(xs, vs, exc, rules, gravity, restitution, catalogue, 0.0, label_out, steps_out)


@jit
def harmonic_phase_tile_kernel(xs, vs, exc, rules, gravity, restitution, catalogue, t0, label_out, steps_out):
    """:func:`harmonic_tile_kernel` for balls at (xs[i], vs[j]) at ``t0`` [s] (an atlas's phase times T).

    R's floor is the paddle's position x_p(t0); the ball starts in flight above it.
    """
    height_limit = rules[2]
    floor_position, _, _ = harmonic_state(exc[0], t0)
    for i in range(xs.shape[0]):
        for j in range(vs.shape[0]):
            if not in_region(xs[i], vs[j], floor_position, height_limit, gravity):
                label_out[i, j] = L.OUTSIDE
                steps_out[i, j] = 0
                continue
            label_out[i, j], steps_out[i, j] = classify_harmonic_ball(
                exc, rules, gravity, restitution, catalogue, t0, xs[i], vs[j]
            )


@jit
def harmonic_impact_sequence_kernel(exc, gravity, restitution, t0, x0, v0, rest_interval, times, v_pre, v_post):
    """Record up to ``times.shape[0]`` impacts of one ball from (t0, x0, v0) in flight, riding and releasing at rests.

    Returns ``(count, rests)``; it stops early only when a resting ball is never released.
    """
    terms = exc[0]
    start = FLIGHT
    last = -math.inf
    rests = 0
    count = 0
    xp, vp, ap = harmonic_state(terms, t0)
    while count < times.shape[0]:
        t_hit, found, paddle_x, paddle_v, paddle_a = next_harmonic_impact_state(exc, gravity, t0, x0, v0, start,
                                                                                xp, vp, ap)
        if not found:
            break
        before = v0 - gravity * (t_hit - t0)
        after = bounce(restitution, before, paddle_v)
        times[count] = t_hit
        v_pre[count] = before
        v_post[count] = after
        count += 1
        if t_hit - last < rest_interval:
            rests += 1
            t_release = release_after(exc, gravity, t_hit)
            if t_release == math.inf:
                break
            t0, x0, v0, xp, vp, ap, start = _release_state(terms, t_release)
            last = -math.inf
        else:
            t0, x0, v0 = t_hit, paddle_x, after
            xp, vp, ap = paddle_x, paddle_v, paddle_a
            start = CONTACT
            last = t_hit
    return count, rests


@jit
def bifurcation_kernel(terms, scales, restitutions, releases, release_counts, period, gravity, rest_interval,
                       heights, transient, recorded, phase_out, velocity_out):  # fmt: skip
    """Impact phases and post-impact velocities after a transient, for parameter values x initial heights.

    Parameter value p scales every amplitude of ``terms`` by ``scales[p]`` (Gamma at a fixed
    frequency) and uses ``restitutions[p]`` and the release instants ``releases[p, :release_counts[p]]``.
    Ball b is dropped from rest at ``heights[b]`` [m] at t = 0.  Writes the phase (t mod T) / T
    and v+ [m/s] of impacts ``transient + 1 ... transient + recorded`` into
    ``phase_out[p, b, :]`` and ``velocity_out[p, b, :]`` (NaN where the ball rests for good).
    """
    base = terms.copy()
    for p in range(scales.shape[0]):
        scaled = base.copy()
        for j in range(base.shape[0]):
            scaled[j, 0] = base[j, 0] * scales[p]
        rates = scaled[:, 1]
        amplitude = scaled[:, 0]
        exc = (
            scaled, period, np.sum(amplitude * rates**2), np.sum(amplitude * rates**3),
            np.sum(amplitude * rates**4), np.sum(amplitude), releases[p, : release_counts[p]],
        )  # fmt: skip
        e = restitutions[p]
        for b in range(heights.shape[0]):
            t0, x0, v0 = 0.0, heights[b], 0.0
            start = FLIGHT
            last = -math.inf
            count = 0
            total = transient + recorded
            xp, vp, ap = harmonic_state(scaled, t0)
            while count < total:
                t_hit, found, paddle_x, paddle_v, paddle_a = next_harmonic_impact_state(exc, gravity, t0, x0, v0,
                                                                                        start, xp, vp, ap)
                if not found:
                    break
                after = bounce(e, v0 - gravity * (t_hit - t0), paddle_v)
                if count >= transient:
                    phase = t_hit / period
                    phase_out[p, b, count - transient] = phase - math.floor(phase)
                    velocity_out[p, b, count - transient] = after
                count += 1
                if t_hit - last < rest_interval:
                    t_release = release_after(exc, gravity, t_hit)
                    if t_release == math.inf:
                        break
                    t0, x0, v0, xp, vp, ap, start = _release_state(scaled, t_release)
                    last = -math.inf
                else:
                    t0, x0, v0 = t_hit, paddle_x, after
                    xp, vp, ap = paddle_x, paddle_v, paddle_a
                    start = CONTACT
                    last = t_hit
            for m in range(max(count - transient, 0), recorded):
                phase_out[p, b, m] = math.nan
                velocity_out[p, b, m] = math.nan
