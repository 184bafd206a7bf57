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
2. the flights are proven one at a time, through a chain of ellipses E_0 = E, E_1, ..., E_{l-1}
   (E_i = |C_i (z - z_i)| <= r_i, z_{i+1} the float image of z_i, C_{i+1} = C_i J_i^-1 with J_i the
   flight's Jacobian at z_i; see :func:`chain`): on E_i, flight i is the closed-form map F_i of its
   itinerary, and its interval Jacobian over a cover of E_i by boxes has induced norm
   ``|C_{i+1} DF_i C_i^-1|_2 <= rho_i`` (C_l = C_0, z_l = z_0);
3. ``r_{i+1} = rho_i r_i + delta_i`` (rounded up), with delta_i a bound of ``|C_{i+1} (F_i(z_i) - z_{i+1})|``
   (the centers are floats, not the exact fixed point), closes: ``r_l <= r_0 = r``; and
   ``rho = rho_0 ... rho_{l-1} < 1``.

Then each F_i maps the convex E_i into E_{i+1} (mean value inequality), so the return map F maps E
into itself, with Lipschitz constant rho < 1 in the C-norm: it has one fixed point in E and every
orbit from E converges to it.  For l = 1 the chain is the single ellipse E.  For l > 1 it avoids
the interval composition of the flights (the box hull of one flight's image is never fed to the
next), which overestimates a strongly non-normal return map like P21's badly.  The region also lies
inside one stabilizing period counted from the join (every E_i does), so the phase index m of
MODEL.md section 4 grows by exactly k per cycle inside E: a label decided at the first impact in E
is the label of the limit.

The covers are axis-aligned boxes in z (:func:`unit_cover`) sized so that each spans at most
2 r / COVER_SQUARES in both coordinates of y = C (z - z*): a thin, tilted ellipse (cond C in the
hundreds for P21) is covered by many small boxes rather than by the z-hulls of y-squares, which are
cond C times too large.  Pure Python with numpy (no numba): the proof evaluates whole covers, for
several radii at once, as arrays of intervals; float arithmetic only *chooses* the shapes, the
radii and the subdivision thresholds.

One module of about 700 lines: the proof's steps (the cover and its covering, the contraction
through the chain, the agreement with MODEL.md section 4, the radius search) read the same links
and hulls, and a reader checks the proof in one place.
"""

import functools
import itertools
import math
import threading
from typing import NamedTuple

import numpy as np

from . import interval as iv
from .arguments import check_instance
from .catalogue import orbit_catalogue
from .certificate import FAILED, PROVEN, Certificate
from .designs import StabilizingDesign
from .errors import BasinAtlasError
from .interval_map import ProofFailure, ProofModel, flight_enclosure, flight_norms, itinerary, require, return_map
from .labels import orbit_family
from .params import ModelParameters, SimulationSettings
from .simulate import REGION_COLUMNS, bounce

#: A box of a cover spans at most 2 r / COVER_SQUARES in each coordinate of y = C (z - z*); subdivision
#: depth of a failing box; a radius whose proof of one flight needs more boxes at one level fails.
COVER_SQUARES = 8
COVER_DEPTH = 4
COVER_MAX_BOXES = 8192
_UNIT_COVER_MAX = 200_000  # boxes generated for one ellipse (before the boxes that miss it are dropped)
#: The kernel accepts |C dz|^2 <= (1 - KERNEL_SHRINK) r^2: a margin for its own float rounding.
KERNEL_SHRINK = 1e-6
#: Room a proof must leave below 1: the contraction bound rho <= 1 - RHO_MARGIN (a bound within 1e-3 of 1
#: says the radius search stopped at the edge; the next smaller radius has room), and likewise the
#: agreement bound q of :func:`agreement_bounds` (room for the float simulation's own rounding).
RHO_MARGIN = 1e-3
#: Radius search (scaled units): a ladder of radii (ratio 10^(1/4)); float samples (_SAMPLES per circle)
#: rule out the rungs that cannot be proven, proofs run _BATCH rungs at a time from the largest plausible
#: one down, then _REFINE radii between the largest proven rung and the next, in one batch.
_LADDER = tuple(float(r) for r in np.geomspace(1e-6, 1.0, 25))
_SAMPLES = 32
_AGREEMENT_ROUNDS = 2  # rounds of the shrinking neighbourhood N in agreement_bounds
_BATCH = 2
_REFINE = 3


def _inverse(shape):
    """Interval enclosure of the inverse of a float 2x2 matrix."""
    (a, b), (c, d) = shape
    det = iv.sub(iv.mul(iv.point(a), iv.point(d)), iv.mul(iv.point(b), iv.point(c)))
    require(det[0] > 0.0 or det[1] < 0.0)
    return ((iv.div(iv.point(d), det), iv.div(iv.point(-b), det)),
            (iv.div(iv.point(-c), det), iv.div(iv.point(a), det)))


def _float_inverse(matrix):
    """The inverse of a float 2x2 matrix in closed form (plain floats: the same bits on every machine)."""
    (a, b), (c, d) = matrix
    det = a * d - b * c
    require(det != 0.0 and math.isfinite(det))
    return ((d / det, -b / det), (-c / det, a / det))


def _float_product(x, y):
    """The product of two float 2x2 matrices (plain floats)."""
    return tuple(tuple(x[r][0] * y[0][c] + x[r][1] * y[1][c] for c in range(2)) for r in range(2))


def _float_norm(matrix):
    """sigma_max of a float 2x2 matrix (a choice of the proof's parameters, not a bound)."""
    return float(np.linalg.norm(np.array(matrix, dtype=np.float64), 2))


class _Link(NamedTuple):
    """One flight of a proof: from the ellipse |C (z - z*)| <= r to the ellipse |C' (z - z')| <= r'."""

    flight: tuple
    center: tuple  # z*, floats
    shape: tuple  # C, floats
    inverse: tuple  # interval enclosure of C^-1
    target_shape: tuple  # C' as a degenerate interval matrix
    target: tuple  # C' (floats)
    threshold: float  # a box of the cover whose norm bound is not below it is cut in four
    defect: float  # proven bound of |C' (F(z*) - z')|
    cover: tuple  # z-boxes (offsets from z*) covering the ellipse of radius 1: (lo0, hi0, lo1, hi1)
    columns: tuple  # the cover's columns at radius 1: (s0, s1, w_first, w_last), see cover_covers


def unit_cover(shape):
    """Axis-aligned z-boxes (offsets from z*) that cover the ellipse |C dz| <= 1, with a margin of one box.

    A box is 1 / (COVER_SQUARES max(|C00|, |C10|)) wide in s and 1 / (COVER_SQUARES max(|C01|, |C11|)) in
    w, so its image under C spans at most 2 / COVER_SQUARES in each y-coordinate, however thin and
    tilted the ellipse is in z (a y-square's box hull in z would be cond(C) times larger).  Column by
    column, the rows span the ellipse's w-range over the column, widened by one box each side; boxes
    scaled by r cover the ellipse of radius r.  Float arithmetic only chooses the boxes: that the
    scaled boxes cover the ellipse is proven for every radius by :func:`cover_covers`.
    """
    return _unit_cover(shape)[0]


def _unit_cover(shape):
    """``(boxes, columns)``: :func:`unit_cover`'s boxes and their columns ``(s0, s1, w_first, w_last)``."""
    (c00, c01), (c10, c11) = shape
    inverse = _float_inverse(shape)
    width_s = 1.0 / (COVER_SQUARES * max(abs(c00), abs(c10)))
    width_w = 1.0 / (COVER_SQUARES * max(abs(c01), abs(c11)))
    columns = math.ceil(math.hypot(*inverse[0]) / width_s) + 1
    require(columns * (2.0 * math.hypot(*inverse[1]) / width_w + 4.0) <= _UNIT_COVER_MAX)  # e.g. a forged shape
    a01, a11 = c00 * c01 + c10 * c11, c01 * c01 + c11 * c11
    det = (c00 * c11 - c01 * c10) ** 2
    column = np.arange(-columns, columns)
    s0, s1 = column * width_s, (column + 1) * width_s
    nearest = np.where((s0 <= 0.0) & (0.0 <= s1), 0.0, np.minimum(s0 * s0, s1 * s1))
    half = np.sqrt(np.maximum(a11 - det * nearest, 0.0)) / a11
    low_center, high_center = np.minimum(-a01 * s0 / a11, -a01 * s1 / a11), np.maximum(-a01 * s0 / a11, -a01 * s1 / a11)
    first = np.floor((low_center - half) / width_w).astype(np.int64) - 1
    last = np.ceil((high_center + half) / width_w).astype(np.int64) + 1
    counts = last - first
    owner = np.repeat(np.arange(column.size), counts)
    rows = first[owner] + (np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts))
    # The same float expression for a row's top and the next row's bottom (and a column's edges).
    boxes = (s0[owner], s1[owner], rows * width_w, (rows + 1) * width_w)
    return boxes, (s0, s1, first * width_w, last * width_w)


