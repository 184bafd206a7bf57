"""The exact impact map of the stabilizing paddle in interval arithmetic, flight by flight (MODEL.md section 9).

The certificates' proofs (:mod:`kernels.certify`) evaluate it over whole batches of boxes: the
itinerary of a float state (:func:`itinerary`), the enclosure of one impact-to-impact flight with
its Jacobian and the conditions of the proof (:func:`flight_enclosure`), and the l-impact return map
(:func:`return_map`).  The flight is compiled (:func:`flight_kernel`, scalar intervals box by box,
with the norm bound of the proof in :func:`norm_kernel`); :func:`flight_observables_reference` is the
same computation in numpy over :mod:`kernels.interval`, kept as the readable form and the reference
the tests compare with bit for bit.  (Over 500 lines for that reason: the two forms side by side.)

The map between impacts, with G(t) the ball-minus-paddle gap on the landing piece j:
``dt/ds = (u0 - v-)/q``, ``dt/dw = (t - s)/q`` (implicit function theorem; u0 the paddle velocity
at departure, v- the ball's velocity at landing, q = -G'(t) > 0), ``dv-/ds = g (1 - dt/ds)``,
``dv-/dw = 1 - g dt/dw``, and ``w' = -e v- + (1 + e) u(t)`` with ``du/dt = a_j``.
"""

import math
from typing import NamedTuple

import numpy as np

from . import interval as iv
from ._numba import jit
from .designs import StabilizingDesign
from .params import ModelParameters, SimulationSettings
from .simulate import bounce, locate_piece, next_impact, next_piece, paddle_state


class ProofFailure(Exception):
    """A box on which a step of the proof does not hold."""


def require(condition):
    """Raise :class:`ProofFailure` unless ``condition`` holds (a condition of the proof on every box)."""
    if not condition:
        raise ProofFailure


class ProofModel:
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
        self.tolerance = settings.orbit_tolerance


def itinerary(model, s, w, impacts):
    """The flights of ``impacts`` impacts from the float state (s, w): [(departure, landing, periods, between)]."""
    flights = []
    g = model.g
    for _ in range(impacts):
        i, offset = locate_piece(model.paddle, s)
        require(offset == 0.0)
        x, _ = paddle_state(model.paddle, i, 0.0, s)
        t_hit, j, offset, found = next_impact(model.paddle, g, s, x, w, True, i, 0.0)
        require(found)
        n = round(offset / model.paddle_period)
        between = []
        if not (j == i and n == 0):
            index, off = next_piece(model.paddle, i, 0.0)
            while not (index == j and round(off / model.paddle_period) == n):
                between.append((index, round(off / model.paddle_period)))
                index, off = next_piece(model.paddle, index, off)
                require(len(between) < 1000)
        flights.append((i, j, n, tuple(between)))
        _, paddle_v = paddle_state(model.paddle, j, offset, t_hit)
        w = bounce(model.e, w - g * (t_hit - s), paddle_v)
        s = t_hit - offset
    return tuple(flights)


def flight_enclosure(model, box, flight):
    """One impact-to-impact flight over a batch of boxes: ``((S', W'), J, ok)``.

    ``ok`` (bool array) marks the boxes on which every condition of the proof holds; entries of the
    other boxes are meaningless.  Raises ProofFailure where the itinerary itself breaks a condition.
    """
    image, jac, ok, _ = flight_observables(model, box, flight)
    return image, jac, ok


class Observables(NamedTuple):
    """What MODEL.md section 4's test sees of one flight, as intervals over the boxes.

    flight_time: t - s [s] (landing minus departure, whole periods included); landing_velocity: the
    ball's velocity v- [m/s] just before the landing impact; their gradients in (s, w) (1 and s/m,
    1/s and 1); departure_acceleration: the paddle's acceleration a_i [m/s^2] at departure.
    """

    flight_time: tuple
    landing_velocity: tuple
    time_gradient: tuple
    velocity_gradient: tuple
    departure_acceleration: float


def flight_observables_reference(model, box, flight):
    """:func:`flight_observables` in numpy, operation by operation: the readable form and the tests' reference."""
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
        require(curvature[0] > 0.0)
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
            require(c[0] > 0.0 or c[1] < 0.0)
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
    observables = Observables(flight_time, v_minus, (iv.sub(ts, iv.point(1.0)), tw), (vs, vw), table[i][4])
    return (s_new, w_new), ((ts, tw), (ws, ww)), ok, observables


