"""The exact impact map of the stabilizing paddle in interval arithmetic, flight by flight (MODEL.md section 9).

The certificates' proofs (:mod:`kernels.certify`) evaluate it over whole batches of boxes: the
itinerary of a float state (:func:`itinerary`), the enclosure of one impact-to-impact flight with
its Jacobian and the conditions of the proof (:func:`flight_enclosure`), and the l-impact return map
(:func:`return_map`).  Pure Python with numpy (no numba), in :mod:`kernels.interval`.

The map between impacts, with G(t) the ball-minus-paddle gap on the landing piece j:
``dt/ds = (u0 - v-)/q``, ``dt/dw = (t - s)/q`` (implicit function theorem; u0 the paddle velocity
at departure, v- the ball's velocity at landing, q = -G'(t) > 0), ``dv-/ds = g (1 - dt/ds)``,
``dv-/dw = 1 - g dt/dw``, and ``w' = -e v- + (1 + e) u(t)`` with ``du/dt = a_j``.
"""

from typing import NamedTuple

import numpy as np

from . import interval as iv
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


def flight_observables(model, box, flight):
    """:func:`flight_enclosure` and the flight's :class:`Observables`: ``(image, J, ok, observables)``."""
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
