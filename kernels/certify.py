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
"""

import functools
import math
from typing import NamedTuple

import numpy as np

from . import interval as iv
from .catalogue import orbit_catalogue
from .certificate import FAILED, PROVEN, Certificate
from .designs import StabilizingDesign
from .errors import BasinAtlasError
from .interval_map import ProofFailure, ProofModel, flight_enclosure, itinerary, require, return_map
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
#: Radius search (scaled units): a ladder of radii (ratio 10^(1/4)); float samples (_SAMPLES per circle)
#: rule out the rungs that cannot be proven, proofs run _BATCH rungs at a time from the largest plausible
#: one down, then _REFINE radii between the largest proven rung and the next, in one batch.
_LADDER = tuple(float(r) for r in np.geomspace(1e-6, 1.0, 25))
_SAMPLES = 32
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
    threshold: float  # a box of the cover whose norm bound is not below it is cut in four
    defect: float  # proven bound of |C' (F(z*) - z')|
    cover: tuple  # z-boxes (offsets from z*) covering the ellipse of radius 1: (lo0, hi0, lo1, hi1)


def unit_cover(shape):
    """Axis-aligned z-boxes (offsets from z*) that cover the ellipse |C dz| <= 1, with a margin of one box.

    A box is 1 / (COVER_SQUARES max(|C00|, |C10|)) wide in s and 1 / (COVER_SQUARES max(|C01|, |C11|)) in
    w, so its image under C spans at most 2 / COVER_SQUARES in each y-coordinate, however thin and
    tilted the ellipse is in z (a y-square's box hull in z would be cond(C) times larger).  Column by
    column, the rows span the ellipse's w-range over the column (float, widened by one box each side:
    far more than any rounding); boxes scaled by r cover the ellipse of radius r.
    """
    (c00, c01), (c10, c11) = shape
    inverse = _float_inverse(shape)
    width_s = 1.0 / (COVER_SQUARES * max(abs(c00), abs(c10)))
    width_w = 1.0 / (COVER_SQUARES * max(abs(c01), abs(c11)))
    columns = math.ceil(math.hypot(*inverse[0]) / width_s) + 1
    require(columns * (2.0 * math.hypot(*inverse[1]) / width_w + 4.0) <= _UNIT_COVER_MAX)  # e.g. a forged shape
    a01, a11 = c00 * c01 + c10 * c11, c01 * c01 + c11 * c11
    det = (c00 * c11 - c01 * c10) ** 2
    lo0, hi0, lo1, hi1 = [], [], [], []
    for column in range(-columns, columns):
        s0, s1 = column * width_s, (column + 1) * width_s
        nearest = 0.0 if s0 <= 0.0 <= s1 else min(s0 * s0, s1 * s1)
        half = math.sqrt(max(a11 - det * nearest, 0.0)) / a11
        centers = (-a01 * s0 / a11, -a01 * s1 / a11)
        first = math.floor((min(centers) - half) / width_w) - 1
        last = math.ceil((max(centers) + half) / width_w) + 1
        rows = np.arange(first, last)
        lo0.append(np.full(rows.size, s0))
        hi0.append(np.full(rows.size, s1))
        lo1.append(rows * width_w)
        hi1.append((rows + 1) * width_w)
    return tuple(np.concatenate(part) for part in (lo0, hi0, lo1, hi1))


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
    require(math.isfinite(product) and 0.0 < product < 1.0)
    links = []
    for i, flight in enumerate(flights):
        target, target_shape = centers[(i + 1) % count], iv.points(shapes[(i + 1) % count])
        image = images[i]
        y = iv.matvec(target_shape, (iv.sub(image[0], iv.point(target[0])), iv.sub(image[1], iv.point(target[1]))))
        defect = float(iv.up(np.sqrt(iv.add(iv.sqr(y[0]), iv.sqr(y[1]))[1]))[0])
        # The product of the thresholds is 1: the centre's norms, each scaled by the same factor.
        threshold = 1.0 if count == 1 else norms[i] / product ** (1.0 / count)
        links.append(_Link(flight, centers[i], shapes[i], _inverse(shapes[i]), target_shape, threshold, defect,
                           unit_cover(shapes[i])))
    return tuple(links)


def _box_norm(model, link, d0, d1):
    """Bound of |C' DF C^-1| over the z-boxes z* + (d0, d1); inf where a condition of the proof fails."""
    box = (iv.add(iv.point(link.center[0]), d0), iv.add(iv.point(link.center[1]), d1))
    with np.errstate(all="ignore"):
        _, jac, ok = flight_enclosure(model, box, link.flight)
        norm = iv.spectral_norm_bound(iv.matmul(iv.matmul(link.target_shape, jac), link.inverse))
    return np.where(ok & np.isfinite(norm), norm, math.inf)


