"""P_l^k orbits of a general periodic excitation: found by Newton on the exact impact map, with their stability.

The state is the one right after an impact, ``(t [s], v [m/s])``; the map and its exact Jacobian
are :func:`kernels.sinusoid.harmonic_impact_step`.  A P_l^k orbit solves F^l(t, v) = (t + k T, v).

Where the guesses come from (nothing is listed):

* **P_1^k** for any excitation: the ball must come back to the same paddle position k T later,
  so it leaves at v+ = g k T / 2, and the impact law then asks the paddle velocity to be
  u* = v+ (1 - e) / (1 + e).  Every root of u(t) = u* on one period (a proven scan,
  :func:`kernels.excitation.periodic_roots`) is a guess; Newton on the exact map confirms it
  (the flight must not touch the paddle in between, which the exact solver decides).
* **P_2^k**: the period-doubled partner of each P_1^k near its flip (eigenvector of -1), and the
  attractors of balls dropped from a spread of heights (the last impacts of each run).

``det DF^l = e^(2l)``, so stability is lost through a real eigenvalue +1 (fold) or -1 (flip,
period doubling); :func:`flip_parameter` locates a flip by bisection on p(-1) = 1 + tr + det.
"""

import math
from typing import NamedTuple

import numpy as np

from ._numba import jit
from .errors import BasinAtlasError
from .excitation import Harmonics, PiecewiseExcitation, periodic_roots
from .params import check_int, check_range, short_repr
from .piecewise import piecewise_cycle_kernel, piecewise_impact_sequence_kernel
from .sinusoid import compose_step, harmonic_impact_sequence_kernel, harmonic_impact_step, harmonic_state

__all__ = [
    "SweepBranch",
    "CATALOGUE_CODES",
    "HarmonicOrbit",
    "OrbitSearchError",
    "catalogue_rows",
    "continue_orbit",
    "sweep_branches",
    "find_orbits",
    "flip_parameter",
    "phase_copies",
    "solve_orbit",
]

#: Newton stops when |residual t| + |residual v| / g is below this [s].
NEWTON_TOLERANCE = 1e-13
#: Newton iterations before giving up.
NEWTON_ITERATIONS = 60
#: Two orbits are the same when their canonical impact states agree to this (fraction of T, of g T).
SAME_ORBIT = 1e-7
#: Flights shorter than this fraction of T are chatter, not an orbit.
SHORTEST_FLIGHT = 1e-6


class OrbitSearchError(BasinAtlasError):
    """No P_l^k orbit near the guess (Newton failed), with the reason."""


class HarmonicOrbit(NamedTuple):
    """One P_l^k orbit of a harmonic excitation, in its canonical form.

    ``impact_times`` [s] has the l impacts of one cycle, the first in [0, T) and the others after
    it (all in [0, k T + T)); ``impact_positions`` [m], ``v_pre`` and ``v_post`` [m/s] and
    ``apex_heights`` [m, absolute] go with them.  ``eigenvalues`` of DF^l; ``stable`` when both
    moduli are below 1.  ``flip`` is p(-1) = 1 + tr + det (its sign change marks a period doubling).
    """

    l: int
    k: int
    impact_times: np.ndarray
    impact_positions: np.ndarray
    v_pre: np.ndarray
    v_post: np.ndarray
    apex_heights: np.ndarray
    eigenvalues: np.ndarray
    eigenvalue_modulus: float
    stable: bool
    flip: float


@jit
def cycle_kernel(exc, gravity, restitution, t, v, impacts, out):
    """``impacts`` steps of the exact map from (t, v) with the product Jacobian.

    Writes ``out[:] = (t_l, v_l, J11, J12, J21, J22, shortest flight [s])``; False when a step fails.
    """
    step = np.empty(6)
    j11, j12, j21, j22 = 1.0, 0.0, 0.0, 1.0
    shortest = math.inf
    for _ in range(impacts):
        if not harmonic_impact_step(exc, gravity, restitution, t, v, step):
            return False
        shortest = min(shortest, step[0] - t)
        j11, j12, j21, j22 = compose_step(step, j11, j12, j21, j22)
        t, v = step[0], step[1]
    out[0], out[1], out[2], out[3], out[4], out[5], out[6] = t, v, j11, j12, j21, j22, shortest
    return True