def cover_covers(shape, columns, radii):
    """Proof that the unit cover scaled by each radius covers the ellipse |C dz| <= r: a bool array.

    The scaled boxes tile each column without gaps (neighbours share one float edge, scaled by the
    same product), and the columns tile [s0 r, s1 r] likewise; so it suffices that the columns span
    the ellipse's s-range |s| <= r sqrt(a11) / |det C| and that each column's rows span the ellipse's
    w-range over it, ``(-a01 s -+ sqrt(a11 r^2 - det^2 s^2)) / a11`` for s in the column (a = C^T C),
    both in outward-rounded interval arithmetic.
    """
    (c00, c01), (c10, c11) = (tuple(iv.point(value) for value in row) for row in shape)
    a01 = iv.add(iv.mul(c00, c01), iv.mul(c10, c11))
    a11 = iv.add(iv.sqr(c01), iv.sqr(c11))
    det2 = iv.sqr(iv.sub(iv.mul(c00, c11), iv.mul(c01, c10)))
    if not (det2[0] > 0.0 and a11[0] > 0.0):
        return np.zeros(np.size(radii), dtype=bool)
    covered = []
    for radius in np.asarray(radii, dtype=np.float64):
        s0, s1, w_first, w_last = (edge * radius for edge in columns)  # the products _cover_norms forms
        r2 = iv.sqr(iv.point(radius))
        s_extent = iv.sqrt(iv.div(iv.mul(r2, a11), det2))[1]
        span = bool(s0.min() <= -s_extent and s1.max() >= s_extent)
        column = (s0, s1)
        center = iv.div(iv.sub(iv.point(0.0), iv.mul(a01, column)), a11)
        disc = iv.sub(iv.mul(r2, a11), iv.mul(det2, iv.sqr(column)))
        half = iv.div(iv.sqrt((np.zeros_like(disc[1]), np.maximum(disc[1], 0.0))), a11)[1]
        low = iv.sub(center, (np.zeros_like(half), half))[0]
        high = iv.add(center, (np.zeros_like(half), half))[1]
        empty = disc[1] < 0.0  # no point of the ellipse has s in this column
        covered.append(span and bool(np.all(empty | ((w_first <= low) & (w_last >= high)))))
    return np.array(covered, dtype=bool)