def return_map(model, box, flights):
    """The l-impact map over a batch of boxes: ``(image boxes, interval Jacobians, ok)``."""
    jac = iv.points(((1.0, 0.0), (0.0, 1.0)))
    ok = np.ones(np.shape(box[0][0]), dtype=bool)
    for flight in flights:
        box, step, good = flight_enclosure(model, box, flight)
        ok &= good
        jac = iv.matmul(step, jac)
    return box, jac, ok


# --- The same flight, compiled: one box at a time in scalar interval arithmetic (numba) ---------------
#
# flight_observables_reference above is the readable numpy form and the slow reference the tests compare
# with; the kernel below performs the same IEEE operations in the same order on each box (no fastmath),
# so both give the same bits, and it is about ten times faster: the prover spends nearly all its time here.

_ULP = 2.0**-52
_TINY = 2.0**-1074
#: Columns of the kernel's output per box: s', w', the Jacobian (ts, tw, ws, ww), flight time, v-,
#: d(flight time)/ds, /dw, dv-/ds, /dw, each as (lo, hi).
_OUT = 24


@jit(inline="always")
def _dn(x):
    return x - (abs(x) * _ULP + _TINY)


@jit(inline="always")
def _upr(x):
    return x + (abs(x) * _ULP + _TINY)


@jit(inline="always")
def _min2(a, b):
    return a if (a < b or a != a) else b  # NaN propagates, as np.minimum


@jit(inline="always")
def _max2(a, b):
    return a if (a > b or a != a) else b


@jit(inline="always")
def _add(al, ah, bl, bh):
    return _dn(al + bl), _upr(ah + bh)


@jit(inline="always")
def _sub(al, ah, bl, bh):
    return _dn(al - bh), _upr(ah - bl)


@jit(inline="always")
def _mul(al, ah, bl, bh):
    p, q, r, s = al * bl, al * bh, ah * bl, ah * bh
    return _dn(_min2(_min2(p, q), _min2(r, s))), _upr(_max2(_max2(p, q), _max2(r, s)))


@jit(inline="always")
def _scale(c, al, ah):
    if c >= 0:
        return _dn(c * al), _upr(c * ah)
    return _dn(c * ah), _upr(c * al)


@jit(inline="always")
def _sqr(lo, hi):
    low_sq, high_sq = lo * lo, hi * hi
    if lo >= 0:
        smallest = low_sq
    elif hi <= 0:
        smallest = high_sq
    else:
        smallest = 0.0
    return _max2(_dn(smallest), 0.0), _upr(_max2(low_sq, high_sq))


@jit(inline="always")
def _div(al, ah, bl, bh):
    if bl <= 0.0 and bh >= 0.0:
        return -math.inf, math.inf
    p, q, r, s = al / bl, al / bh, ah / bl, ah / bh
    return _dn(_min2(_min2(p, q), _min2(r, s))), _upr(_max2(_max2(p, q), _max2(r, s)))


@jit(inline="always")
def _sqrt(lo, hi):
    top = _upr(math.sqrt(_max2(hi, 0.0)))
    if lo < 0.0:
        return math.nan, top
    if lo != lo:
        return math.nan, top
    return _max2(_dn(math.sqrt(lo)), 0.0), top


