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

Pure Python with numpy (no numba): the proof evaluates the whole cover of boxes as arrays of
intervals; numpy's float linear algebra only *chooses* the shape C.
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
COVER_SQUARES = 8
COVER_DEPTH = 4
COVER_MAX_BOXES = 8192  # a proof that needs more boxes at one level fails
#: The kernel accepts |C dz|^2 <= (1 - KERNEL_SHRINK) r^2: a margin for its own float rounding.
KERNEL_SHRINK = 1e-6
#: Radius search (scaled units): sampled radii of the guess, the fraction of the way from the center's
#: Jacobian norm to 1 that the guess aims below; the shrink factor and number of proofs tried from the
#: guess down, growth steps (by 1 / shrink) when the guess holds, and bisection steps at the end.
_R_SAMPLES = tuple(float(r) for r in np.geomspace(1e-5, 1.0, 21))
_R_TARGET = 0.6
_R_SHRINK, _R_SHRINK_STEPS, _R_GROW_STEPS, _R_BISECT = 0.6, 5, 3, 2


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
    """One impact-to-impact flight over a batch of boxes: ``((S', W'), J, ok)``.

    ``ok`` (bool array) marks the boxes on which every condition of the proof holds; entries of the
    other boxes are meaningless.  Raises _Fail where the itinerary itself breaks a condition.
    """
    S, W = box
    i, j, n, between = flight
    g, table = model.g, model.table
    T, d, X, V, a = table[i]
    tau0 = iv.sub(S, iv.point(T))
    remaining = iv.sub(iv.point(d), tau0)
    ok = (tau0[0] > 0.0) & (remaining[0] > 0.0)  # departs strictly inside piece i
    # The region must sit inside one stabilizing period counted from the join (phase index, section 4).
    ok &= (S[0] > model.bottom - model.period) & (S[1] < model.bottom)
    x_dep = iv.add(iv.point(X), iv.add(iv.scale(V, tau0), iv.scale(0.5 * a, iv.sqr(tau0))))
    u0 = iv.add(iv.point(V), iv.scale(a, tau0))
    leaving = iv.sub(W, u0)
    ok &= leaving[0] > 0.0
    curvature = iv.add(iv.point(g), iv.point(a))
    rising = (np.maximum(W[0], 0.0), np.maximum(W[1], 0.0))
    apex = iv.add(x_dep, iv.div(iv.sqr(rising), iv.point(2.0 * g)))
    ok &= apex[1] < model.height_limit
    if between == () and j == i and n == 0:
        # Lands on the departure piece: the factored root tau = 2 dv / (g + a).
        _require(curvature[0] > 0.0)
        tau = iv.div(iv.scale(2.0, leaving), curvature)
        ok &= tau[1] < remaining[0]
        land_tau = iv.add(tau0, tau)
        flight_time = tau
        closing = leaving
    else:
        if curvature[1] > 0.0:  # the ball must not come back down on the departure piece
            ok &= iv.sub(leaving, iv.mul(curvature, iv.scale(0.5, remaining)))[0] > 0.0
        for index, periods in (*between, (j, n)):
            Tp, dp, Xp, Vp, ap = table[index]
            start = iv.point(Tp)
            if periods:
                start = iv.add(start, iv.scale(float(periods), iv.point(model.paddle_period)))
            flown = iv.sub(start, S)
            ball_x = iv.add(x_dep, iv.sub(iv.mul(W, flown), iv.scale(0.5 * g, iv.sqr(flown))))
            ball_v = iv.sub(W, iv.scale(g, flown))
            gap = iv.sub(ball_x, iv.point(Xp))
            rel = iv.sub(ball_v, iv.point(Vp))
            c = iv.add(iv.point(g), iv.point(ap))
            _require(c[0] > 0.0 or c[1] < 0.0)
            ok &= gap[0] > 0.0
            if index == j and periods == n:
                break
            # Above the paddle on all of [0, dp]: the gap gap + rel tau - c tau^2 / 2 stays positive.
            end = iv.add(gap, iv.sub(iv.scale(dp, rel), iv.scale(0.5 * dp * dp, c)))
            ok &= end[0] > 0.0
            if c[1] < 0.0:
                vertex = iv.div(rel, c)
                inside = (vertex[1] > 0.0) & (vertex[0] < dp)
                ok &= ~inside | (iv.add(gap, iv.div(iv.sqr(rel), iv.scale(2.0, c)))[0] > 0.0)
        # Landing piece: the smallest positive root 2 gap / (sqrt(rel^2 + 2 c gap) - rel), transversal.
        if c[1] < 0.0:
            ok &= rel[1] < 0.0
        disc = iv.add(iv.sqr(rel), iv.mul(iv.scale(2.0, c), gap))
        ok &= disc[0] > 0.0
        closing = iv.sqrt((np.maximum(disc[0], 0.0), disc[1]))
        denominator = iv.sub(closing, rel)
        ok &= denominator[0] > 0.0
        tau = iv.div(iv.scale(2.0, gap), denominator)
        ok &= (tau[0] > 0.0) & (tau[1] < dp)
        land_tau = tau
        flight_time = iv.add(flown, tau)
        T, X, V, a = Tp, Xp, Vp, ap
    ok &= flight_time[0] > model.rest_interval
    ok &= closing[0] > 0.0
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
    ok &= np.isfinite(s_new[0]) & np.isfinite(s_new[1]) & np.isfinite(w_new[0]) & np.isfinite(w_new[1])
    return (s_new, w_new), ((ts, tw), (ws, ww)), ok