def chain(model, flights, center, shape):
    """The links of the proof of the region |C (z - z*)| <= r of the l-impact return map.

    Flight i maps the ellipse E_i = |C_i (z - z_i)| <= r_i towards E_{i+1}, where E_0 is the region,
    z_{i+1} the (float) image of z_i, and C_{i+1} = C_i J_i^-1 with J_i the flight's Jacobian at z_i,
    so that in the pair of norms the linear part of flight i is the identity for i < l - 1, and the
    last flight, back to E_0, carries the whole contraction C_0 J C_0^-1 of the return map.  Each flight
    is proven on its own (the box hull of one flight's image never enters the next flight's proof).
    """
    shapes, centers, images, jacobians = [shape], [center], [], []
    for index, flight in enumerate(flights):
        z = centers[index]
        with np.errstate(all="ignore"):
            image, jac, ok = flight_enclosure(model, (iv.point(np.array([z[0]])), iv.point(np.array([z[1]]))), flight)
        require(bool(ok[0]))
        images.append(image)
        jacobians.append(tuple(tuple(float(iv.midpoint(jac[r][c])[0]) for c in range(2)) for r in range(2)))
        if index + 1 < len(flights):
            centers.append((float(iv.midpoint(image[0])[0]), float(iv.midpoint(image[1])[0])))
            shapes.append(_float_product(shapes[index], _float_inverse(jacobians[index])))
    count = len(flights)
    norms = [_float_norm(_float_product(_float_product(shapes[(i + 1) % count], jacobians[i]),
                                        _float_inverse(shapes[i]))) for i in range(count)]
    product = math.prod(norms)
    require(math.isfinite(product) and 0.0 < product < 1.0 - RHO_MARGIN)
    links = []
    for i, flight in enumerate(flights):
        target, target_shape = centers[(i + 1) % count], iv.points(shapes[(i + 1) % count])
        image = images[i]
        y = iv.matvec(target_shape, (iv.sub(image[0], iv.point(target[0])), iv.sub(image[1], iv.point(target[1]))))
        defect = float(iv.up(np.sqrt(iv.add(iv.sqr(y[0]), iv.sqr(y[1]))[1]))[0])
        # The product of the thresholds is 1 - RHO_MARGIN: the centre's norms, each scaled by the same factor.
        room = (1.0 - RHO_MARGIN) ** (1.0 / count)
        threshold = room if count == 1 else norms[i] / product ** (1.0 / count) * room
        cover, columns = _unit_cover(shapes[i])
        links.append(_Link(flight, centers[i], shapes[i], _inverse(shapes[i]), target_shape, shapes[(i + 1) % count],
                           threshold, defect, cover, columns))
    return tuple(links)


#: The quantities of a flight whose hulls over a region the agreement proof needs (:func:`agreement_bounds`):
#: the flight time, its gradient, the landing velocity's gradient, and the flight's Jacobian.
_HULLS = ("time", "time_s", "time_w", "velocity_s", "velocity_w", "j00", "j01", "j10", "j11")


def _box_norm(model, link, d0, d1):
    """Bound of |C' DF C^-1| over the z-boxes z* + (d0, d1), inf where a condition of the proof fails, and
    the intervals of :data:`_HULLS` on each box (a dict of (lo, hi) arrays)."""
    box = (iv.add(iv.point(link.center[0]), d0), iv.add(iv.point(link.center[1]), d1))
    with np.errstate(all="ignore"):
        norm, _, jac, _, seen = flight_norms(model, box, link.flight, link.target, link.inverse)
    values = (seen.flight_time, *seen.time_gradient, *seen.velocity_gradient, *jac[0], *jac[1])
    return norm, dict(zip(_HULLS, values, strict=True))


