"""Certified trapping regions of the stable orbits (MODEL.md section 9): proofs by interval arithmetic.

For a stable fixed point z* = (s*, w*) of the exact impact map (s: impact time in the phase-0
frame of the stabilizing trajectory, w: post-impact ball velocity; for P_l^k the l-impact return
map), a *certificate* is an ellipse

    E = {z : |C (z - z*)|_2 <= r}

with a proof, in interval arithmetic with outward rounding (:mod:`kernels.interval`), that

1. for every state in E the next l impacts follow the fixed point's itinerary: the ball leaves the
   paddle (relative velocity > 0), stays strictly above every paddle piece it flies over, and lands
   transversally (a positive discriminant, so no tangency or chatter) on the intended piece with the
   intended root, strictly inside the piece; every flight lasts longer than ``rest_interval`` and
   stays below ``height_limit``, so the rules of MODEL.md section 3 never fire inside E;
2. the l-impact map F is, on E, the closed-form map of that itinerary, and its interval Jacobian
   over a cover of E by boxes has induced norm ``|C DF C^-1|_2 <= rho < 1``;
3. ``rho r + delta <= r``, where delta bounds ``|C (F(z*) - z*)|`` (z* is a float, not the exact
   fixed point).

Then F is a contraction of the convex set E into itself (mean value inequality), so it has one
fixed point in E and every orbit from E converges to it.  The region also lies inside one
stabilizing period counted from the join, so the phase index m of MODEL.md section 4 grows by
exactly k per cycle inside E: a label decided at the first impact in E is the label of the limit.

The map between impacts, with G(t) the ball-minus-paddle gap on the landing piece j:
``dt/ds = (u0 - v-)/q``, ``dt/dw = (t - s)/q`` (implicit function theorem; u0 the paddle velocity
at departure, v- the ball's velocity at landing, q = -G'(t) > 0), ``dv-/ds = g (1 - dt/ds)``,
``dv-/dw = 1 - g dt/dw``, and ``w' = -e v- + (1 + e) u(t)`` with ``du/dt = a_j``.

Pure Python, imports math and numpy only (numpy for the float linear algebra that *chooses* the
shape C; the proof itself is interval arithmetic).
"""

import functools
import math
from typing import NamedTuple

import numpy as np

from . import interval as iv
from .catalogue import orbit_catalogue
from .designs import StabilizingDesign
from .errors import BasinAtlasError
from .params import ModelParameters, SimulationSettings
from .simulate import bounce, locate_piece, next_impact, next_piece, paddle_state

#: Certificate status codes (stored in the atlas's ``orbit_certificate_status``).
NOT_CERTIFIED, PROVEN, FAILED = 0, 1, 2
STATUS_NAMES = {NOT_CERTIFIED: "not_certified", PROVEN: "proven", FAILED: "failed"}
#: Squares per axis of the cover of the disk |y| <= r (y = C (z - z*)), and subdivision depth of a failing square.
COVER_SQUARES = 4
COVER_DEPTH = 3
#: The kernel accepts |C dz|^2 <= (1 - KERNEL_SHRINK) r^2: a margin for its own float rounding.
KERNEL_SHRINK = 1e-6
#: Radius search (scaled units): start, growth factor, largest radius; shrink factor and steps; bisection steps.
_R_START, _R_GROWTH, _R_MAX = 1e-2, 2.0, 1.0
_R_SHRINK, _R_SHRINK_STEPS, _R_BISECT = 10.0, 3, 2


class Certificate(NamedTuple):
    """A trapping region of one fixed point of an orbit's l-impact return map.

    Attributes:
        orbit: ``"P11"``, ``"P12"`` (P12A/B share it), ``"P13"`` or ``"P21"``.
        l, k: impacts and paddle periods per cycle.  impact: which impact of the cycle (0..l-1).
        center_time: s* [s], impact time in the phase-0 frame of the stabilizing trajectory.
        center_velocity: w* [m/s], post-impact ball velocity.
        shape: C, 2x2 row-major tuple of floats [[1/s, s/m], ...]: the region is |C (z - z*)| <= radius.
        radius: r (dimensionless); 0 when nothing was proven.
        rho: proven bound of the induced C-norm of the Jacobian over the region.
        defect: proven bound of |C (F(z*) - z*)|.
        status: PROVEN or FAILED.
    """

    orbit: str
    l: int
    k: int
    impact: int
    center_time: float
    center_velocity: float
    shape: tuple
    radius: float
    rho: float
    defect: float
    status: int


