"""Newton's method on the exact impact map, and continuation of P_l^k fixed points over one parameter.

The state is the one right after an impact, ``(t [s], v [m/s])`` (impact time, post-impact
velocity), and the map and its *exact* Jacobian are :func:`kernels.chaos.impact_step_kernel`
(implicit differentiation of the closed-form next impact).  A P_l^k fixed point solves
``F^l(t, v) = (t + k xi, v)``; Newton's step uses ``DF^l - I`` with the exact ``DF^l``, so it
converges quadratically.  ``det DF^l = e^(2l) < 1`` (the relative
velocities telescope), so a branch can only lose stability through a real eigenvalue crossing
+1 (fold) or -1 (period doubling): the test functions ``p(+1) = 1 - tr + det`` and
``p(-1) = 1 + tr + det`` change sign there, and :func:`continue_orbit` locates each sign change
by bisection on the parameter, re-solving the fixed point at every trial value.

Failures are never silent: :func:`solve_fixed_point` raises :class:`OrbitNotFound` (a
:class:`BasinAtlasError`) with the reason; a branch records why and where (located to
``locate_tolerance`` in the parameter) it ended.

Imports numpy, numba and math only, like every kernel.
"""

import math
from typing import NamedTuple

import numpy as np

from ._numba import jit
from .arguments import check_instance
from .budget import check_allocation
from .catalogue import CATALOGUE_ROWS, orbit_catalogue
from .chaos import impact_step_kernel
from .designs import StabilizingDesign
from .errors import BasinAtlasError
from .labels import ORBIT_FAMILIES, P21
from .params import ModelParameters, check_finite, check_int, check_range, real_array, short_repr
from .simulate import bounce

__all__ = [
    "BRANCH_PARAMETERS",
    "Branch",
    "BranchEvent",
    "FIXED_POINT_ORBITS",
    "FixedPoint",
    "OrbitNotFound",
    "continue_orbit",
    "eigenvalues_2x2",
    "orbit_fixed_point",
    "solve_fixed_point",
]

#: Parameters a branch can vary: ModelParameters field -> short symbol.
BRANCH_PARAMETERS = {
    "impact_acceleration": "a_p",
    "restitution": "e",
    "apex_height": "h1",
    "start_velocity_factor": "c",
}

# Newton status codes.
CONVERGED, NO_IMPACT, SINGULAR, NO_CONVERGENCE, DIVERGED, TOO_SHORT = 0, 1, 2, 3, 4, 5
STATUS_TEXT = {
    CONVERGED: "converged",
    NO_IMPACT: "the ball does not come back down onto the paddle",
    SINGULAR: "DF^l - I is singular (a fold: eigenvalue +1)",
    NO_CONVERGENCE: "Newton did not converge",
    DIVERGED: "Newton's step left the neighbourhood of the guess (more than a quarter period)",
    TOO_SHORT: "a flight of the cycle is shorter than 1e-9 s (chatter, not an orbit)",
}
#: Newton stops when |residual time| + |residual velocity| / g is below this [s].
NEWTON_TOLERANCE = 1e-12
#: Newton iterations before giving up.
NEWTON_ITERATIONS = 40


@jit
def cycle_map_kernel(paddle, gravity, restitution, t, v, impacts, out):
    """``impacts`` steps of the impact map from (t, v), with the product Jacobian.

    Writes ``out[:] = (t_l, v_l, J11, J12, J21, J22, shortest flight [s])``; returns False when
    a step has no next impact.
    """
    step = np.empty(6)
    j11, j12, j21, j22 = 1.0, 0.0, 0.0, 1.0
    shortest = math.inf
    for _ in range(impacts):
        if not impact_step_kernel(paddle, gravity, restitution, t, v, step):
            return False
        shortest = min(shortest, step[0] - t)
        a11, a12, a21, a22 = step[2], step[3], step[4], step[5]
        j11, j12, j21, j22 = a11 * j11 + a12 * j21, a11 * j12 + a12 * j22, a21 * j11 + a22 * j21, a21 * j12 + a22 * j22
        t, v = step[0], step[1]
    out[0], out[1], out[2], out[3], out[4], out[5], out[6] = t, v, j11, j12, j21, j22, shortest
    return True


