"""The chaos stroke's impact map: its exact Jacobian, Lyapunov exponents, bottom-point states, height bound.

The impact map (thesis 3.3, MODEL.md sections 1-3) takes the state right after impact n,
``(t_n [s], v_n [m/s])`` (impact time and post-impact ball velocity; the ball sits on the paddle,
at x_P(t_n)), to the state right after impact n + 1.  Only t_n mod T_c matters: the map commutes
with shifts by the paddle period.  Write u(t) and a(t) for the paddle velocity and acceleration,
tau = t_{n+1} - t_n and v^- = v_n - g tau.  The next impact solves

    G(tau; t_n, v_n) = x_P(t_n) + v_n tau - g tau^2 / 2 - x_P(t_n + tau) = 0,

and implicit differentiation (x_P is C^1, so this holds across piece boundaries) gives the exact
Jacobian with r = v^- - u(t_{n+1}) < 0, the relative approach velocity:

    dtau/dt_n = -(u(t_n) - u(t_{n+1})) / r,      dtau/dv_n = -tau / r,
    dt_{n+1}/d. = [1 + dtau/dt_n,  dtau/dv_n],
    dv_{n+1}/d. = -e dv^-/d. + (1 + e) a(t_{n+1}) dt_{n+1}/d.,   dv^-/d. = [-g dtau/dt_n, 1 - g dtau/dv_n].

Its determinant is -e (v_n - u(t_n)) / (v^- - u(t_{n+1})) > 0; the relative velocities telescope
(v^+ - u = -e (v^- - u) at every impact), so the two Lyapunov exponents sum to 2 ln e per impact.
A test compares this Jacobian with central differences of the simulated map.

**Rest and release.** Under chaos a ball that comes to rest (two impacts closer than
``rest_interval``) rides the paddle and is released at the start of the next piece with
acceleration below -g, with the paddle's state there (MODEL.md section 3).  Every nearby state
that comes to rest leaves at the same instant with the same velocity, so the tangent map of a rest
is exactly zero (log-stretching -inf): the ball forgets its past.  :func:`lyapunov_exponents`
therefore measures the exponents *between resets*: the step that ends in a rest is not averaged,
the tangent basis restarts (identity) at the first impact after the release, and the number of
rests is reported next to the exponents.  Two cases are absorbing, and get exponents -inf:

* ``came_to_rest``: on a trajectory with no piece below -g a resting ball is never released;
* ``sticking_cycle``: every release starts from the same state (the paddle's at the release
  instant, up to whole periods), so when the flight from it comes back to rest the motion is a
  periodic cycle that ends in a rest, superstable however much the flight stretches.  It is
  declared when the last :data:`STICKING_REPEATS` intervals between rests match in impacts and
  in time (to :data:`STICKING_TOLERANCE`).  On the chaotic attractor the flight from the release
  point is itself chaotic, so round-off makes every excursion different: the rests then recur
  at irregular intervals and the exponent between resets is the meaningful number.

Imports numpy, numba and math only, like every kernel.
"""

import math
from typing import NamedTuple

import numpy as np

from ._numba import jit
from .arguments import check_instance
from .balls import MAX_SAMPLE_SPAN, BallStates
from .budget import check_allocation, check_flight, check_impacts
from .designs import CHAOS_BOTTOM_PHASE, chaos_trajectory
from .errors import BasinAtlasError
from .params import DEFAULT_REST_INTERVAL, DEFAULT_RESTITUTION, GRAVITY, check_finite, check_int, check_range
from .simulate import (
    END_BUDGET,
    END_REST,
    END_TRAJECTORY,
    bounce,
    locate_piece,
    next_impact,
    paddle_state,
    release_time,
)
from .trajectory import Trajectory

__all__ = [
    "BottomPointStates",
    "LyapunovEstimate",
    "bottom_point_states",
    "height_bound",
    "impact_step",
    "lyapunov_exponents",
]


#: Equal intervals between consecutive rests that declare a sticking cycle ...
STICKING_REPEATS = 3
#: ... when they agree to this many seconds (and exactly in impacts).
STICKING_TOLERANCE = 1e-9