def _cycle(excitation, restitution, t, v, l):
    out = np.empty(7)
    if isinstance(excitation, PiecewiseExcitation):
        ok = piecewise_cycle_kernel(excitation.kernel_args(), excitation.gravity, restitution, float(t), float(v), l,
                                    np.empty(6), out)  # fmt: skip
    else:
        ok = cycle_kernel(excitation.kernel_args(), excitation.gravity, restitution, float(t), float(v), l, out)
    return out if ok else None


def _check_excitation(excitation, name="excitation"):
    if not isinstance(excitation, (Harmonics, PiecewiseExcitation)):
        raise BasinAtlasError(f"{name}={short_repr(excitation)} must be a kernels.excitation.Harmonics "
                              "(a sinusoid or a sum of harmonics) or a PiecewiseExcitation")  # fmt: skip


def _position(excitation, t):
    """The paddle's position [m] at ``t`` [s]."""
    if isinstance(excitation, PiecewiseExcitation):
        return float(excitation.state(t)[0])
    return harmonic_state(excitation.table, t)[0]


def solve_orbit(excitation, restitution, l, k, t_guess, v_guess):
    """Newton's method for a P_l^k orbit from the guess (t [s], v+ [m/s]); returns :class:`HarmonicOrbit`.

    Raises:
        OrbitSearchError: Newton did not converge, a step has no impact, DF^l - I is singular,
            or the cycle holds a flight shorter than 1e-6 T (chatter).
    """
    _check_excitation(excitation)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    l = check_int("l", l, 1, 8)
    k = check_int("k", k, 1, 64)
    period, g = excitation.period, excitation.gravity
    t, v = float(t_guess), float(v_guess)
    for _ in range(NEWTON_ITERATIONS):
        out = _cycle(excitation, restitution, t, v, l)
        if out is None:
            raise OrbitSearchError(f"P{l}^{k} near t={t_guess!r} s, v={v_guess!r} m/s: a flight has no impact")
        residual = np.array([out[0] - t - k * period, out[1] - v])
        if abs(residual[0]) + abs(residual[1]) / g < NEWTON_TOLERANCE:
            break
        jac = np.array([[out[2] - 1.0, out[3]], [out[4], out[5] - 1.0]])
        if abs(np.linalg.det(jac)) < 1e-14:
            raise OrbitSearchError(f"P{l}^{k} near t={t_guess!r} s: DF^l - I is singular (a fold)")
        dt, dv = np.linalg.solve(jac, -residual)
        if abs(dt) > period / 2 or abs(dv) > g * period:
            raise OrbitSearchError(f"P{l}^{k} near t={t_guess!r} s: Newton's step left the guess's neighbourhood")
        if not (v + dv > 0):
            raise OrbitSearchError(f"P{l}^{k} near t={t_guess!r} s: the take-off velocity became {v + dv!r} m/s")
        t, v = t + dt, v + dv
    else:
        raise OrbitSearchError(f"P{l}^{k} near t={t_guess!r} s, v={v_guess!r} m/s: Newton did not converge")
    return _describe(excitation, restitution, l, k, t, v)