@jit
def newton_kernel(paddle, gravity, restitution, period, impacts, k, t, v, iterations, tolerance, out):
    """Newton's method for ``F^impacts(t, v) = (t + k period, v)``; returns a status code.

    Writes ``out[:] = (t, v, J11, J12, J21, J22, iterations used, residual)`` at the last iterate
    (the Jacobian is DF^l there, not DF^l - I).
    """
    cyc = np.empty(7)
    limit = 0.25 * period
    t_start = t
    for n in range(iterations + 1):
        if not cycle_map_kernel(paddle, gravity, restitution, t, v, impacts, cyc):
            out[6] = n
            return NO_IMPACT
        r1 = cyc[0] - t - k * period
        r2 = cyc[1] - v
        residual = abs(r1) + abs(r2) / gravity
        out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7] = t, v, cyc[2], cyc[3], cyc[4], cyc[5], n, residual
        if residual < tolerance:
            if cyc[6] < 1e-9:
                return TOO_SHORT
            return CONVERGED
        if n == iterations:
            break
        a11, a12, a21, a22 = cyc[2] - 1.0, cyc[3], cyc[4], cyc[5] - 1.0
        det = a11 * a22 - a12 * a21
        if det == 0.0 or not math.isfinite(det):
            return SINGULAR
        dt = -(a22 * r1 - a12 * r2) / det
        dv = -(-a21 * r1 + a11 * r2) / det
        t += dt
        v += dv
        if abs(t - t_start) > limit or not math.isfinite(v):
            return DIVERGED
    return NO_CONVERGENCE


@jit
def eigenvalues_2x2(j11, j12, j21, j22):
    """Eigenvalues (complex pair, larger modulus first) of a real 2x2 matrix."""
    trace = j11 + j22
    det = j11 * j22 - j12 * j21
    disc = trace * trace - 4.0 * det
    if disc >= 0.0:
        root = math.sqrt(disc)
        big = (trace + root) / 2.0 if trace >= 0.0 else (trace - root) / 2.0
        small = det / big if big != 0.0 else (trace - big)
        return complex(big, 0.0), complex(small, 0.0)
    root = math.sqrt(-disc)
    return complex(trace / 2.0, root / 2.0), complex(trace / 2.0, -root / 2.0)


class OrbitNotFound(BasinAtlasError):
    """Newton's method found no fixed point (the message says why, from where, for which parameters)."""


class FixedPoint(NamedTuple):
    """A P_l^k fixed point of the exact impact map on a stabilizing design.

    ``time`` [s] is the first impact of the cycle (in the design's phase-0 frame, folded into one
    period from the trajectory start), ``velocity`` its post-impact and ``velocity_before`` its
    pre-impact ball velocity [m/s]; ``jacobian`` is DF^l there (units [[1, s^2/m], [m/s^2, 1]]),
    ``eigenvalues`` its eigenvalues (larger modulus first), ``modulus`` the larger |lambda|.
    ``fold`` = 1 - tr + det and ``flip`` = 1 + tr + det are the +1 and -1 test functions.
    """

    l: int
    k: int
    time: float
    velocity: float
    velocity_before: float
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    modulus: float
    fold: float
    flip: float
    iterations: int
    residual: float

    @property
    def stable(self):
        return self.modulus < 1.0


def _describe(design, l, k, out):
    t, v = float(out[0]), float(out[1])
    start, period = design.trajectory.start_time, design.period
    t = start + (t - start) % period
    _, u, _ = design.trajectory.state(t)
    v_before = (v - (1.0 + design.params.restitution) * u) / -design.params.restitution
    jac = np.array([[out[2], out[3]], [out[4], out[5]]])
    lam = np.array(eigenvalues_2x2(out[2], out[3], out[4], out[5]))
    trace, det = out[2] + out[5], out[2] * out[5] - out[3] * out[4]
    return FixedPoint(l, k, t, v, v_before, jac, lam, float(np.max(np.abs(lam))), 1.0 - trace + det, 1.0 + trace + det,
                      int(out[6]), float(out[7]))  # fmt: skip