def _return_map(model, box, flights):
    """The l-impact map over a batch of boxes: ``(image boxes, interval Jacobians, ok)``."""
    jac = iv.points(((1.0, 0.0), (0.0, 1.0)))
    ok = np.ones(np.shape(box[0][0]), dtype=bool)
    for flight in flights:
        box, step, good = _flight(model, box, flight)
        ok &= good
        jac = iv.matmul(step, jac)
    return box, jac, ok


def _inverse(shape):
    """Interval enclosure of the inverse of a float 2x2 matrix."""
    (a, b), (c, d) = shape
    det = iv.sub(iv.mul(iv.point(a), iv.point(d)), iv.mul(iv.point(b), iv.point(c)))
    _require(det[0] > 0.0 or det[1] < 0.0)
    return ((iv.div(iv.point(d), det), iv.div(iv.point(-b), det)),
            (iv.div(iv.point(-c), det), iv.div(iv.point(a), det)))


def _box_norm(model, flights, center, inverse, cmat, y0, y1):
    """Bound of |C DF C^-1| over the z-boxes z* + C^-1 (y0, y1); inf where a condition of the proof fails."""
    dz = iv.matvec(inverse, (y0, y1))
    box = (iv.add(iv.point(center[0]), dz[0]), iv.add(iv.point(center[1]), dz[1]))
    with np.errstate(all="ignore"):
        _, jac, ok = _return_map(model, box, flights)
        norm = iv.spectral_norm_bound(iv.matmul(iv.matmul(cmat, jac), inverse))
    return np.where(ok & np.isfinite(norm), norm, math.inf)