def _cover_norms(model, link, radii):
    """Bound of |C' DF C^-1| over the ellipse |C (z - z*)| <= r for each radius r (inf where the proof
    fails), and the hulls of :data:`_HULLS` over it: ``(rho, hulls)``, hulls a dict of (lo, hi) arrays.

    The ellipse is covered by the link's z-boxes scaled by r (:func:`unit_cover`, the covering proven
    by :func:`cover_covers`); a box whose image under C (an interval hull) misses the disk |y| <= r
    is dropped, one whose bound is not below the link's threshold (or on which a condition fails) is
    cut in four, down to COVER_DEPTH levels.  A radius fails when a box still fails at the last
    level, when a failing box's midpoint fails by itself (no subdivision can help), or when one level
    needs more than COVER_MAX_BOXES boxes.  All radii are evaluated as one batch of boxes; each
    radius's result depends on its own boxes only.  The hulls are taken over the accepted boxes,
    whose union covers the ellipse.
    """
    count = radii.size
    unit = link.cover
    owner = np.repeat(np.arange(count), unit[0].size)
    scale = radii[owner]
    lo0, hi0, lo1, hi1 = (np.tile(edge, count) * scale for edge in unit)
    cmat = iv.points(link.shape)
    mid0 = mid1 = np.empty(0)
    mid_owner = np.empty(0, dtype=np.int64)
    rho = np.zeros(count)
    hulls = {name: (np.full(count, math.inf), np.full(count, -math.inf)) for name in _HULLS}
    failed = ~cover_covers(link.shape, link.columns, radii)
    radius_sq = iv.sqr(iv.point(radii))[1]
    for depth in range(COVER_DEPTH + 1):
        # Drop boxes whose image hull misses the disk (a lower bound of |y|^2 above an upper bound of r^2).
        y0, y1 = iv.matvec(cmat, ((lo0, hi0), (lo1, hi1)))
        near0 = np.where(y0[0] * y0[1] > 0, np.minimum(np.abs(y0[0]), np.abs(y0[1])), 0.0)
        near1 = np.where(y1[0] * y1[1] > 0, np.minimum(np.abs(y1[0]), np.abs(y1[1])), 0.0)
        nearest_sq = iv.add(iv.sqr(iv.point(near0)), iv.sqr(iv.point(near1)))[0]
        keep = (nearest_sq <= radius_sq[owner]) & ~failed[owner]
        failed |= np.bincount(owner[keep], minlength=count) > COVER_MAX_BOXES
        keep &= ~failed[owner]
        lo0, hi0, lo1, hi1, owner = lo0[keep], hi0[keep], lo1[keep], hi1[keep], owner[keep]
        boxes = owner.size
        if boxes + mid_owner.size == 0:
            break
        norm, values = _box_norm(model, link, (np.concatenate([lo0, mid0]), np.concatenate([hi0, mid0])),
                                 (np.concatenate([lo1, mid1]), np.concatenate([hi1, mid1])))
        failed[mid_owner[~(norm[boxes:] < link.threshold)]] = True  # a failing box's midpoint fails
        norm = norm[:boxes]
        good = norm < link.threshold
        np.maximum.at(rho, owner[good], norm[good])
        for name, (low, high) in values.items():
            np.minimum.at(hulls[name][0], owner[good], low[:boxes][good])
            np.maximum.at(hulls[name][1], owner[good], high[:boxes][good])
        bad = ~good & ~failed[owner]
        if depth == COVER_DEPTH:
            failed[owner[bad]] = True
            break
        lo0, hi0, lo1, hi1, owner = lo0[bad], hi0[bad], lo1[bad], hi1[bad], owner[bad]
        mid0, mid1, mid_owner = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), owner
        lo0, hi0, lo1, hi1 = (np.concatenate(parts) for parts in (
            (lo0, mid0, lo0, mid0), (mid0, hi0, mid0, hi0), (lo1, lo1, mid1, mid1), (mid1, mid1, hi1, hi1)))
        owner = np.tile(owner, 4)
    return np.where(failed, math.inf, rho), hulls


def _within(time, low, high, period):
    """Proof that every flight time in the interval ``time`` [s] lies strictly inside (low, high) periods."""
    low = iv.mul(iv.point(np.asarray(low, dtype=np.float64)), iv.point(period))
    high = iv.mul(iv.point(np.asarray(high, dtype=np.float64)), iv.point(period))
    return (time[0] > low[1]) & (time[1] < high[0])


def _row_times(row, matrix):
    """An interval row vector times a 2x2 interval matrix."""
    return tuple(iv.add(iv.mul(row[0], matrix[0][c]), iv.mul(row[1], matrix[1][c])) for c in range(2))


def _entry(matrix, index):
    """Element ``index`` (over the batch of radii) of an interval matrix, as a matrix of scalar intervals."""
    return tuple(tuple((float(entry[0][index]), float(entry[1][index])) for entry in row) for row in matrix)