def solve_fixed_point(design, l, k, time, velocity, *, before=False, iterations=NEWTON_ITERATIONS,
                      tolerance=NEWTON_TOLERANCE):  # fmt: skip
    """The P_l^k fixed point of ``design``'s exact impact map nearest the guess (time [s], velocity [m/s]).

    Args:
        design: a :class:`kernels.StabilizingDesign`.
        l, k: impacts per cycle and paddle periods per cycle (>= 1).
        time, velocity: the guess: an impact time and the ball's velocity right after it
            (``before=True``: right before it, as the orbit catalogue lists it).
        iterations: Newton steps at most; tolerance: the residual at which Newton stops [s and m/s].

    Returns:
        :class:`FixedPoint`.

    Raises:
        OrbitNotFound: Newton failed (no impact, singular, diverged, not converged, chatter).
    """
    check_instance("design", design, StabilizingDesign, "a kernels.StabilizingDesign")
    l = check_int("l", l, 1, 64)
    k = check_int("k", k, 1, 64)
    iterations = check_int("iterations", iterations, 1, 10_000)
    tolerance = check_range("tolerance", tolerance, 0.0)
    before = check_instance("before", before, (bool, np.bool_), "true or false")
    params = design.params
    time = check_finite("time", time)
    velocity = check_finite("velocity", velocity)
    if before:
        _, u, _ = design.trajectory.state(time)
        velocity = bounce(params.restitution, velocity, u)
    out = np.empty(8)
    status = newton_kernel(design.trajectory.kernel_args(), params.gravity, params.restitution, design.period, l, k,
                           time, velocity, iterations, tolerance, out)  # fmt: skip
    if status != CONVERGED:
        raise OrbitNotFound(
            f"no P{l}{k} fixed point from the guess (time={time!r} s, velocity={velocity!r} m/s after the impact) "
            f"for {params!r}: "
            f"{STATUS_TEXT[status]} (after {int(out[6])} iterations, residual {out[7]!r})"
        )
    return _describe(design, l, k, out)


class BranchEvent(NamedTuple):
    """A bifurcation on a branch: ``kind`` "fold" (eigenvalue +1) or "period_doubling" (-1), at ``value``.

    ``value`` is located to ``bracket`` (the final bisection interval's width) in the parameter;
    ``eigenvalue`` is the real eigenvalue nearest +-1 there.
    """

    kind: str
    value: float
    bracket: float
    eigenvalue: float
    stable_side: str  # "below" or "above": on which side of ``value`` the branch is stable


class Branch(NamedTuple):
    """A continued P_l^k branch over ``parameter`` (a :data:`BRANCH_PARAMETERS` name).

    Arrays have one entry per solved step: ``values`` (the parameter), ``times`` [s],
    ``velocities`` (post-impact) and ``velocities_before`` [m/s], ``eigenvalues`` (n, 2) complex,
    ``modulus`` (largest |lambda|), ``fold`` and ``flip`` (the test functions), ``iterations``.
    ``events`` are the located bifurcations; ``end_reason`` is "" when every requested value was
    solved, else why the branch stopped (Newton's failure or the design not closing), and
    ``end_value`` the last parameter at which it exists, located to ``locate_tolerance``
    (NaN when it did not stop).
    """

    name: str
    l: int
    k: int
    parameter: str
    values: np.ndarray
    times: np.ndarray
    velocities: np.ndarray
    velocities_before: np.ndarray
    eigenvalues: np.ndarray
    modulus: np.ndarray
    fold: np.ndarray
    flip: np.ndarray
    iterations: np.ndarray
    events: list
    end_reason: str
    end_value: float

    @property
    def stable(self):
        return self.modulus < 1.0

    def stable_interval(self):
        """(lowest, highest) solved parameter value at which the branch is stable (NaN, NaN if never)."""
        stable = self.values[self.stable]
        return (float(stable.min()), float(stable.max())) if stable.size else (math.nan, math.nan)


def _design(params, parameter, value):
    return StabilizingDesign(params.replace(**{parameter: float(value)}))


def _try_solve(params, parameter, value, l, k, guess):
    """FixedPoint at ``value`` from ``guess`` (t, v+), or the reason it failed (a string)."""
    try:
        design = _design(params, parameter, value)
    except BasinAtlasError as error:
        return None, f"design: {error}"
    out = np.empty(8)
    status = newton_kernel(design.trajectory.kernel_args(), design.params.gravity, design.params.restitution,
                           design.period, l, k, guess[0], guess[1], NEWTON_ITERATIONS, NEWTON_TOLERANCE, out)  # fmt: skip
    if status != CONVERGED:
        return None, f"newton: {STATUS_TEXT[status]}"
    point = _describe(design, l, k, out)
    return point, ""