@jit(inline="always")
def _step_jacobian(gravity, restitution, tau, v_pre, u_before, u_after, a_after):
    """Entries (j11, j12, j21, j22) of d(t_{n+1}, v_{n+1}) / d(t_n, v_n); see the module docstring."""
    approach = v_pre - u_after  # < 0 at an impact
    dtau_dt = -(u_before - u_after) / approach
    dtau_dv = -tau / approach
    j11 = 1.0 + dtau_dt
    j12 = dtau_dv
    # The derivative of bounce() through u(t_{n+1}): du/dt = a, so (1 + e) a per unit of t_{n+1}.
    kick = (1.0 + restitution) * a_after
    j21 = restitution * gravity * dtau_dt + kick * j11
    j22 = -restitution * (1.0 - gravity * dtau_dv) + kick * j12
    return j11, j12, j21, j22


@jit
def impact_step_kernel(paddle, gravity, restitution, t, v_post, out):
    """One step of the exact impact map from a ball on the paddle at ``t`` [s] leaving at ``v_post`` [m/s].

    ``paddle`` is ``Trajectory.kernel_args()``.  Writes ``out[:] = (t_next, v_post_next, j11, j12,
    j21, j22)``; returns False (``out`` untouched) when a one-shot trajectory ends before the next impact.
    """
    table = paddle[0]
    i, offset = locate_piece(paddle, t)
    x, u_before = paddle_state(paddle, i, offset, t)
    t_next, i, offset, found = next_impact(paddle, gravity, t, x, v_post, True, i, offset)
    if not found:
        return False
    _, u_after = paddle_state(paddle, i, offset, t_next)
    tau = t_next - t
    v_pre = v_post - gravity * tau
    out[0] = t_next
    out[1] = bounce(restitution, v_pre, u_after)
    out[2], out[3], out[4], out[5] = _step_jacobian(gravity, restitution, tau, v_pre, u_before, u_after, table[i, 4])
    return True


@jit
def lyapunov_kernel(paddle, gravity, restitution, rest_interval, t0, x0, v0, transient, impacts, out):
    """Both Lyapunov exponents of the impact map by QR (Gram-Schmidt) on the exact 2x2 Jacobians.

    ``paddle`` is ``Trajectory.kernel_args()``.  The ball flies from (t0, x0, v0); the first
    ``transient`` impacts are not averaged, then ``impacts`` impacts are.  Rest-and-release resets
    the tangent basis (module docstring).

    Writes ``out[:] = (sum log r11, sum log r22, steps averaged, rests, measured time [s],
    impacts per cycle of a sticking cycle or 0)`` and returns the end code (END_BUDGET, or
    END_REST when the ball is never released).
    """
    table = paddle[0]
    total = transient + impacts
    i, offset = locate_piece(paddle, t0)
    t_hit, i, offset, found = next_impact(paddle, gravity, t0, x0, v0, False, i, offset)
    if not found:
        return END_TRAJECTORY
    _, u_hit = paddle_state(paddle, i, offset, t_hit)
    v_post = bounce(restitution, v0 - gravity * (t_hit - t0), u_hit)
    # Orthonormal tangent basis q1 = (q11, q21), q2 = (q12, q22) in (t [s], v / g [s]) coordinates.
    q11, q21, q12, q22 = 1.0, 0.0, 0.0, 1.0
    log1 = log2 = 0.0
    averaged = 0
    rests = 0
    measure_start = math.nan
    end_time = t_hit
    code = END_BUDGET
    # Intervals between rests, in impacts and seconds, and how often the same one repeated.
    last_rest_n, last_rest_t = -1, 0.0
    gap_n, gap_t = -1, 0.0
    repeats = 0
    for n in range(1, total + 1):
        t_now, u_now = t_hit, u_hit
        x_now = paddle_state(paddle, i, offset, t_now)[0]
        t_hit, i, offset, found = next_impact(paddle, gravity, t_now, x_now, v_post, True, i, offset)
        if not found:
            code = END_TRAJECTORY
            break
        _, u_hit = paddle_state(paddle, i, offset, t_hit)
        tau = t_hit - t_now
        v_pre = v_post - gravity * tau
        if tau < rest_interval:
            # At rest: ride, then release with the paddle's state; the tangent map is zero.
            if n > transient:
                rests += 1
            if last_rest_n >= 0:
                same = n - last_rest_n == gap_n and abs((t_hit - last_rest_t) - gap_t) < STICKING_TOLERANCE
                repeats = repeats + 1 if same else 0
                gap_n, gap_t = n - last_rest_n, t_hit - last_rest_t
            last_rest_n, last_rest_t = n, t_hit
            t_release, i, offset = release_time(paddle, gravity, t_hit, i, offset)
            if t_release == math.inf:
                end_time = t_hit
                code = END_REST
                break
            x_release, v_release = paddle_state(paddle, i, offset, t_release)
            t_hit, i, offset, found = next_impact(paddle, gravity, t_release, x_release, v_release, True, i, offset)
            if not found:
                code = END_TRAJECTORY
                break
            _, u_hit = paddle_state(paddle, i, offset, t_hit)
            v_post = bounce(restitution, v_release - gravity * (t_hit - t_release), u_hit)
            q11, q21, q12, q22 = 1.0, 0.0, 0.0, 1.0
            end_time = t_hit
            continue
        v_post = bounce(restitution, v_pre, u_hit)
        end_time = t_hit
        if n <= transient:
            continue
        if averaged == 0:
            measure_start = t_now
        j11, j12, j21, j22 = _step_jacobian(gravity, restitution, tau, v_pre, u_now, u_hit, table[i, 4])
        # In (t, v/g) coordinates both components are seconds: J' = diag(1, 1/g) J diag(1, g).
        j12 *= gravity
        j21 /= gravity
        w11 = j11 * q11 + j12 * q21
        w21 = j21 * q11 + j22 * q21
        w12 = j11 * q12 + j12 * q22
        w22 = j21 * q12 + j22 * q22
        r11 = math.sqrt(w11 * w11 + w21 * w21)
        q11, q21 = w11 / r11, w21 / r11
        projection = q11 * w12 + q21 * w22
        w12 -= projection * q11
        w22 -= projection * q21
        r22 = math.sqrt(w12 * w12 + w22 * w22)
        q12, q22 = w12 / r22, w22 / r22
        log1 += math.log(r11)
        log2 += math.log(r22)
        averaged += 1
    out[0] = log1
    out[1] = log2
    out[2] = averaged
    out[3] = rests
    out[4] = end_time - measure_start if averaged else 0.0
    # A cycle must still be running at the end: its last rest came at most one cycle ago.
    cycling = repeats >= STICKING_REPEATS and total - last_rest_n <= gap_n
    out[5] = gap_n if cycling else 0
    return code