def _describe(excitation, restitution, l, k, t, v):
    period, g = excitation.period, excitation.gravity
    times, v_post = [t], [v]
    for _ in range(l):
        out = _cycle(excitation, restitution, times[-1], v_post[-1], 1)
        if out is None:
            raise OrbitSearchError(f"P{l}^{k} at t={t!r} s: a flight has no impact")
        times.append(out[0])
        v_post.append(out[1])
    flights = np.diff(times)
    if np.min(flights) < SHORTEST_FLIGHT * period:
        raise OrbitSearchError(f"P{l}^{k} at t={t!r} s: a flight of {np.min(flights)!r} s is chatter, not an orbit")
    times = np.array(times[:l])
    v_post = np.array(v_post[:l])
    v_pre = np.empty(l)
    for i in range(l):
        v_pre[i] = v_post[i - 1] - g * (times[i] - times[i - 1] + (k * period if i == 0 else 0.0))
    # Canonical form: start at the impact earliest in its period, shifted into [0, T).
    phases = times - np.floor(times / period) * period
    first = int(np.argmin(phases))
    order = [(first + i) % l for i in range(l)]
    times = np.array([times[i] + (k * period if i < first else 0.0) for i in order])
    times -= math.floor(times[0] / period) * period
    v_pre, v_post = v_pre[order], v_post[order]
    positions = np.array([_position(excitation, s) for s in times])
    apex = positions + np.where(v_post > 0, v_post**2 / (2 * g), 0.0)
    cycle = _cycle(excitation, restitution, times[0], v_post[0], l)
    jac = np.array([[cycle[2], cycle[3]], [cycle[4], cycle[5]]])
    eigenvalues = np.linalg.eigvals(jac).astype(complex)
    modulus = float(np.max(np.abs(eigenvalues)))
    flip = float(1.0 + np.trace(jac) + np.linalg.det(jac))
    return HarmonicOrbit(l, k, times, positions, v_pre, v_post, apex, eigenvalues, modulus, modulus < 1.0, flip)


def same_orbit(a, b, period, gravity):
    """Whether two canonical orbits are one (same l, k and impacts to :data:`SAME_ORBIT`)."""
    if a.l != b.l or a.k != b.k:
        return False
    return bool(
        np.all(np.abs(a.impact_times - b.impact_times) < SAME_ORBIT * period)
        and np.all(np.abs(a.v_post - b.v_post) < SAME_ORBIT * gravity * period)
    )


def _repeats_shorter(orbit, period, gravity):
    """Whether a P_2^k orbit is a P_1^(k/2) orbit traversed twice."""
    if orbit.l != 2 or orbit.k % 2:
        return False
    half = orbit.impact_times[1] - orbit.impact_times[0]
    return bool(
        abs(half - orbit.k * period / 2) < SAME_ORBIT * period
        and abs(orbit.v_post[1] - orbit.v_post[0]) < SAME_ORBIT * gravity * period
    )


def phase_copies(orbit, period):
    """The distinct copies of ``orbit`` shifted by whole periods: a list of impact-time arrays modulo k T [s].

    A P_l^k orbit has up to k copies (t -> t + p T, p < k), distinct attractors of the atlas's
    states at t = 0; P12A and P12B are the two copies of P_1^2 on the thesis's paddle.
    """
    cycle = orbit.k * period
    copies = []
    for p in range(orbit.k):
        shifted = np.mod(orbit.impact_times + p * period, cycle)  # in the orbit's impact order
        if not any(np.allclose(np.sort(shifted), np.sort(c), rtol=0, atol=SAME_ORBIT * period) for c in copies):
            copies.append(shifted)
    return copies


def _p1k_guesses(excitation, restitution, k):
    """Take-off states (t [s], v+ [m/s]) where the paddle velocity is the P_1^k one (module docstring)."""
    g, period = excitation.gravity, excitation.period
    take_off = g * k * period / 2
    target = take_off * (1 - restitution) / (1 + restitution)
    if target > excitation.velocity_bound:
        return []
    if isinstance(excitation, PiecewiseExcitation):
        # v_p is linear on each piece: its crossings of u* are exact.
        guesses = []
        for t_start, duration, _, v_start, a in excitation.trajectory.table:
            if a != 0.0:
                s = (target - v_start) / a
                if 0.0 <= s < duration:
                    guesses.append((float(t_start + s), take_off))
        return guesses
    if excitation.is_sinusoid:
        # u = A omega cos(omega t + phi0) = u*: theta = +-acos(u* / (A omega)), both roots in closed form.
        amplitude, omega, phase = excitation.table[0]
        theta = math.acos(target / (amplitude * omega))
        return [(((sign * theta - phase) / omega) % period, take_off) for sign in (1.0, -1.0)]
    terms = excitation.table
    roots = periodic_roots(
        lambda t: harmonic_state(terms, t)[1] - target,
        lambda t: harmonic_state(terms, t)[2],
        excitation.acceleration_bound,
        excitation.jerk_bound,
        period,
        pieces=64 * max(excitation.harmonics),
    )
    return [(t, take_off) for t, _ in roots]