def _combination_bound(target, rows, first):
    """Upper bound q of |target . d| / max_j |rows_j . d| over all d, for one scalar-interval row ``target``
    and the interval rows of the stacked lag-2 matrices (``first``: the 2x2 first of them, regular).

    Floats choose the dual of the 2-D linear programme: the pair of rows (a, b) with ``target``'s
    midpoint = x_a rows_a + x_b rows_b at least |x_a| + |x_b|.  Then, in interval arithmetic,
    ``target = x_a rows_a + x_b rows_b + R`` with R an interval row, and
    ``|target . d| <= (|x_a| + |x_b|) max_j |rows_j . d| + |R first^-1|_1 |first . d|``.
    """
    centre = [float(iv.midpoint(entry)) for entry in target]
    middles = [[float(iv.midpoint(entry)) for entry in row] for row in rows]
    best = None
    for a, b in itertools.combinations(range(len(rows)), 2):
        (p, q), (r, t) = middles[a], middles[b]  # solve x_a (p, q) + x_b (r, t) = centre (Cramer)
        det = p * t - r * q
        if not abs(det) > 1e-12 * max(abs(p), abs(q), abs(r), abs(t)) ** 2:
            continue
        xa, xb = (centre[0] * t - r * centre[1]) / det, (p * centre[1] - centre[0] * q) / det
        if best is None or abs(xa) + abs(xb) < best[0]:
            best = (abs(xa) + abs(xb), a, b, xa, xb)
    if best is None:
        return math.inf
    _, a, b, xa, xb = best
    residual = tuple(iv.sub(iv.sub(target[c], iv.scale(xa, rows[a][c])), iv.scale(xb, rows[b][c])) for c in range(2))
    (f00, f01), (f10, f11) = first
    det = iv.sub(iv.mul(f00, f11), iv.mul(f01, f10))
    if not (det[0] > 0.0 or det[1] < 0.0):
        return math.inf
    inverse = ((iv.div(f11, det), iv.div((-f01[1], -f01[0]), det)), (iv.div((-f10[1], -f10[0]), det), iv.div(f00, det)))
    through = _row_times(residual, inverse)
    magnitude = [max(abs(entry[0]), abs(entry[1])) for entry in through]
    return float(iv.up(iv.up(iv.up(abs(xa) + abs(xb)) + magnitude[0]) + magnitude[1]))


def _lag_matrices(model, link, hull):
    """Interval matrices of the lag-1 and lag-2 deviations' gradients, G1 and G2, and the flight Jacobian J
    from hulls of one flight's quantities over a convex set holding z and F(z) (:func:`agreement_bounds`)."""
    e, xi, g = model.e, model.period, model.g
    jac = ((hull["j00"], hull["j01"]), (hull["j10"], hull["j11"]))
    time_grad = (hull["time_s"], hull["time_w"])
    velocity_grad = (hull["velocity_s"], hull["velocity_w"])
    # The impact's own pre-impact velocity from its post-impact state: v = ((1 + e) u(s) - w) / e.
    before_grad = (iv.div(iv.mul(model.one_plus_e, iv.point(model.table[link.flight[0]][4])), iv.point(e)),
                   iv.div(iv.point(-1.0), iv.point(e)))
    time_scale, velocity_scale = iv.point(xi), iv.mul(iv.point(g), iv.point(xi))
    second_time = _row_times(time_grad, jac)  # d(flight time of F(z)) / dz
    second_velocity = _row_times(velocity_grad, jac)
    lag1 = (tuple(iv.div(entry, time_scale) for entry in second_time),
            tuple(iv.div(iv.sub(second_velocity[c], velocity_grad[c]), velocity_scale) for c in range(2)))
    lag2 = (tuple(iv.div(iv.add(time_grad[c], second_time[c]), time_scale) for c in range(2)),
            tuple(iv.div(iv.sub(second_velocity[c], before_grad[c]), velocity_scale) for c in range(2)))
    return lag1, lag2, jac


def _inverse_interval(matrix):
    """Interval enclosure of the inverses of a 2x2 interval matrix and whether every member is regular."""
    (a, b), (c, d) = matrix
    det = iv.sub(iv.mul(a, d), iv.mul(b, c))
    regular = (det[0] > 0.0) | (det[1] < 0.0)
    inverse = ((iv.div(d, det), iv.div((-b[1], -b[0]), det)), (iv.div((-c[1], -c[0]), det), iv.div(a, det)))
    return inverse, regular