# ---------------------------------------------------------------------------------------- wrappers


def impact_step(trajectory, time, post_velocity, *, restitution=DEFAULT_RESTITUTION, gravity=GRAVITY):
    """One step of the exact impact map and its exact Jacobian (module docstring).

    Args:
        trajectory: the paddle (:class:`kernels.Trajectory`).
        time: impact time t_n [s]; the ball is on the paddle there.
        post_velocity: ball velocity right after that impact, v_n [m/s].
        restitution: e, in (0, 1); gravity: g [m/s^2].

    Returns:
        ``(t_next [s], v_next [m/s], jacobian)``: the next impact and d(t_next, v_next)/d(t_n, v_n),
        a 2x2 array in units [[1, s^2/m], [m/s^2, 1]].  No rest test: a step is one impact.
    """
    check_instance("trajectory", trajectory, Trajectory, "a kernels.Trajectory")
    time = check_finite("time", time)
    post_velocity = check_finite("post_velocity", post_velocity)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    gravity = check_range("gravity", gravity, 0.0)
    out = np.empty(6)
    if not impact_step_kernel(trajectory.kernel_args(), gravity, restitution, time, post_velocity, out):
        raise BasinAtlasError(f"{trajectory.name} ends before the ball leaving at time={time!r} s with "
                              f"post_velocity={post_velocity!r} m/s comes back down")
    return float(out[0]), float(out[1]), out[2:].reshape(2, 2).copy()


class LyapunovEstimate(NamedTuple):
    """Lyapunov exponents of the impact map, averaged over ``impacts`` impacts between resets.

    Attributes:
        largest: largest exponent [1/impact].
        smallest: the other exponent [1/impact]; ``largest + smallest`` is 2 ln e up to end effects.
        largest_per_second: the largest exponent per second of measured time [1/s], rides included.
        impacts: impacts averaged (rest steps excluded).
        rests: rest-and-release resets after the transient.
        duration: measured time [s].
        came_to_rest: the ball came to rest and is never released (exponents -inf).
        sticking_cycle: impacts per cycle when the motion is a cycle that ends in a rest each time
            (superstable, exponents -inf), else 0.
    """

    largest: float
    smallest: float
    largest_per_second: float
    impacts: int
    rests: int
    duration: float
    came_to_rest: bool
    sticking_cycle: int