class _Fail(Exception):
    """A box on which a step of the proof does not hold."""


def _require(condition):
    if not condition:
        raise _Fail


class _Model:
    """The stabilizing paddle (phase-0 frame) as the proof sees it: exact floats of the kernel's table."""

    def __init__(self, params: ModelParameters, settings: SimulationSettings):
        design = StabilizingDesign(params)
        self.design = design
        self.trajectory = design.trajectory
        self.paddle = design.trajectory.kernel_args()
        self.table = [tuple(float(value) for value in row) for row in self.paddle[0]]
        self.paddle_period = float(self.paddle[2])
        self.period = design.period
        self.bottom = design.bottom_time
        self.g = params.gravity
        self.e = params.restitution
        self.one_plus_e = iv.add(iv.point(1.0), iv.point(params.restitution))
        self.rest_interval = settings.rest_interval
        self.height_limit = settings.height_limit


def _itinerary(model, s, w, impacts):
    """The flights of ``impacts`` impacts from the float state (s, w): [(departure, landing, periods, between)]."""
    flights = []
    g = model.g
    for _ in range(impacts):
        i, offset = locate_piece(model.paddle, s)
        _require(offset == 0.0)
        x, _ = paddle_state(model.paddle, i, 0.0, s)
        t_hit, j, offset, found = next_impact(model.paddle, g, s, x, w, True, i, 0.0)
        _require(found)
        n = round(offset / model.paddle_period)
        between = []
        if not (j == i and n == 0):
            index, off = next_piece(model.paddle, i, 0.0)
            while not (index == j and round(off / model.paddle_period) == n):
                between.append((index, round(off / model.paddle_period)))
                index, off = next_piece(model.paddle, index, off)
                _require(len(between) < 1000)
        flights.append((i, j, n, tuple(between)))
        _, paddle_v = paddle_state(model.paddle, j, offset, t_hit)
        w = bounce(model.e, w - g * (t_hit - s), paddle_v)
        s = t_hit - offset
    return tuple(flights)