@jit
def flight_kernel(s_lo, s_hi, w_lo, w_hi, table, legs, same_piece, constants, out, ok_out):
    """:func:`flight_observables_reference` box by box: ``out[b]`` the :data:`_OUT` bounds, ``ok_out[b]``.

    ``legs``: rows (piece, periods) of the pieces flown over and, last, the landing piece (the
    departure piece, row 0, when ``same_piece``).  ``constants``: departure piece, g, e, (1 + e) lo/hi,
    bottom - period, bottom, height limit, rest interval, paddle period.
    """
    i = int(constants[0])
    g, e, one_lo, one_hi = constants[1], constants[2], constants[3], constants[4]
    period_start, bottom, height_limit = constants[5], constants[6], constants[7]
    rest_interval, paddle_period = constants[8], constants[9]
    T, d, X, V, a = table[i, 0], table[i, 1], table[i, 2], table[i, 3], table[i, 4]
    for b in range(s_lo.shape[0]):
        sl, sh, wl, wh = s_lo[b], s_hi[b], w_lo[b], w_hi[b]
        t0l, t0h = _dn(sl - T), _upr(sh - T)
        rml, rmh = _dn(d - t0h), _upr(d - t0l)
        ok = (t0l > 0.0) and (rml > 0.0)
        ok = ok and (sl > period_start) and (sh < bottom)
        vl, vh = _scale(V, t0l, t0h)
        ql, qh = _sqr(t0l, t0h)
        ql, qh = _scale(0.5 * a, ql, qh)
        vl, vh = _add(vl, vh, ql, qh)
        xdl, xdh = _add(X, X, vl, vh)
        ul, uh = _scale(a, t0l, t0h)
        u0l, u0h = _add(V, V, ul, uh)
        lvl, lvh = _sub(wl, wh, u0l, u0h)
        ok = ok and lvl > 0.0
        cvl, cvh = _add(g, g, a, a)
        rl, rh = _sqr(_max2(wl, 0.0), _max2(wh, 0.0))
        rl, rh = _div(rl, rh, 2.0 * g, 2.0 * g)
        apl, aph = _add(xdl, xdh, rl, rh)
        ok = ok and aph < height_limit
        Tl, Vl, al_ = T, V, a
        if same_piece:
            tl, th = _scale(2.0, lvl, lvh)
            tl, th = _div(tl, th, cvl, cvh)
            ok = ok and th < rml
            ltl, lth = _add(t0l, t0h, tl, th)
            ftl, fth = tl, th
            cll, clh = lvl, lvh
        else:
            if cvh > 0.0:
                hl, hh = _scale(0.5, rml, rmh)
                hl, hh = _mul(cvl, cvh, hl, hh)
                hl, hh = _sub(lvl, lvh, hl, hh)
                ok = ok and hl > 0.0
            fll = flh = gpl = gph = rll = rlh = cl = ch = dp = 0.0
            for leg in range(legs.shape[0]):
                index, periods = legs[leg, 0], legs[leg, 1]
                Tp, dp, Xp, Vp, ap = table[index, 0], table[index, 1], table[index, 2], table[index, 3], table[index, 4]
                stl, sth = Tp, Tp
                if periods != 0:
                    pl, ph = _scale(float(periods), paddle_period, paddle_period)
                    stl, sth = _add(stl, sth, pl, ph)
                fll, flh = _sub(stl, sth, sl, sh)
                ml, mh = _mul(wl, wh, fll, flh)
                ql, qh = _sqr(fll, flh)
                ql, qh = _scale(0.5 * g, ql, qh)
                ml, mh = _sub(ml, mh, ql, qh)
                bxl, bxh = _add(xdl, xdh, ml, mh)
                ql, qh = _scale(g, fll, flh)
                bvl, bvh = _sub(wl, wh, ql, qh)
                gpl, gph = _sub(bxl, bxh, Xp, Xp)
                rll, rlh = _sub(bvl, bvh, Vp, Vp)
                cl, ch = _add(g, g, ap, ap)
                ok = ok and gpl > 0.0
                if leg == legs.shape[0] - 1:
                    Tl, Vl, al_ = Tp, Vp, ap
                    break
                el, eh = _scale(dp, rll, rlh)
                ql, qh = _scale(0.5 * dp * dp, cl, ch)
                el, eh = _sub(el, eh, ql, qh)
                el, eh = _add(gpl, gph, el, eh)
                ok = ok and el > 0.0
                if ch < 0.0:
                    vxl, vxh = _div(rll, rlh, cl, ch)
                    inside = (vxh > 0.0) and (vxl < dp)
                    ql, qh = _sqr(rll, rlh)
                    pl, ph = _scale(2.0, cl, ch)
                    ql, qh = _div(ql, qh, pl, ph)
                    ql, qh = _add(gpl, gph, ql, qh)
                    ok = ok and ((not inside) or ql > 0.0)
            if ch < 0.0:
                ok = ok and rlh < 0.0
            ql, qh = _sqr(rll, rlh)
            pl, ph = _scale(2.0, cl, ch)
            pl, ph = _mul(pl, ph, gpl, gph)
            dsl, dsh = _add(ql, qh, pl, ph)
            ok = ok and dsl > 0.0
            cll, clh = _sqrt(_max2(dsl, 0.0), dsh)
            dnl, dnh = _sub(cll, clh, rll, rlh)
            ok = ok and dnl > 0.0
            tl, th = _scale(2.0, gpl, gph)
            tl, th = _div(tl, th, dnl, dnh)
            ok = ok and (tl > 0.0) and (th < dp)
            ltl, lth = tl, th
            ftl, fth = _add(fll, flh, tl, th)
        ok = ok and ftl > rest_interval
        ok = ok and cll > 0.0
        snl, snh = _add(Tl, Tl, ltl, lth)
        ql, qh = _scale(al_, ltl, lth)
        ul, uh = _add(Vl, Vl, ql, qh)
        vml, vmh = _sub(ul, uh, cll, clh)
        ql, qh = _scale(-e, vml, vmh)
        pl, ph = _mul(one_lo, one_hi, ul, uh)
        wnl, wnh = _add(ql, qh, pl, ph)
        ql, qh = _sub(u0l, u0h, vml, vmh)
        tsl, tsh = _div(ql, qh, cll, clh)
        twl, twh = _div(ftl, fth, cll, clh)
        ql, qh = _sub(1.0, 1.0, tsl, tsh)
        vsl, vsh = _scale(g, ql, qh)
        ql, qh = _scale(g, twl, twh)
        vwl, vwh = _sub(1.0, 1.0, ql, qh)
        ql, qh = _scale(-e, vsl, vsh)
        pl, ph = _scale(al_, tsl, tsh)
        pl, ph = _mul(one_lo, one_hi, pl, ph)
        wsl, wsh = _add(ql, qh, pl, ph)
        ql, qh = _scale(-e, vwl, vwh)
        pl, ph = _scale(al_, twl, twh)
        pl, ph = _mul(one_lo, one_hi, pl, ph)
        wwl, wwh = _add(ql, qh, pl, ph)
        ok = ok and math.isfinite(snl) and math.isfinite(snh) and math.isfinite(wnl) and math.isfinite(wnh)
        gsl, gsh = _sub(tsl, tsh, 1.0, 1.0)
        values = (snl, snh, wnl, wnh, tsl, tsh, twl, twh, wsl, wsh, wwl, wwh, ftl, fth, vml, vmh,
                  gsl, gsh, twl, twh, vsl, vsh, vwl, vwh)
        for column in range(_OUT):
            out[b, column] = values[column]
        ok_out[b] = ok