def _attractor_guesses(excitation, restitution, l_max, k_max, heights, transient=400, recorded=8):
    """(l, k, t, v+) of P_l^k patterns in the last impacts of balls dropped from ``heights`` [m]."""
    g, period = excitation.gravity, excitation.period
    exc = excitation.kernel_args()
    guesses = []
    n = transient + recorded
    times, v_pre, v_post = np.empty(n), np.empty(n), np.empty(n)
    for height in heights:
        if isinstance(excitation, PiecewiseExcitation):
            count = piecewise_impact_sequence_kernel(exc, g, restitution, 0.0, float(height), 0.0, 1e-3, times, v_pre,
                                                     v_post)  # fmt: skip
        else:
            count, _ = harmonic_impact_sequence_kernel(exc, g, restitution, 0.0, float(height), 0.0, 1e-3, times,
                                                       v_pre, v_post)  # fmt: skip
        if count < n:
            continue
        t, v = times[transient:], v_post[transient:]
        for l in range(1, l_max + 1):
            lags = (t[l:] - t[:-l]) / period
            k = int(round(lags[0]))
            if 1 <= k <= k_max and np.all(np.abs(lags - k) < 1e-4) and np.all(np.abs(v[l:] - v[:-l]) < 1e-4 * g * period):
                guesses.append((l, k, float(t[-1]), float(v[-1])))
                break
    return guesses


def find_orbits(excitation, restitution, *, l_max=2, k_max=4, heights=None):
    """The P_l^k orbits (l <= ``l_max``, k <= ``k_max``) of ``excitation`` at ``restitution``, stable or not.

    Args:
        excitation: :class:`kernels.excitation.Harmonics`.
        restitution: e in (0, 1).
        heights: drop heights [m] of the attractor search (default 12 heights up to g (k_max T)^2 / 2).

    Returns:
        list of :class:`HarmonicOrbit`, distinct, sorted by (l, k, first impact time).

    >>> from basin_atlas.kernels.excitation import sinusoid
    >>> [(o.l, o.k, o.stable) for o in find_orbits(sinusoid(gamma=1.2, frequency=10.0), 0.5, k_max=1)]
    [(1, 1, True), (1, 1, False)]
    """
    _check_excitation(excitation)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    l_max = check_int("l_max", l_max, 1, 4)
    k_max = check_int("k_max", k_max, 1, 16)
    period, g = excitation.period, excitation.gravity
    found = []

    def add(orbit):
        if _repeats_shorter(orbit, period, g):
            return  # a shorter orbit run twice (P_1^k solves the P_2^2k equations too)
        if not any(same_orbit(orbit, other, period, g) for other in found):
            found.append(orbit)

    for k in range(1, k_max + 1):
        for t, v in _p1k_guesses(excitation, restitution, k):
            try:
                orbit = solve_orbit(excitation, restitution, 1, k, t, v)
            except OrbitSearchError:
                continue
            add(orbit)
            if l_max >= 2 and orbit.flip < 0:
                # Past its flip: the period-doubled P_2^2k partner lies along the eigenvector of the eigenvalue < -1.
                for guess in _flip_guesses(excitation, restitution, orbit):
                    try:
                        add(solve_orbit(excitation, restitution, 2, 2 * k, *guess))
                    except OrbitSearchError:
                        pass
    if heights is None:
        top = g * (k_max * period) ** 2 / 2
        heights = excitation.max_position + np.linspace(0.02, 1.0, 12) * top
    for l, k, t, v in _attractor_guesses(excitation, restitution, l_max, k_max, heights):
        try:
            add(solve_orbit(excitation, restitution, l, k, t, v))
        except OrbitSearchError:
            continue
    found = [o for o in found if o.l <= l_max and o.k <= k_max]
    found.sort(key=lambda o: (o.l, o.k, float(o.impact_times[0])))
    return found