def agreement_bounds(model, links, hulls, k, radii, rho, defect):
    """Proof that MODEL.md section 4, where it decides, decides the region's orbit: ``(proven, q)`` arrays.

    Section 4 tests lag 1, then lag 2, after every impact.  The kernel lets a region decide at impact
    n0 only when the lag-2 pair of n0 failed (streak 0, :func:`kernels.simulate.classify_ball`), so a
    later lag-2 decision at n needs passing pairs at n-3 .. n > n0, and those at n-2, n-1, n compare
    impacts after n0: functions of states in the chain's ellipses, which trap the ball.  With hulls of
    each flight's quantities over its ellipse E_i (:func:`_cover_norms`):

    * l = 1 (P_1^k): every flight time is within k +- 1/4 periods (a passing lag-1 pair has this k
      and a passing lag-2 pair 2k).  The lag-1 and lag-2 deviations D1(p), D2(p) (MODEL.md 4's scaled
      differences of impact p) are functions of the post-impact state z of impact p - 2 that vanish at
      the fixed point z_f in E; by the mean value theorem D2(z) = G2 (z - z_f) with G2 in an interval
      matrix over E.  If it is regular, a passing pair |D2| < tol puts z within
      eps = |C G2^-1|_1 tol of z_f, so z_{n-4}, z_{n-3}, z_{n-2} lie in the small ellipse N of radius
      eps + |C (z* - z_f)| around the float centre z* (|C (z* - z_f)| <= defect / (1 - rho)).  Over
      (the box hull of) N, with d = z_{n-4} - z_f, D2(n-2), D2(n-1), D2(n) = B0 d, B1 d, B2 d and
      D1(n-1), D1(n) = T1 d, T2 d, in interval products of G1, G2 and the flight Jacobian J.  If every
      row of T1 and T2 is bounded by q max_j |B_j d| with q < 1 (:func:`_combination_bound`), the
      three passing lag-2 pairs make the lag-1 pairs of n-1 and n pass: lag 1, tested first, decides
      P_1^k at n or before, with the phase of :func:`kernels.simulate.orbit_label`, as the region does.
      (Near a flip bifurcation, an eigenvalue near -1, no such q exists, and section 4 really does
      see P_2^2k first: the proof fails, the region is not used and section 4 decides.)
    * l = 2 (P_2^k): no flight time is within ``tol`` of a whole number of periods, so no lag-1 pair
      passes; two consecutive flights last k +- 1/2 periods, so every passing lag-2 pair has this k.

    q <= 1 - RHO_MARGIN leaves room for the float simulation's rounding (1e-13 of a period against
    tol = 1e-5).  Other l: not proven.
    """
    xi, tol = model.period, model.tolerance
    count = hulls[0]["time"][0].size
    if len(links) == 2:
        proven = np.ones(count, dtype=bool)
        for hull in hulls:
            time = hull["time"]
            whole = np.floor(time[0] / xi)
            proven &= _within(time, whole + tol, whole + 1.0 - tol, xi) & (time[0] > 0.0)
        proven &= _within(iv.add(hulls[0]["time"], hulls[1]["time"]), k - 0.5, k + 0.5, xi)
        return proven, np.where(proven, 0.0, math.inf)
    if len(links) != 1:
        return np.zeros(count, dtype=bool), np.full(count, math.inf)
    link, hull = links[0], hulls[0]
    proven = np.isfinite(hull["time"][0]) & _within(hull["time"], k - 0.25, k + 0.25, xi)
    # Over E: a passing lag-2 pair puts the state within eps of the fixed point; then over the smaller
    # ellipse N of radius eps (+ the fixed point's offset), which holds the segments of the mean value
    # theorem, the same argument gives a smaller eps.
    offset = iv.up(defect / iv.down(1.0 - rho))
    small = np.where(proven & (rho < 1.0), radii, 0.0)
    near, ok = hull, proven.copy()
    for _ in range(_AGREEMENT_ROUNDS):
        _, lag2, _ = _lag_matrices(model, link, near)
        inverse, regular = _inverse_interval(lag2)
        through = iv.matmul(iv.points(link.shape), inverse)
        rows = [iv.up(np.maximum(np.abs(row[0][0]), np.abs(row[0][1])) + np.maximum(np.abs(row[1][0]), np.abs(row[1][1])))
                for row in through]
        eps = iv.up(iv.up(np.sqrt(iv.up(iv.up(rows[0] * rows[0]) + iv.up(rows[1] * rows[1])))) * tol)  # |.|_inf->2
        ok &= regular & np.isfinite(eps)
        small = np.where(ok, np.minimum(small, iv.up(eps + offset)), 0.0)
        # The box hull of N = |C (z - z*)| <= small: |dz_i| <= small |row i of C^-1|_2.
        half = [iv.up(small * iv.up(np.sqrt(iv.add(iv.sqr(row[0]), iv.sqr(row[1]))[1]))) for row in link.inverse]
        near_norm, near = _box_norm(model, link, (-half[0], half[0]), (-half[1], half[1]))
        ok &= np.isfinite(near_norm)  # every condition of the flight holds on the box
    proven &= ok & (small < radii)
    lag1, lag2, jac = _lag_matrices(model, link, near)
    b1 = iv.matmul(lag2, jac)
    stacked = (lag2, b1, iv.matmul(b1, jac))
    t1 = iv.matmul(lag1, jac)
    targets = (t1, iv.matmul(t1, jac))
    q = np.full(count, math.inf)
    for index in np.flatnonzero(proven & ok):
        rows = [row for matrix in stacked for row in _entry(matrix, index)]
        q[index] = max(_combination_bound(row, rows, _entry(lag2, index))
                       for matrix in targets for row in _entry(matrix, index))
    return proven & (q <= 1.0 - RHO_MARGIN), q