def lyapunov_exponents(
    trajectory,
    position,
    velocity,
    *,
    start_time=None,
    restitution=DEFAULT_RESTITUTION,
    gravity=GRAVITY,
    impacts=20_000,
    transient=1_000,
    rest_interval=DEFAULT_REST_INTERVAL,
):
    """Both Lyapunov exponents of the impact map of a ball in flight from (position [m], velocity [m/s]).

    QR (Gram-Schmidt) on the exact Jacobians (module docstring); the first ``transient`` impacts are
    discarded.  Rests reset the tangent basis; a ball never released again, or one in a sticking
    cycle, gives -inf (module docstring).

    Args:
        trajectory: the paddle (:class:`Trajectory`), usually :func:`chaos_trajectory`.
        position, velocity: the ball's state at ``start_time`` [m], [m/s], above the paddle.
        start_time: [s] (default: the trajectory's start).
        restitution: e, in (0, 1); gravity: g [m/s^2].
        impacts: impacts averaged over; transient: impacts discarded first.
        rest_interval: two impacts closer than this [s] mean a rest (ride-and-release follows).

    Returns:
        :class:`LyapunovEstimate` (per impact and per second).

    >>> estimate = lyapunov_exponents(chaos_trajectory(0.03, 2 * 9.81), 0.5, 0.0, impacts=5000)
    >>> estimate.largest > 0.3
    True
    """
    check_instance("trajectory", trajectory, Trajectory, "a kernels.Trajectory")
    start_time = trajectory.start_time if start_time is None else check_finite("start_time", start_time)
    position = check_finite("position", position)
    velocity = check_finite("velocity", velocity)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    gravity = check_range("gravity", gravity, 0.0)
    impacts = check_int("impacts", impacts, 1)
    transient = check_int("transient", transient, 0)
    check_impacts("impacts", impacts, impacts=impacts + transient, hint="lower impacts or transient")
    if trajectory.periodic:
        check_flight("trajectory", trajectory, period=trajectory.period, gravity=gravity,
                     height=max(position, 0.0) + velocity * velocity / (2.0 * gravity),
                     hint=f"give a trajectory with a longer period or a lower ball (position={position!r} m, "
                          f"velocity={velocity!r} m/s, gravity={gravity!r} m/s^2)")
    rest_interval = check_range("rest_interval", rest_interval, 0.0, low_open=False)
    if not trajectory.periodic:
        raise BasinAtlasError(f"{trajectory.name} is one-shot; Lyapunov exponents need a periodic trajectory")
    sums = np.zeros(6)
    end = lyapunov_kernel(
        trajectory.kernel_args(), gravity, restitution, rest_interval, start_time, position, velocity,
        transient, impacts, sums,
    )  # fmt: skip
    averaged, rests, duration, cycle = int(sums[2]), int(sums[3]), float(sums[4]), int(sums[5])
    came_to_rest = end == END_REST or averaged == 0
    if came_to_rest or cycle:
        return LyapunovEstimate(-math.inf, -math.inf, -math.inf, averaged, rests, duration, came_to_rest, cycle)
    return LyapunovEstimate(
        float(sums[0] / averaged),
        float(sums[1] / averaged),
        float(sums[0] / duration) if duration > 0 else math.nan,
        averaged,
        rests,
        duration,
        False,
        0,
    )