def _prove(model, flights, center, shape, radius):
    """Prove the region; return ``(rho, defect)`` or raise _Fail (see the module docstring).

    The disk |y| <= r (y = C (z - z*)) is covered by COVER_SQUARES^2 squares; a square that misses
    the disk is dropped, one on which a condition fails is cut in four, down to COVER_DEPTH levels.
    Each square maps to the z-box z* + C^-1 y (interval arithmetic), so the boxes cover the region.
    """
    s0, w0 = center
    inverse = _inverse(shape)
    cmat = iv.points(shape)
    # The defect: where F sends the (float) center.
    image, _, ok = _return_map(model, (iv.point(np.array([s0])), iv.point(np.array([w0]))), flights)
    _require(bool(ok[0]))
    y = iv.matvec(cmat, (iv.sub(image[0], iv.point(s0)), iv.sub(image[1], iv.point(w0))))
    defect = float(iv.up(np.sqrt(iv.add(iv.sqr(y[0]), iv.sqr(y[1]))[1]))[0])
    edges = np.linspace(-radius, radius, COVER_SQUARES + 1)
    lo0, lo1 = (grid.ravel() for grid in np.meshgrid(edges[:-1], edges[:-1], indexing="ij"))
    hi0, hi1 = (grid.ravel() for grid in np.meshgrid(edges[1:], edges[1:], indexing="ij"))
    rho = 0.0
    for depth in range(COVER_DEPTH + 1):
        # Drop squares that miss the disk (their nearest point is farther than r).
        near0 = np.where(lo0 * hi0 > 0, np.minimum(np.abs(lo0), np.abs(hi0)), 0.0)
        near1 = np.where(lo1 * hi1 > 0, np.minimum(np.abs(lo1), np.abs(hi1)), 0.0)
        keep = near0 * near0 + near1 * near1 <= radius * radius * (1.0 + 1e-9)  # keep a square rounding might drop
        lo0, hi0, lo1, hi1 = lo0[keep], hi0[keep], lo1[keep], hi1[keep]
        if lo0.size == 0:
            break
        _require(lo0.size <= COVER_MAX_BOXES)
        norm = _box_norm(model, flights, center, inverse, cmat, (lo0, hi0), (lo1, hi1))
        ok = norm < 1.0
        if np.any(ok):
            rho = max(rho, float(np.max(norm[ok])))
        bad = ~ok
        if not np.any(bad):
            break
        _require(depth < COVER_DEPTH)
        lo0, hi0, lo1, hi1 = lo0[bad], hi0[bad], lo1[bad], hi1[bad]
        m0, m1 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1)
        # Hopeless if a failing square's midpoint fails by itself: no subdivision can help.
        _require(np.all(_box_norm(model, flights, center, inverse, cmat, iv.point(m0), iv.point(m1)) < 1.0))
        lo0, hi0, lo1, hi1 = (np.concatenate(parts) for parts in (
            (lo0, m0, lo0, m0), (m0, hi0, m0, hi0), (lo1, lo1, m1, m1), (m1, m1, hi1, hi1)))
    _require(float(iv.up(iv.up(rho * radius) + defect)) <= radius)
    return rho, defect


def _shape(model, flights, center):
    """C: the real eigenbasis of the Jacobian at the center (in units of xi and g xi), inverted."""
    _, jac, _ = _return_map(model, (iv.point(np.array([center[0]])), iv.point(np.array([center[1]]))), flights)
    jac = np.array([[float(iv.midpoint(jac[r][c])[0]) for c in range(2)] for r in range(2)])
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


def _estimate_radius(model, flights, center, shape):
    """A guess of the provable radius from float samples on circles |C (z - z*)| = r (not a proof)."""
    inverse = np.linalg.inv(np.array(shape))
    angles = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)
    guess, target = _R_SAMPLES[0], None
    for radius in _R_SAMPLES:
        dz = inverse @ np.stack([radius * np.cos(angles), radius * np.sin(angles)])
        box = (iv.point(center[0] + dz[0]), iv.point(center[1] + dz[1]))
        with np.errstate(all="ignore"):
            _, jac, ok = _return_map(model, box, flights)
            norm = iv.spectral_norm_bound(iv.matmul(iv.matmul(iv.points(shape), jac), _inverse(shape)))
        if target is None:  # aim part of the way from the center's norm to 1
            target = float(np.max(norm)) + _R_TARGET * (1.0 - float(np.max(norm)))
        if not np.all(ok) or np.max(norm) > target:
            break
        guess = radius
    return guess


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

    # Where to try: the largest sampled radius on whose circle the Jacobian norm at sample points stays
    # below the target (no proof, only a guess); then proofs from there (shrink or grow) and a bisection.
    best, proof = 0.0, None
    radius = _estimate_radius(model, flights, (s, w), shape)
    failed = None
    for _ in range(_R_SHRINK_STEPS):
        result = attempt(radius)
        if result is not None:
            best, proof = radius, result
            break
        failed = radius
        radius *= _R_SHRINK
    if proof is not None and failed is None:  # the guess held: grow while it holds
        for _ in range(_R_GROW_STEPS):
            result = attempt(best / _R_SHRINK)
            if result is None:
                failed = best / _R_SHRINK
                break
            best, proof = best / _R_SHRINK, result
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

    >>> [c.orbit for c in orbit_certificates() if c.status == PROVEN][:3]
    ['P11', 'P12', 'P13']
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