def prove(model, links, radii, k):
    """Prove the regions of the given radii (one array); return ``(proven, rho, defect, q)`` arrays.

    Flight i is proven on E_i with r_0 = r and r_{i+1} = rho_i r_i + defect_i (rounded up), so that it
    maps E_i into E_{i+1} (mean value inequality on the convex E_i); the region is proven when the last
    flight lands back in it, r_l <= r, the return map's Lipschitz bound rho = prod rho_i in the C-norm
    is at most 1 - RHO_MARGIN, and section 4 agrees with it (:func:`agreement_bounds`, bound q).
    ``defect`` bounds |C (F(z*) - z*)| (D_{i+1} = rho_i D_i + defect_i).
    """
    radii = np.asarray(radii, dtype=np.float64)
    alive = radii > 0.0
    radius, rho, defect = radii.copy(), np.ones(radii.size), np.zeros(radii.size)
    hulls = []
    for link in links:
        step = np.full(radii.size, math.inf)
        hull = {name: (np.full(radii.size, math.inf), np.full(radii.size, -math.inf)) for name in _HULLS}
        if np.any(alive):
            step[alive], found = _cover_norms(model, link, radius[alive])
            for name, (low, high) in found.items():
                hull[name][0][alive], hull[name][1][alive] = low, high
        hulls.append(hull)
        alive &= np.isfinite(step)
        with np.errstate(all="ignore"):
            radius = np.where(alive, iv.up(iv.up(step * radius) + link.defect), 0.0)
            defect = iv.up(iv.up(step * defect) + link.defect)
            rho = iv.up(rho * step)
    with np.errstate(all="ignore"):
        agrees, q = agreement_bounds(model, links, hulls, k, radii, rho, defect)
    proven = alive & (radius <= radii) & (rho <= 1.0 - RHO_MARGIN) & agrees
    return proven, rho, defect, q


def proof_shape(model, flights, center):
    """C: the real eigenbasis of the Jacobian at the center (in units of xi and g xi), inverted."""
    _, jac, _ = return_map(model, (iv.point(np.array([center[0]])), iv.point(np.array([center[1]]))), flights)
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


def _plausible(model, links, radii):
    """Which radii might be provable: at float samples on each E_i's boundary circle every link's norm is
    below its threshold and the chained radii close (a guess from points, no proof; it only rules out
    radii that the proof, which bounds the norm over every box, would reject anyway)."""
    angles = np.linspace(0.0, 2.0 * math.pi, _SAMPLES, endpoint=False)
    radius, product = radii.copy(), np.ones(radii.size)
    plausible = np.ones(radii.size, dtype=bool)
    for link in links:
        inverse = np.array(_float_inverse(link.shape))
        y = np.stack([np.outer(radius, np.cos(angles)).ravel(), np.outer(radius, np.sin(angles)).ravel()])
        dz = inverse @ y
        norm = _box_norm(model, link, iv.point(dz[0]), iv.point(dz[1]))[0].reshape(radii.size, _SAMPLES).max(axis=1)
        plausible &= norm < link.threshold
        norm = np.where(plausible, norm, 0.0)
        product *= norm
        radius = norm * radius + link.defect
    return plausible & (product < 1.0 - RHO_MARGIN) & (radius <= radii)


def _certify_point(model, name, l, k, impact, s, w):
    failed = Certificate(name, l, k, impact, s, w, ((0.0, 0.0), (0.0, 0.0)), 0.0, math.nan, math.nan, FAILED)
    try:
        flights = itinerary(model, s, w, l)
        shape = proof_shape(model, flights, (s, w))
        links = chain(model, flights, (s, w), shape)
    except (ProofFailure, ZeroDivisionError, ValueError):
        return failed
    # Proofs, _BATCH rungs of the ladder at a time, from the largest plausible rung down; then _REFINE
    # radii between the largest proven rung and the next one up, in one batch.
    ladder = np.array(_LADDER)
    plausible = np.flatnonzero(_plausible(model, links, ladder))
    top = int(plausible[-1]) if plausible.size else -1
    radius, proof, best = 0.0, None, -1
    while top >= 0 and proof is None:
        rungs = ladder[max(top - _BATCH + 1, 0):top + 1]
        proven, rho, defect, q = prove(model, links, rungs, k)
        if np.any(proven):
            index = int(np.flatnonzero(proven)[-1])
            radius, best = float(rungs[index]), top - rungs.size + 1 + index
            proof = (float(rho[index]), float(defect[index]), float(q[index]))
        top -= _BATCH
    if proof is None:
        return failed._replace(shape=shape)
    if best + 1 < ladder.size:
        fine = radius * (ladder[best + 1] / radius) ** (np.arange(1, _REFINE + 1) / (_REFINE + 1))
        fine = fine[_plausible(model, links, fine)]  # the samples rule out what the proof would reject anyway
    if best + 1 < ladder.size and fine.size:
        proven, rho, defect, q = prove(model, links, fine, k)
        if np.any(proven):
            index = int(np.flatnonzero(proven)[-1])
            radius, proof = float(fine[index]), (float(rho[index]), float(defect[index]), float(q[index]))
    return Certificate(name, l, k, impact, s, w, shape, radius, proof[0], proof[1], PROVEN, proof[2])