def _legs(model, flight):
    """The kernel's legs and the flight's box-independent conditions (a ProofFailure where they break)."""
    i, j, n, between = flight
    same = between == () and j == i and n == 0
    g = model.g
    if same:
        require(iv.add(iv.point(g), iv.point(model.table[i][4]))[0] > 0.0)
        return np.array([[i, 0]], dtype=np.int64), True
    legs = [*between, (j, n)]
    for index, _ in legs:
        c = iv.add(iv.point(g), iv.point(model.table[index][4]))
        require(c[0] > 0.0 or c[1] < 0.0)
    return np.array(legs, dtype=np.int64).reshape(len(legs), 2), False


def flight_observables(model, box, flight):
    """:func:`flight_enclosure` and the flight's :class:`Observables`: ``(image, J, ok, observables)``.

    The compiled :func:`flight_kernel` over the batch of boxes; :func:`flight_observables_reference`
    is the same computation in numpy (the same bits).
    """
    return _flight(model, box, flight)[:4]


def _flight(model, box, flight):
    legs, same = _legs(model, flight)
    s_lo, s_hi, w_lo, w_hi = np.broadcast_arrays(*(np.asarray(edge, dtype=np.float64) for edge in (*box[0], *box[1])))
    shape = s_lo.shape
    s_lo, s_hi, w_lo, w_hi = (np.ascontiguousarray(edge).ravel() for edge in (s_lo, s_hi, w_lo, w_hi))
    out = np.empty((s_lo.size, _OUT))
    ok = np.empty(s_lo.size, dtype=np.bool_)
    if not hasattr(model, "kernel_table"):
        model.kernel_table = np.array(model.table, dtype=np.float64)
        model.kernel_constants = np.array([0.0, model.g, model.e, model.one_plus_e[0], model.one_plus_e[1],
                                           model.bottom - model.period, model.bottom, model.height_limit,
                                           model.rest_interval, model.paddle_period])
    constants = model.kernel_constants.copy()
    constants[0] = flight[0]
    flight_kernel(s_lo, s_hi, w_lo, w_hi, model.kernel_table, legs, same, constants, out, ok)
    columns = [out[:, c].reshape(shape) for c in range(_OUT)]
    pair = lambda c: (columns[c], columns[c + 1])  # noqa: E731
    image = (pair(0), pair(2))
    jac = ((pair(4), pair(6)), (pair(8), pair(10)))
    observables = Observables(pair(12), pair(14), (pair(16), pair(18)), (pair(20), pair(22)), model.table[flight[0]][4])
    return image, jac, ok.reshape(shape), observables, out