def _cover_norms(model, link, radii):
    """Bound of |C' DF C^-1| over the ellipse |C (z - z*)| <= r for each radius r; inf where the proof fails.

    The ellipse is covered by the link's z-boxes scaled by r (:func:`unit_cover`); a box whose image
    under C (an interval hull) misses the disk |y| <= r is dropped, one whose bound is not below the
    link's threshold (or on which a condition fails) is cut in four, down to COVER_DEPTH levels.  A
    radius fails when a box still fails at the last level, when a failing box's midpoint fails by
    itself (no subdivision can help), or when one level needs more than COVER_MAX_BOXES boxes.  All
    radii are evaluated as one batch of boxes; each radius's result depends on its own boxes only.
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
    failed = np.zeros(count, dtype=bool)
    for depth in range(COVER_DEPTH + 1):
        # Drop boxes whose image hull misses the disk; keep those only rounding would drop.
        y0, y1 = iv.matvec(cmat, ((lo0, hi0), (lo1, hi1)))
        near0 = np.where(y0[0] * y0[1] > 0, np.minimum(np.abs(y0[0]), np.abs(y0[1])), 0.0)
        near1 = np.where(y1[0] * y1[1] > 0, np.minimum(np.abs(y1[0]), np.abs(y1[1])), 0.0)
        r = radii[owner]
        keep = (near0 * near0 + near1 * near1 <= r * r * (1.0 + 1e-9)) & ~failed[owner]
        failed |= np.bincount(owner[keep], minlength=count) > COVER_MAX_BOXES
        keep &= ~failed[owner]
        lo0, hi0, lo1, hi1, owner = lo0[keep], hi0[keep], lo1[keep], hi1[keep], owner[keep]
        boxes = owner.size
        if boxes + mid_owner.size == 0:
            break
        norm = _box_norm(model, link, (np.concatenate([lo0, mid0]), np.concatenate([hi0, mid0])),
                         (np.concatenate([lo1, mid1]), np.concatenate([hi1, mid1])))
        failed[mid_owner[~(norm[boxes:] < link.threshold)]] = True  # a failing box's midpoint fails
        norm = norm[:boxes]
        good = norm < link.threshold
        np.maximum.at(rho, owner[good], norm[good])
        bad = ~good & ~failed[owner]
        if depth == COVER_DEPTH:
            failed[owner[bad]] = True
            break
        lo0, hi0, lo1, hi1, owner = lo0[bad], hi0[bad], lo1[bad], hi1[bad], owner[bad]
        mid0, mid1, mid_owner = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), owner
        lo0, hi0, lo1, hi1 = (np.concatenate(parts) for parts in (
            (lo0, mid0, lo0, mid0), (mid0, hi0, mid0, hi0), (lo1, lo1, mid1, mid1), (mid1, mid1, hi1, hi1)))
        owner = np.tile(owner, 4)
    return np.where(failed, math.inf, rho)


def prove(model, links, radii):
    """Prove the regions of the given radii (one array); return ``(proven, rho, defect)`` arrays.

    Flight i is proven on E_i with r_0 = r and r_{i+1} = rho_i r_i + defect_i (rounded up), so that it
    maps E_i into E_{i+1} (mean value inequality on the convex E_i); the region is proven when the last
    flight lands back in it, r_l <= r, and the return map's Lipschitz bound rho = prod rho_i in the
    C-norm is below 1.  ``defect`` bounds |C (F(z*) - z*)| (D_{i+1} = rho_i D_i + defect_i).
    """
    radii = np.asarray(radii, dtype=np.float64)
    alive = radii > 0.0
    radius, rho, defect = radii.copy(), np.ones(radii.size), np.zeros(radii.size)
    for link in links:
        step = np.full(radii.size, math.inf)
        if np.any(alive):
            step[alive] = _cover_norms(model, link, radius[alive])
        alive &= np.isfinite(step)
        with np.errstate(all="ignore"):
            radius = np.where(alive, iv.up(iv.up(step * radius) + link.defect), 0.0)
            defect = iv.up(iv.up(step * defect) + link.defect)
            rho = iv.up(rho * step)
    proven = alive & (radius <= radii) & (rho < 1.0)
    return proven, rho, defect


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
        norm = _box_norm(model, link, iv.point(dz[0]), iv.point(dz[1])).reshape(radii.size, _SAMPLES).max(axis=1)
        plausible &= norm < link.threshold
        norm = np.where(plausible, norm, 0.0)
        product *= norm
        radius = norm * radius + link.defect
    return plausible & (product < 1.0) & (radius <= radii)


def _certify_point(model, name, l, k, impact, s, w):
    try:
        flights = itinerary(model, s, w, l)
        shape = proof_shape(model, flights, (s, w))
        links = chain(model, flights, (s, w), shape)
    except (ProofFailure, ZeroDivisionError, ValueError):
        return Certificate(name, l, k, impact, s, w, ((0.0, 0.0), (0.0, 0.0)), 0.0, math.nan, math.nan, FAILED)
    # Proofs, _BATCH rungs of the ladder at a time, from the largest plausible rung down; then _REFINE
    # radii between the largest proven rung and the next one up, in one batch.
    ladder = np.array(_LADDER)
    plausible = np.flatnonzero(_plausible(model, links, ladder))
    top = int(plausible[-1]) if plausible.size else -1
    radius, proof, best = 0.0, None, -1
    while top >= 0 and proof is None:
        rungs = ladder[max(top - _BATCH + 1, 0):top + 1]
        proven, rho, defect = prove(model, links, rungs)
        if np.any(proven):
            index = int(np.flatnonzero(proven)[-1])
            radius, proof, best = float(rungs[index]), (float(rho[index]), float(defect[index])), top - rungs.size + 1 + index
        top -= _BATCH
    if proof is None:
        return Certificate(name, l, k, impact, s, w, shape, 0.0, math.nan, math.nan, FAILED)
    if best + 1 < ladder.size:
        fine = radius * (ladder[best + 1] / radius) ** (np.arange(1, _REFINE + 1) / (_REFINE + 1))
        proven, rho, defect = prove(model, links, fine)
        if np.any(proven):
            index = int(np.flatnonzero(proven)[-1])
            radius, proof = float(fine[index]), (float(rho[index]), float(defect[index]))
    return Certificate(name, l, k, impact, s, w, shape, radius, proof[0], proof[1], PROVEN)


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
    model = ProofModel(params, settings)
    catalogue = orbit_catalogue(params, settings)
    return tuple(_certify_point(model, *point) for point in fixed_points(catalogue, model))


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
        proven, rho, _ = prove(model, links, np.array([float(certificate.radius)]))
    except (ProofFailure, ZeroDivisionError, ValueError):
        return False
    return bool(proven[0]) and float(rho[0]) < 1.0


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