def _flip_guesses(excitation, restitution, orbit):
    cycle = _cycle(excitation, restitution, orbit.impact_times[0], orbit.v_post[0], 1)
    jac = np.array([[cycle[2], cycle[3]], [cycle[4], cycle[5]]])
    values, vectors = np.linalg.eig(jac)
    index = int(np.argmin(values.real))
    direction = vectors[:, index].real
    direction /= math.hypot(direction[0] / excitation.period, direction[1] / (excitation.gravity * excitation.period))
    guesses = []
    for size in (1e-3, 1e-2, 5e-2):
        for sign in (1.0, -1.0):
            guesses.append((orbit.impact_times[0] + sign * size * direction[0], orbit.v_post[0] + sign * size * direction[1]))
    return guesses


def flip_parameter(make_excitation, restitution, orbit, low, high, *, tolerance=1e-12):
    """The parameter value in [low, high] where ``orbit``'s branch flips (p(-1) = 0), by bisection.

    ``make_excitation(value)`` builds the excitation at a parameter value (Gamma, say); ``orbit``
    is the branch's orbit at ``low``.  At every trial value the orbit is re-solved by Newton from
    the nearest solved one, so the branch is followed, not guessed.

    Raises:
        OrbitSearchError: p(-1) has one sign at both ends, or the branch is lost on the way.
    """
    def solve(value, guess):
        return solve_orbit(make_excitation(value), restitution, guess.l, guess.k, guess.impact_times[0], guess.v_post[0])

    # Follow the branch from low to high in small steps, keeping the last solved orbit as the guess.
    steps = 64
    values = np.linspace(low, high, steps + 1)
    previous_value, previous = values[0], solve(values[0], orbit)
    if previous.flip <= 0:
        raise OrbitSearchError(f"the branch is already past its flip at {low!r} (p(-1) = {previous.flip!r})")
    for value in values[1:]:
        current = solve(value, previous)
        if current.flip <= 0:
            a, b, guess = previous_value, value, previous
            while b - a > tolerance * max(1.0, abs(b)):
                mid = 0.5 * (a + b)
                trial = solve(mid, guess)
                if trial.flip > 0:
                    a, guess = mid, trial
                else:
                    b = mid
            return 0.5 * (a + b)
        previous_value, previous = value, current
    raise OrbitSearchError(f"the branch does not flip in [{low!r}, {high!r}] (p(-1) = {previous.flip!r} at the end)")


#: Label codes an atlas's own catalogue may give its orbits: 1..7 and 11..127 (-1, 0, 8, 9, 10 keep MODEL.md 4's meaning).
CATALOGUE_CODES = tuple(range(1, 8)) + tuple(range(11, 128))


class SweepBranch(NamedTuple):
    """One orbit branch across the slices of a sweep: the same P_l^k, followed by continuation.

    ``orbits[i]`` is the branch's :class:`HarmonicOrbit` at slice i (None where it does not exist);
    ``copies[i]`` its phase copies (impact times modulo k T [s]) in a fixed order along the branch;
    ``codes`` one label code per copy (empty when the branch is stable nowhere), ``names`` theirs.
    """

    l: int
    k: int
    orbits: list
    copies: list
    codes: tuple
    names: tuple