def _flight(model, box, flight):
    """One impact-to-impact flight over an interval box: ``((S', W'), J, flight_time)``; raises _Fail."""
    S, W = box
    i, j, n, between = flight
    g, table = model.g, model.table
    T, d, X, V, a = table[i]
    tau0 = iv.sub(S, iv.point(T))
    remaining = iv.sub(iv.point(d), tau0)
    _require(tau0[0] > 0.0 and remaining[0] > 0.0)  # departs strictly inside piece i
    # The region must sit inside one stabilizing period counted from the join (phase index, section 4).
    _require(S[0] > model.bottom - model.period and S[1] < model.bottom)
    x_dep = iv.add(iv.point(X), iv.add(iv.scale(V, tau0), iv.scale(0.5 * a, iv.sqr(tau0))))
    u0 = iv.add(iv.point(V), iv.scale(a, tau0))
    leaving = iv.sub(W, u0)
    _require(leaving[0] > 0.0)
    curvature = iv.add(iv.point(g), iv.point(a))
    if W[1] > 0.0:
        apex = iv.add(x_dep, iv.div(iv.sqr((max(W[0], 0.0), W[1])), iv.point(2.0 * g)))
        _require(apex[1] < model.height_limit)
    if between == () and j == i and n == 0:
        # Lands on the departure piece: the factored root tau = 2 dv / (g + a).
        _require(curvature[0] > 0.0)
        tau = iv.div(iv.scale(2.0, leaving), curvature)
        _require(tau[1] < remaining[0])
        land_tau = iv.add(tau0, tau)
        flight_time = tau
        closing = leaving
    else:
        if curvature[1] > 0.0:  # the ball must not come back down on the departure piece
            _require(iv.sub(leaving, iv.mul(curvature, iv.scale(0.5, remaining)))[0] > 0.0)
        for index, periods in (*between, (j, n)):
            Tp, dp, Xp, Vp, ap = table[index]
            start = iv.add(iv.point(Tp), iv.scale(float(periods), iv.point(model.paddle_period))) if periods else iv.point(Tp)
            flown = iv.sub(start, S)
            ball_x = iv.add(x_dep, iv.sub(iv.mul(W, flown), iv.scale(0.5 * g, iv.sqr(flown))))
            ball_v = iv.sub(W, iv.scale(g, flown))
            gap = iv.sub(ball_x, iv.point(Xp))
            rel = iv.sub(ball_v, iv.point(Vp))
            c = iv.add(iv.point(g), iv.point(ap))
            _require(gap[0] > 0.0)
            if index == j and periods == n:
                break
            # Above the paddle on all of [0, dp]: the gap gap + rel tau - c tau^2 / 2 stays positive.
            end = iv.add(gap, iv.sub(iv.scale(dp, rel), iv.scale(0.5 * dp * dp, c)))
            _require(end[0] > 0.0)
            _require(c[0] > 0.0 or c[1] < 0.0)
            if c[1] < 0.0:
                vertex = iv.div(rel, c)
                if vertex[1] > 0.0 and vertex[0] < dp:
                    _require(iv.add(gap, iv.div(iv.sqr(rel), iv.scale(2.0, c)))[0] > 0.0)
        # Landing piece: the smallest positive root 2 gap / (sqrt(rel^2 + 2 c gap) - rel), transversal.
        _require(c[0] > 0.0 or c[1] < 0.0)
        if c[1] < 0.0:
            _require(rel[1] < 0.0)
        disc = iv.add(iv.sqr(rel), iv.mul(iv.scale(2.0, c), gap))
        _require(disc[0] > 0.0)
        closing = iv.sqrt(disc)
        denominator = iv.sub(closing, rel)
        _require(denominator[0] > 0.0)
        tau = iv.div(iv.scale(2.0, gap), denominator)
        _require(tau[0] > 0.0 and tau[1] < dp)
        land_tau = tau
        flight_time = iv.add(flown, tau)
        T, X, V, a = Tp, Xp, Vp, ap
    _require(flight_time[0] > model.rest_interval)
    s_new = iv.add(iv.point(T), land_tau)
    u = iv.add(iv.point(V), iv.scale(a, land_tau))
    v_minus = iv.sub(u, closing)
    w_new = iv.add(iv.scale(-model.e, v_minus), iv.mul(model.one_plus_e, u))
    ts = iv.div(iv.sub(u0, v_minus), closing)
    tw = iv.div(flight_time, closing)
    vs = iv.scale(g, iv.sub(iv.point(1.0), ts))
    vw = iv.sub(iv.point(1.0), iv.scale(g, tw))
    ws = iv.add(iv.scale(-model.e, vs), iv.mul(model.one_plus_e, iv.scale(a, ts)))
    ww = iv.add(iv.scale(-model.e, vw), iv.mul(model.one_plus_e, iv.scale(a, tw)))
    return (s_new, w_new), ((ts, tw), (ws, ww)), flight_time


def _return_map(model, box, flights):
    """The l-impact map over a box: ``(image box, interval Jacobian)``; raises _Fail."""
    jac = iv.points(((1.0, 0.0), (0.0, 1.0)))
    for flight in flights:
        box, step, _ = _flight(model, box, flight)
        jac = iv.matmul(step, jac)
    return box, jac


def _inverse(shape):
    """Interval enclosure of the inverse of a float 2x2 matrix."""
    (a, b), (c, d) = shape
    det = iv.sub(iv.mul(iv.point(a), iv.point(d)), iv.mul(iv.point(b), iv.point(c)))
    _require(det[0] > 0.0 or det[1] < 0.0)
    return ((iv.div(iv.point(d), det), iv.div(iv.point(-b), det)),
            (iv.div(iv.point(-c), det), iv.div(iv.point(a), det)))