class BottomPointStates(NamedTuple):
    """One ball's states at consecutive chaos bottom points (phase 0.75, paddle at (-A, 0)).

    Attributes:
        time: sample times [s]; position [m] and velocity [m/s]: the ball's state there (absolute
            frame, like the atlas); resting: the ball rides the paddle (then it is at (-A, 0)).
        max_apex: highest apex [m] of the flights in flight at a sample, x + v^2 / (2 g).  A flight
            that spans no bottom point lasts less than T_c, so it peaks below A + g T_c^2 / 2;
            ``max_apex`` is the true highest apex of the run whenever it exceeds that.
        impacts: impacts during the sampled window.
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    resting: np.ndarray
    max_apex: float
    impacts: int


def bottom_point_states(
    stroke,
    acceleration,
    position,
    velocity=0.0,
    *,
    samples=100_000,
    burn_in=1_000,
    restitution=DEFAULT_RESTITUTION,
    gravity=GRAVITY,
    rest_interval=DEFAULT_REST_INTERVAL,
):
    """Sample one ball on the chaos stroke at ``samples`` bottom points, after ``burn_in`` of them.

    Args:
        stroke: A [m]; acceleration: a_c [m/s^2] (MODEL.md 2.2).
        position, velocity: the ball's free-flight state at t = 0 [m], [m/s] (the paddle is at x = 0
            there, moving up); position must be above the paddle.
        samples: bottom points recorded, >= 1; burn_in: bottom points skipped first, >= 0.
    restitution: e, in (0, 1); gravity: g [m/s^2]; rest_interval: the rest test's interval [s].

    Returns:
        :class:`BottomPointStates`.  Ride-and-release applies at rest (MODEL.md section 3).
    """
    trajectory = chaos_trajectory(stroke, acceleration)
    position = check_finite("position", position)
    velocity = check_finite("velocity", velocity)
    if position < 0.0:
        raise BasinAtlasError(f"position={position!r} m is below the paddle (x = 0 at t = 0); start the ball above it")
    samples = check_int("samples", samples, 1)
    burn_in = check_int("burn_in", burn_in, 0)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    gravity = check_range("gravity", gravity, 0.0)
    start_apex = position + velocity * velocity / (2.0 * gravity)
    bound = height_bound(stroke, acceleration, restitution, gravity)
    if start_apex > bound:  # the ball starts too high: name the part of the state that lifts it most
        lift = velocity * velocity / (2.0 * gravity)
        name, value = ("position", position) if position >= lift else ("velocity", velocity)
    else:
        name, value = ("stroke", stroke)
    check_flight(name, value, period=trajectory.period, gravity=gravity, height=max(start_apex, bound),
                 hint=f"give a longer chaos period (a larger stroke or a smaller acceleration) or a lower ball "
                      f"(gravity={gravity!r} m/s^2; restitution={restitution!r} sets the height bound "
                      f"{bound:.3g} m, Proposition 1)")
    # The sample times, states and apexes: about 6 float64 arrays of burn_in + samples, made before any check below.
    check_allocation("samples", samples, items=samples + burn_in, item_bytes=48, hint="lower samples or burn_in")
    check_impacts("samples", samples, impacts=samples + burn_in, hint="lower samples or burn_in")
    span = (CHAOS_BOTTOM_PHASE + burn_in + samples) * trajectory.period
    if span > MAX_SAMPLE_SPAN:  # checked here, where the stroke and acceleration that set the period can be named
        raise BasinAtlasError(
            f"stroke={stroke!r} m and acceleration={acceleration!r} m/s^2 give a chaos period of "
            f"{trajectory.period:.3g} s, so {burn_in + samples:,} bottom points (samples + burn_in) span {span:.3g} s, "
            f"over the {MAX_SAMPLE_SPAN:g} s one call simulates; lower samples or burn_in, or give a shorter period")
    balls = BallStates(0.0, [position], [velocity], restitution)
    bottoms = (CHAOS_BOTTOM_PHASE + np.arange(burn_in + samples)) * trajectory.period
    if burn_in:
        balls.sample(trajectory, bottoms[:burn_in], gravity=gravity, rest_interval=rest_interval)
    before = int(balls.impacts[0])
    times = bottoms[burn_in:]
    x, v, resting = balls.sample(trajectory, times, gravity=gravity, rest_interval=rest_interval)
    x, v, resting = x[0], v[0], resting[0]
    apex = np.where(resting, x, x + 0.5 * v * v / gravity)
    return BottomPointStates(times, x, v, resting, float(apex.max()), int(balls.impacts[0]) - before)


def height_bound(stroke, acceleration, restitution=DEFAULT_RESTITUTION, gravity=GRAVITY):
    """Proposition 1: the ball stays below ((1 + e) / (1 - e))^2 a_c A / g [m] under the chaos stroke.

    Args:
        stroke: A [m]; acceleration: a_c [m/s^2]; restitution: e; gravity: g [m/s^2].

    >>> round(height_bound(0.03, 2 * 9.81), 6)
    4.86
    """
    stroke = check_range("stroke", stroke, 0.0)
    acceleration = check_range("acceleration", acceleration, 0.0)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    gravity = check_range("gravity", gravity, 0.0)
    return ((1.0 + restitution) / (1.0 - restitution)) ** 2 * acceleration * stroke / gravity


def stability_limit(restitution=DEFAULT_RESTITUTION, gravity=GRAVITY):
    """|a| [m/s^2] past which an orbit of one impact per period on a paddle accelerating at -|a| is unstable.

    (4.17), MODEL.md section 7: stable for -2 g (1 + e^2) / (1 + e)^2 < a < 0; at the limit an
    eigenvalue crosses -1 (period doubling). With ``gravity=1`` it is in units of g.

    Args:
        restitution: e, in (0, 1); gravity: g [m/s^2].
    """
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    gravity = check_range("gravity", gravity, 0.0)
    return 2.0 * gravity * (1.0 + restitution**2) / (1.0 + restitution) ** 2