@jit
def norm_kernel(out, ok, target, inverse, norms):
    """``norms[b]``: :func:`kernels.interval.spectral_norm_bound` of ``target J_b inverse`` (inf where not ``ok``).

    ``out``: :func:`flight_kernel`'s rows (J_b in columns 4-11); ``target``: a float 2x2 matrix;
    ``inverse``: a 2x2 interval matrix as [row, column, lo/hi]; the same operations, in the same order,
    as the numpy form in :func:`kernels.certify` (``iv.matmul`` twice, then the norm bound).
    """
    for b in range(out.shape[0]):
        j00l, j00h, j01l, j01h = out[b, 4], out[b, 5], out[b, 6], out[b, 7]
        j10l, j10h, j11l, j11h = out[b, 8], out[b, 9], out[b, 10], out[b, 11]
        # target J (target as degenerate intervals)
        pl, ph = _mul(target[0, 0], target[0, 0], j00l, j00h)
        ql, qh = _mul(target[0, 1], target[0, 1], j10l, j10h)
        a00l, a00h = _add(pl, ph, ql, qh)
        pl, ph = _mul(target[0, 0], target[0, 0], j01l, j01h)
        ql, qh = _mul(target[0, 1], target[0, 1], j11l, j11h)
        a01l, a01h = _add(pl, ph, ql, qh)
        pl, ph = _mul(target[1, 0], target[1, 0], j00l, j00h)
        ql, qh = _mul(target[1, 1], target[1, 1], j10l, j10h)
        a10l, a10h = _add(pl, ph, ql, qh)
        pl, ph = _mul(target[1, 0], target[1, 0], j01l, j01h)
        ql, qh = _mul(target[1, 1], target[1, 1], j11l, j11h)
        a11l, a11h = _add(pl, ph, ql, qh)
        # (target J) inverse
        entries = np.empty(8)
        for r in range(2):
            rl0, rh0 = (a00l, a00h) if r == 0 else (a10l, a10h)
            rl1, rh1 = (a01l, a01h) if r == 0 else (a11l, a11h)
            for c in range(2):
                pl, ph = _mul(rl0, rh0, inverse[0, c, 0], inverse[0, c, 1])
                ql, qh = _mul(rl1, rh1, inverse[1, c, 0], inverse[1, c, 1])
                entries[4 * r + 2 * c], entries[4 * r + 2 * c + 1] = _add(pl, ph, ql, qh)
        radius = 0.0
        mids = np.empty(4)
        for e in range(4):
            lo, hi = entries[2 * e], entries[2 * e + 1]
            m = 0.5 * (lo + hi)
            mids[e] = m
            width = _upr(_max2(_upr(hi - m), _upr(m - lo)))
            radius = _upr(radius + _upr(width * width))
        # sigma_max of the midpoint matrix from F and det^2 (kernels.interval._closed_form_norm)
        f0l, f0h = _sqr(mids[0], mids[0])
        f1l, f1h = _sqr(mids[1], mids[1])
        f2l, f2h = _sqr(mids[2], mids[2])
        f3l, f3h = _sqr(mids[3], mids[3])
        fal, fah = _add(f0l, f0h, f1l, f1h)
        fbl, fbh = _add(f2l, f2h, f3l, f3h)
        _, f_hi = _add(fal, fah, fbl, fbh)
        pl, ph = _mul(mids[0], mids[0], mids[3], mids[3])
        ql, qh = _mul(mids[1], mids[1], mids[2], mids[2])
        dl, dh = _sub(pl, ph, ql, qh)
        det_sq_lo, _ = _sqr(dl, dh)
        sl, sh = _sqr(f_hi, f_hi)
        tl, th = _scale(4.0, det_sq_lo, det_sq_lo)
        _, disc_hi = _sub(sl, sh, tl, th)
        root = math.sqrt(_max2(disc_hi, 0.0))
        closed = _upr(math.sqrt(_upr(_upr(f_hi + _upr(root)) * 0.5)))
        norm = _upr(closed + _upr(math.sqrt(radius)))
        norms[b] = norm if (ok[b] and math.isfinite(norm)) else math.inf


def flight_norms(model, box, flight, target, inverse):
    """:func:`flight_observables` and the bound of ``|target DF inverse|_2`` on each box: ``(norm, image, J, ok, observables)``.

    ``target``: a float 2x2 matrix; ``inverse``: a 2x2 interval matrix (nested tuples of (lo, hi)
    floats).  The norm is inf where a condition of the proof fails.
    """
    image, jac, ok, observables, out = _flight(model, box, flight)
    norms = np.empty(out.shape[0])
    inverse = np.array([[[float(entry[0]), float(entry[1])] for entry in row] for row in inverse], dtype=np.float64)
    norm_kernel(out, ok.ravel(), np.array(target, dtype=np.float64), inverse, norms)
    return norms.reshape(ok.shape), image, jac, ok, observables