def _prove(model, flights, center, shape, radius):
    """Prove the region; return ``(rho, defect)`` or raise _Fail (see the module docstring)."""
    s0, w0 = center
    inverse = _inverse(shape)
    cmat = iv.points(shape)
    # The defect: where F sends the (float) center.
    image, _ = _return_map(model, (iv.point(s0), iv.point(w0)), flights)
    y = iv.matvec(cmat, (iv.sub(image[0], iv.point(s0)), iv.sub(image[1], iv.point(w0))))
    defect = iv.up(math.sqrt(iv.add(iv.sqr(y[0]), iv.sqr(y[1]))[1]))
    rho = 0.0
    side = 2.0 * radius / COVER_SQUARES
    stack = [((-radius + a * side, -radius + (a + 1) * side), (-radius + b * side, -radius + (b + 1) * side), 0)
             for a in range(COVER_SQUARES) for b in range(COVER_SQUARES)]
    while stack:
        y0, y1, depth = stack.pop()
        nearest = math.hypot(min(abs(y0[0]), abs(y0[1])) if y0[0] * y0[1] > 0 else 0.0,
                             min(abs(y1[0]), abs(y1[1])) if y1[0] * y1[1] > 0 else 0.0)
        if nearest > radius:
            continue  # the square misses the disk
        dz = iv.matvec(inverse, (y0, y1))
        box = (iv.add(iv.point(s0), dz[0]), iv.add(iv.point(w0), dz[1]))
        try:
            _, jac = _return_map(model, box, flights)
            norm = iv.spectral_norm_bound(iv.matmul(iv.matmul(cmat, jac), inverse))
            _require(norm < 1.0)
        except (_Fail, ZeroDivisionError, ValueError):
            _require(depth < COVER_DEPTH)
            m0, m1 = iv.midpoint(y0), iv.midpoint(y1)
            for a in ((y0[0], m0), (m0, y0[1])):
                for b in ((y1[0], m1), (m1, y1[1])):
                    stack.append((a, b, depth + 1))
            continue
        rho = max(rho, norm)
    _require(iv.up(iv.up(rho * radius) + defect) <= radius)
    return rho, defect


def _shape(model, flights, center):
    """C: the real eigenbasis of the Jacobian at the center (in units of xi and g xi), inverted."""
    _, jac = _return_map(model, (iv.point(center[0]), iv.point(center[1])), flights)
    jac = np.array([[iv.midpoint(jac[r][c]) for c in range(2)] for r in range(2)])
    scale = np.diag([1.0 / model.period, 1.0 / (model.g * model.period)])
    scaled = scale @ jac @ np.linalg.inv(scale)
    values, vectors = np.linalg.eig(scaled)
    if np.iscomplexobj(values) and abs(values[0].imag) > 0.0:
        # Complex pair: in the basis (Re v, Im v) the Jacobian is |lambda| times a rotation.
        basis = np.column_stack([vectors[:, 0].real, vectors[:, 0].imag])
    else:
        # Real pair: a real Schur basis [[l1, t], [0, l2]], the second axis stretched by kappa so that
        # the coupling t / kappa is half the gap 1 - max|lambda| (eigenvectors may be nearly parallel).
        values = np.real(values)
        first = np.real(vectors[:, int(np.argmax(np.abs(values)))])
        first = first / np.linalg.norm(first)
        q = np.column_stack([first, [-first[1], first[0]]])
        coupling = abs((q.T @ scaled @ q)[0, 1])
        gap = 1.0 - float(np.max(np.abs(values)))
        kappa = max(1.0, coupling / (0.5 * gap)) if gap > 0 else 1.0
        basis = q @ np.diag([1.0, 1.0 / kappa])
    shape = np.linalg.inv(basis) @ scale
    return tuple(tuple(float(value) for value in row) for row in shape)