def fixed_points(catalogue, model):
    """(name, l, k, impact, s*, w*) of every stable fixed point of the catalogue, one per shared fixed point."""
    points, seen = [], set()
    for info in catalogue:
        family = orbit_family(info.code)  # P12A/P12B and P13A/B/C share their fixed point
        if not info.stable or family in seen:
            continue
        seen.add(family)
        for impact in range(info.l):
            s = float(info.impact_times[impact])
            x, paddle_v, _ = model.trajectory.state(s)
            w = bounce(model.e, float(info.impact_velocities[impact]), paddle_v)
            points.append((family, info.l, info.k, impact, s, w))
    return points


def prove_certificates(params=None, settings=None):
    """Prove the certificates of the stable orbits of :func:`kernels.orbit_catalogue` at ``params`` (MODEL.md 9).

    Uncached (:func:`orbit_certificates` is the cached entry point).

    Returns:
        tuple of :class:`Certificate`, one per fixed point (P21 has two); status PROVEN or FAILED.
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    model = ProofModel(params, settings)
    catalogue = orbit_catalogue(params, settings)
    return tuple(_certify_point(model, *point) for point in fixed_points(catalogue, model))


# Certificates proven (or loaded by the pipeline's caches, :func:`remember_certificates`) in this process,
# keyed by (parameters, settings with the classification dropped: it does not change a proof).
_KNOWN: dict = {}
_KNOWN_LOCK = threading.Lock()  # guards the two dicts; a proof runs under its key's own lock
_KEY_LOCKS: dict = {}  # tile threads and the template step ask at once: one proof per key


def _known_key(params, settings):
    return params, tuple(settings.kernel_args())


def known_certificates(params, settings):
    """The certificates this process already holds for (params, settings), or None."""
    return _KNOWN.get(_known_key(params, settings))


def remember_certificates(params, settings, certificates):
    """Hold ``certificates`` (from :func:`prove_certificates` at the same arguments, e.g. read from a cache) here."""
    certificates = tuple(certificates)
    if not all(isinstance(cert, Certificate) for cert in certificates):
        raise BasinAtlasError(f"certificates={certificates!r} must be kernels.Certificate values")
    with _KNOWN_LOCK:
        _KNOWN[_known_key(params, settings)] = certificates


def forget_certificates(params, settings):
    """Drop what this process holds for (params, settings), as a fresh process starts; returns it (or None)."""
    with _KNOWN_LOCK:
        return _KNOWN.pop(_known_key(params, settings), None)


def orbit_certificates(params=None, settings=None):
    """Certificates of the stable orbits at ``params`` (MODEL.md 9), proven once per process and arguments.

    Returns:
        tuple of :class:`Certificate`, one per fixed point (P21 has two); status PROVEN or FAILED.

    >>> [c.orbit for c in orbit_certificates() if c.status == PROVEN][:3]
    ['P11', 'P12', 'P13']
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    # Checked at entry: anything else fails later as an AttributeError or an unhashable cache key.
    check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
    check_instance("settings", settings, SimulationSettings, "a kernels.SimulationSettings")
    key = _known_key(params, settings)
    with _KNOWN_LOCK:
        lock = _KEY_LOCKS.setdefault(key, threading.Lock())
    with lock:
        if key not in _KNOWN:
            certificates = prove_certificates(params, settings)
            with _KNOWN_LOCK:
                _KNOWN.setdefault(key, certificates)
        return _KNOWN[key]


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
    model = ProofModel(params, settings)
    center = (float(certificate.center_time), float(certificate.center_velocity))
    shape = tuple(tuple(float(value) for value in row) for row in certificate.shape)
    try:
        flights = itinerary(model, *center, int(certificate.l))
        links = chain(model, flights, center, shape)
        proven, rho, _, _ = prove(model, links, np.array([float(certificate.radius)]), int(certificate.k))
    except (ProofFailure, ZeroDivisionError, ValueError):
        return False
    return bool(proven[0]) and float(rho[0]) <= 1.0 - RHO_MARGIN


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


_NO_REGIONS = np.empty((0, REGION_COLUMNS))
_NO_REGIONS.setflags(write=False)


@functools.lru_cache(maxsize=64)
def certified_regions(params, settings):
    """The read-only kernel rows (:func:`kernel_regions`) of the proven regions for ``settings.classification``.

    Zero rows for "model"; for "certified" the certificates of :func:`orbit_certificates`, proven
    once per (parameters, settings) and shared by every tile of a build.
    """
    if settings.classification != "certified":
        return _NO_REGIONS
    regions = kernel_regions(orbit_certificates(params, settings), StabilizingDesign(params))
    regions.setflags(write=False)
    return regions