def _between(a, b, s):
    """The excitation a fraction ``s`` of the way from ``a`` to ``b`` (same harmonics and phases).

    Two piecewise excitations must have the same durations (one scaled by ``replace(gamma=)``, say):
    their accelerations and start state are interpolated, which keeps the cycle closed.

    Across frequencies the peak accelerations A_j (n_j omega)^2 are interpolated, not the amplitudes:
    from (Gamma, f) to (Gamma, 2f) every step then keeps Gamma, where interpolated amplitudes would
    raise it by 40 % midway and could cross a bifurcation that neither end has.
    """
    if isinstance(a, PiecewiseExcitation) or isinstance(b, PiecewiseExcitation):
        if a == b:
            return a
        ta, tb = a.trajectory, getattr(b, "trajectory", None)
        if tb is None or not np.array_equal(ta.durations, tb.durations):
            raise BasinAtlasError(f"no continuation from {a!r} to {b!r}: piecewise excitations must share their "
                                  "durations (the pieces of one spec, scaled in Gamma)")
        return PiecewiseExcitation(ta.durations, ta.accelerations + s * (tb.accelerations - ta.accelerations),
                                   ta.start_position + s * (tb.start_position - ta.start_position),
                                   ta.start_velocity + s * (tb.start_velocity - ta.start_velocity), gravity=a.gravity)
    if a.frequency == b.frequency:
        return Harmonics(a.amplitudes + s * (b.amplitudes - a.amplitudes), a.frequency,
                         list(a.harmonics), list(a.phases), gravity=a.gravity)  # fmt: skip
    frequency = a.frequency + s * (b.frequency - a.frequency)
    squares = np.asarray(a.harmonics, dtype=np.float64) ** 2
    accelerations = (1.0 - s) * a.amplitudes * squares * a.frequency**2 + s * b.amplitudes * squares * b.frequency**2
    return Harmonics(accelerations / (squares * frequency**2), frequency, list(a.harmonics), list(a.phases),
                     gravity=a.gravity)


def continue_orbit(orbit, start, end, *, max_substeps=64):
    """Follow ``orbit`` from slice ``start`` to ``end`` (each ``(excitation, restitution)``) by Newton; or None."""
    (exc_a, e_a), (exc_b, e_b) = start, end
    substeps = 4
    while substeps <= max_substeps:
        current, ok, frequency = orbit, True, exc_a.frequency
        for j in range(1, substeps + 1):
            s = j / substeps
            step = _between(exc_a, exc_b, s)
            # Times and velocities of an orbit scale as 1/f at a fixed Gamma: the guess follows them.
            scale, frequency = frequency / step.frequency, step.frequency
            try:
                current = solve_orbit(step, e_a + s * (e_b - e_a), orbit.l, orbit.k,
                                      current.impact_times[0] * scale, current.v_post[0] * scale)  # fmt: skip
            except OrbitSearchError:
                ok = False
                break
        if ok:
            return current
        substeps *= 2
    return None


def _order_copies(copies, previous, cycle):
    """``copies`` reordered so copy p continues ``previous[p]`` (nearest first impact modulo the cycle)."""
    if previous is None or len(previous) != len(copies):
        return copies
    ordered = []
    remaining = list(copies)
    for old in previous:
        distances = [abs((c[0] - old[0] + cycle / 2) % cycle - cycle / 2) for c in remaining]
        ordered.append(remaining.pop(int(np.argmin(distances))))
    return ordered