def _certify_point(model, name, l, k, impact, s, w):
    try:
        flights = _itinerary(model, s, w, l)
        shape = _shape(model, flights, (s, w))
    except (_Fail, ZeroDivisionError, ValueError):
        return Certificate(name, l, k, impact, s, w, ((0.0, 0.0), (0.0, 0.0)), 0.0, math.nan, math.nan, FAILED)

    def attempt(radius):
        try:
            return _prove(model, flights, (s, w), shape, radius)
        except (_Fail, ZeroDivisionError, ValueError):
            return None

    # Grow by _R_GROWTH from _R_START while the proof holds (or shrink while it fails), then bisect.
    best, proof, failed = 0.0, None, None
    radius = _R_START
    result = attempt(radius)
    if result is not None:
        best, proof = radius, result
        while radius * _R_GROWTH <= _R_MAX:
            result = attempt(radius * _R_GROWTH)
            if result is None:
                failed = radius * _R_GROWTH
                break
            radius *= _R_GROWTH
            best, proof = radius, result
    else:
        failed = radius
        for _ in range(_R_SHRINK_STEPS):
            radius /= _R_SHRINK
            result = attempt(radius)
            if result is not None:
                best, proof = radius, result
                break
            failed = radius
    if proof is not None and failed is not None:
        low, high = best, failed
        for _ in range(_R_BISECT):
            middle = 0.5 * (low + high)
            result = attempt(middle)
            if result is None:
                high = middle
            else:
                low, best, proof = middle, middle, result
    if proof is None:
        return Certificate(name, l, k, impact, s, w, shape, 0.0, math.nan, math.nan, FAILED)
    return Certificate(name, l, k, impact, s, w, shape, best, proof[0], proof[1], PROVEN)


def _fixed_points(catalogue, model):
    """(name, l, k, impact, s*, w*) of every stable fixed point of the catalogue, one per shared fixed point."""
    points, seen = [], set()
    for info in catalogue:
        family = info.name[:3]  # P12A/P12B and P13A/B/C share their fixed point
        if not info.stable or family in seen:
            continue
        seen.add(family)
        for impact in range(info.l):
            s = float(info.impact_times[impact])
            x, paddle_v, _ = model.trajectory.state(s)
            w = bounce(model.e, float(info.impact_velocities[impact]), paddle_v)
            points.append((family, info.l, info.k, impact, s, w))
    return points


@functools.lru_cache(maxsize=64)
def orbit_certificates(params=None, settings=None):
    """Certificates of the stable orbits of :func:`kernels.orbit_catalogue` at ``params`` (MODEL.md 9).

    Returns:
        tuple of :class:`Certificate`, one per fixed point (P21 has two); status PROVEN or FAILED.

    >>> [c.orbit for c in orbit_certificates() if c.status == PROVEN]
    ['P11', 'P12', 'P13', 'P21', 'P21']
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    model = _Model(params, settings)
    catalogue = orbit_catalogue(params, settings)
    return tuple(_certify_point(model, *point) for point in _fixed_points(catalogue, model))


def check_certificate(certificate, params=None, settings=None):
    """Re-check a certificate's proof from its stored fields (center, shape, radius); True if it holds.

    The whole proof is recomputed for the exact impact map at ``params``/``settings`` (with the
    itinerary of the stored center): True only if it proves the stored radius.  A region it cannot
    prove, e.g. one 10x larger than the prover found, is rejected.
    """
    if not isinstance(certificate, Certificate):
        raise BasinAtlasError(f"certificate={certificate!r} must be a kernels.Certificate")
    if certificate.status != PROVEN or not certificate.radius > 0.0:
        return False
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    model = _Model(params, settings)
    center = (float(certificate.center_time), float(certificate.center_velocity))
    shape = tuple(tuple(float(value) for value in row) for row in certificate.shape)
    try:
        flights = _itinerary(model, *center, int(certificate.l))
        rho, _ = _prove(model, flights, center, shape, float(certificate.radius))
    except (_Fail, ZeroDivisionError, ValueError):
        return False
    return rho < 1.0


def kernel_regions(certificates, design):
    """The proven regions as a float64 array for the kernel, one row per region.

    Row: ``[theta*, w*, C00, C01, C10, C11, r^2 (1 - KERNEL_SHRINK), l, k]`` with theta* the
    center's impact time since the start of its stabilizing period counted from the join
    (s* - bottom + xi); the kernel labels P_l^k with the phase index of the deciding impact.
    """
    rows = []
    for cert in certificates:
        if cert.status != PROVEN:
            continue
        (c00, c01), (c10, c11) = cert.shape
        theta = cert.center_time - design.bottom_time + design.period
        rows.append([theta, cert.center_velocity, c00, c01, c10, c11,
                     cert.radius * cert.radius * (1.0 - KERNEL_SHRINK), float(cert.l), float(cert.k)])
    return np.array(rows, dtype=np.float64).reshape(len(rows), 9)