def continue_orbit(start, parameter, values, params=None, *, name=None, locate_tolerance=1e-9, max_jump=None):
    """Continue the fixed point ``start`` over ``values`` of ``parameter`` by natural-parameter continuation.

    Args:
        start: a :class:`FixedPoint` at ``params`` (or at ``values[0]``), the first guess.
        parameter: one of :data:`BRANCH_PARAMETERS` (a ModelParameters field).
        values: monotone parameter values; the branch is solved at each in order, each guess
            extrapolated linearly from the two previous solutions.
        params: the other parameters (default: the reference).
        name: the branch's name (default ``"P<l><k>"`` from ``start``).
        locate_tolerance: bisection width at which events and the branch end are located, in
            the parameter's unit.
        max_jump: largest change of the impact time [s] between neighbouring steps before the
            step is refused as a jump to another branch (default a tenth of the period).

    Returns:
        :class:`Branch`.  A failure at the first value raises :class:`OrbitNotFound`; a later one
        ends the branch, with ``end_reason`` and ``end_value`` set.
    """
    if not isinstance(parameter, str) or parameter not in BRANCH_PARAMETERS:
        raise BasinAtlasError(f"parameter={short_repr(parameter)} cannot be continued; choose one of "
                              f"{sorted(BRANCH_PARAMETERS)}")
    params = params if params is not None else ModelParameters()
    check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
    check_instance("start", start, FixedPoint, "a kernels.FixedPoint")
    values = real_array("values", values)
    if values.ndim != 1 or values.size < 2 or not np.all(np.isfinite(values)):
        raise BasinAtlasError(f"values={short_repr(values)} must be a 1-D array of at least two finite parameter values")
    check_allocation("values", values.shape, items=values.size, item_bytes=4096,
                     hint="continue over fewer values")
    steps = np.diff(values)
    if not (np.all(steps > 0) or np.all(steps < 0)):
        raise BasinAtlasError("values must be strictly monotone (increasing or decreasing)")
    locate_tolerance = check_range("locate_tolerance", locate_tolerance, 0.0)
    l, k = start.l, start.k
    name = name or f"P{l}{k}"
    points = []
    guess = (start.time, start.velocity)
    end_reason, end_value = "", math.nan
    for index, value in enumerate(values):
        if len(points) >= 2:
            # Secant predictor in (parameter, time, velocity).
            ratio = (value - values[index - 1]) / (values[index - 1] - values[index - 2])
            guess = (points[-1].time + ratio * (points[-1].time - points[-2].time),
                     points[-1].velocity + ratio * (points[-1].velocity - points[-2].velocity))  # fmt: skip
        elif points:
            guess = (points[-1].time, points[-1].velocity)
        point, reason = _try_solve(params, parameter, value, l, k, guess)
        if point is not None and points:
            jump_limit = max_jump if max_jump is not None else 0.1 * _design(params, parameter, value).period
            if abs(_unwrap(point.time, points[-1].time, _design(params, parameter, value).period)) > jump_limit:
                point, reason = None, "jump: the solution jumped to another branch"
        if point is None:
            if not points:
                raise OrbitNotFound(f"{name}: no fixed point at {parameter}={value!r} from the start guess "
                                    f"(t={guess[0]!r} s, v+={guess[1]!r} m/s): {reason}")  # fmt: skip
            end_value, last = _locate_end(params, parameter, l, k, values[index - 1], value, points[-1],
                                          locate_tolerance)  # fmt: skip
            end_reason = _border_collision(_design(params, parameter, end_value), last) + reason
            break
        if points:
            point = point._replace(time=points[-1].time + _unwrap(point.time, points[-1].time,
                                                                  _design(params, parameter, value).period))
        points.append(point)
    solved = values[: len(points)]
    events = _locate_events(params, parameter, l, k, solved, points, locate_tolerance)
    return Branch(
        name, l, k, parameter, solved,
        np.array([p.time for p in points]), np.array([p.velocity for p in points]),
        np.array([p.velocity_before for p in points]), np.array([p.eigenvalues for p in points]),
        np.array([p.modulus for p in points]), np.array([p.fold for p in points]),
        np.array([p.flip for p in points]), np.array([p.iterations for p in points]),
        events, end_reason, end_value,
    )  # fmt: skip


def _unwrap(t, reference, period):
    """t - reference, folded into [-period/2, period/2)."""
    return (t - reference + period / 2) % period - period / 2


def _bisect(test, low, high, tolerance):
    """Shrink [low, high] (test(low) True, test(high) False) to width <= tolerance; return (low, high)."""
    for _ in range(200):
        if abs(high - low) <= tolerance:
            break
        middle = 0.5 * (low + high)
        if test(middle):
            low = middle
        else:
            high = middle
    return low, high