def sweep_branches(slices, *, l_max=2, k_max=4):
    """The orbit branches of a sweep: orbits found in every slice and matched by continuation.

    Args:
        slices: ``(excitation, restitution)`` per slice, in an order where consecutive slices are
            neighbours (a path through the sweep grid), so continuation between them is short.

    Returns:
        list of :class:`SweepBranch`; a code names one branch (and one phase copy) in every slice.
        An orbit found in a slice that no branch continues into starts a new branch.
    """
    if isinstance(slices, (str, bytes)) or not hasattr(slices, "__len__") or len(slices) == 0:
        raise BasinAtlasError(f"slices={short_repr(slices)} must be a non-empty list of (excitation, restitution) pairs")
    for position, pair in enumerate(slices):
        if not isinstance(pair, tuple) or len(pair) != 2:
            raise BasinAtlasError(f"slices[{position}]={short_repr(pair)} is not an (excitation, restitution) pair")
        _check_excitation(pair[0], f"slices[{position}][0]")
        check_range(f"slices[{position}][1] (restitution)", pair[1], 0.0, 1.0)
    l_max = check_int("l_max", l_max, 1, 4)
    k_max = check_int("k_max", k_max, 1, 16)
    branches = []  # [l, k, orbits, copies]
    for i, (excitation, restitution) in enumerate(slices):
        period, g = excitation.period, excitation.gravity
        found = find_orbits(excitation, restitution, l_max=l_max, k_max=k_max)
        claimed = [False] * len(found)
        for branch in branches:
            previous = branch[2][i - 1] if i > 0 else None
            orbit = None
            if previous is not None:
                orbit = continue_orbit(previous, slices[i - 1], slices[i])
                if orbit is not None and _repeats_shorter(orbit, period, g):
                    orbit = None  # continued through its flip into the parent orbit run twice: the branch ends
            if orbit is not None:
                for j, other in enumerate(found):
                    if not claimed[j] and same_orbit(orbit, other, period, g):
                        claimed[j], orbit = True, other
                        break
                else:
                    if any(same_orbit(orbit, other[2][i], period, g) for other in branches
                           if len(other[2]) > i and other[2][i] is not None):  # fmt: skip
                        orbit = None  # two branches merged (a fold): the older one keeps it
            branch[2].append(orbit)
            cycle = branch[1] * period
            copies = phase_copies(orbit, period) if orbit is not None else None
            branch[3].append(_order_copies(copies, branch[3][i - 1] if i > 0 else None, cycle) if copies else None)
        for j, orbit in enumerate(found):
            if not claimed[j]:
                branches.append([orbit.l, orbit.k, [None] * i + [orbit], [None] * i + [phase_copies(orbit, period)]])
    result = []
    codes = iter(CATALOGUE_CODES)
    counts = {}
    for l, k, orbits, copies in branches:
        stable = any(o is not None and o.stable for o in orbits)
        n_copies = max(len(c) for c in copies if c is not None)
        names, branch_codes = (), ()
        if stable:
            counts[(l, k)] = counts.get((l, k), 0) + 1
            suffix = "" if counts[(l, k)] == 1 else f"#{counts[(l, k)]}"
            letters = "ABCDEFGHIJKLMNOP"
            names = tuple(f"P{l}{k}{letters[p] if n_copies > 1 else ''}{suffix}" for p in range(n_copies))
            try:
                branch_codes = tuple(next(codes) for _ in range(n_copies))
            except StopIteration:
                raise BasinAtlasError(
                    f"the sweep has more stable orbit copies than the {len(CATALOGUE_CODES)} label codes; "
                    "narrow the sweep or lower k_max"
                ) from None
        result.append(SweepBranch(l, k, orbits, copies, branch_codes, names))
    return result


def catalogue_rows(branches, index):
    """The kernel's catalogue table (:data:`kernels.sinusoid.CATALOGUE_COLUMNS`) at slice ``index``: stable orbits only."""
    rows = []
    for branch in branches:
        orbit = branch.orbits[index]
        if orbit is None or not orbit.stable or not branch.codes:
            continue
        copies = branch.copies[index]
        for p, copy in enumerate(copies):
            code = branch.codes[min(p, len(branch.codes) - 1)]
            for j in range(orbit.l):  # a copy's impact times are in the orbit's impact order
                rows.append((code, orbit.l, orbit.k, copy[j], orbit.v_pre[j]))
    return np.array(rows, dtype=float).reshape(-1, 5)