def _locate_end(params, parameter, l, k, good, bad, last, tolerance):
    """Last parameter value (to ``tolerance``) at which the fixed point still exists between good and bad."""
    state = {"guess": (last.time, last.velocity)}

    def exists(value):
        point, _ = _try_solve(params, parameter, value, l, k, state["guess"])
        if point is not None:
            state["guess"] = (point.time, point.velocity)
        return point is not None

    low, _ = _bisect(exists, good, bad, tolerance)
    point, _ = _try_solve(params, parameter, low, l, k, state["guess"])
    return float(low), point if point is not None else last


#: An impact closer than this [s] to a piece boundary at a branch end is a border collision.
BORDER_TOLERANCE = 1e-6


def _border_collision(design, point):
    """"border collision (...): " when an impact of ``point``'s cycle sits on a piece boundary of ``design``, else ""."""
    table = design.trajectory.kernel_args()[0]
    starts = np.concatenate([table[:, 0], [table[0, 0] + design.period]])
    g, e = design.params.gravity, design.params.restitution
    paddle = design.trajectory.kernel_args()
    t, v = point.time, point.velocity
    step = np.empty(6)
    for j in range(point.l):
        folded = design.trajectory.start_time + (t - design.trajectory.start_time) % design.period
        distance = np.min(np.abs(starts - folded))
        if distance < BORDER_TOLERANCE:
            return (f"border collision (impact {j} of the cycle at t={folded:.9g} s reaches the boundary of a "
                    "trajectory piece); ")  # fmt: skip
        if j + 1 < point.l and impact_step_kernel(paddle, g, e, t, v, step):
            t, v = step[0], step[1]
    return ""


def _locate_events(params, parameter, l, k, values, points, tolerance):
    events = []
    for field, kind, target in (("fold", "fold", 1.0), ("flip", "period_doubling", -1.0)):
        series = np.array([getattr(p, field) for p in points])
        for i in np.flatnonzero(np.sign(series[:-1]) * np.sign(series[1:]) < 0):
            a, b = values[i], values[i + 1]
            sign_a = np.sign(series[i])
            state = {"point": points[i]}

            def same_side(value, field=field, sign_a=sign_a, state=state):
                point, _ = _try_solve(params, parameter, value, l, k, (state["point"].time, state["point"].velocity))
                if point is None:
                    return False
                state["point"] = point
                return np.sign(getattr(point, field)) == sign_a

            low, high = _bisect(same_side, a, b, tolerance)
            lam = state["point"].eigenvalues
            nearest = float(lam[np.argmin(np.abs(lam - target))].real)
            stable_a = points[i].modulus < 1.0
            ascending = b > a
            stable_side = ("below" if ascending else "above") if stable_a else ("above" if ascending else "below")
            events.append(BranchEvent(kind, float(0.5 * (low + high)), float(abs(high - low)), nearest, stable_side))
    return sorted(events, key=lambda event: event.value)


#: The distinct fixed points of the catalogue, one per orbit family (P12A/B and P13A/B/C share
#: theirs): family name -> (l, k), from the catalogue's table.
FIXED_POINT_ORBITS = {family: next((l, k) for code, l, k, _ in CATALOGUE_ROWS if code in codes)
                      for family, codes in ORBIT_FAMILIES.items()}


def orbit_fixed_point(params=None, orbit="P11"):
    """The fixed point of ``orbit`` (a :data:`FIXED_POINT_ORBITS` name) on the stabilizing design of ``params``.

    P1k starts from its closed form (impact where the paddle moves at k v1 on the impact piece, the
    ball arriving at -k g T); P21 from the orbit catalogue's (dropped-ball) guess.

    Raises:
        OrbitNotFound: Newton failed, or the catalogue has no P21 for these parameters.
    """
    params = params if params is not None else ModelParameters()
    check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
    if not isinstance(orbit, str) or orbit not in FIXED_POINT_ORBITS:
        raise BasinAtlasError(f"orbit={orbit!r} is not a fixed point of the catalogue; choose one of "
                              f"{list(FIXED_POINT_ORBITS)}")  # fmt: skip
    l, k = FIXED_POINT_ORBITS[orbit]
    design = StabilizingDesign(params)
    if l == 1:
        half = design.period / 2
        guess = ((k - 1) * design.nominal_impact_velocity / params.impact_acceleration, -k * params.gravity * half)
    else:
        entry = next(o for o in orbit_catalogue(params) if o.code == P21)
        if not np.isfinite(entry.impact_times[0]):
            raise OrbitNotFound(f"the orbit catalogue found no P21 orbit for {params!r}")
        guess = (entry.impact_times[0], entry.impact_velocities[0])
    return solve_fixed_point(design, l, k, *guess, before=True)
