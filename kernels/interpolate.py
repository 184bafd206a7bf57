"""Interpolation classifiers over one 2-D label slice of the atlas (MODEL.md section 6, thesis 3.2).

One module for one set of rules: the five classifiers and the basin margin share the cell and
membership conventions below (RA membership is a margin radius of 1; MARGIN reads the margin).

Every kernel works on one int8 slice ``labels[ix, iv]`` (codes of MODEL.md section 4) on the
uniform grid ``x = x0 + ix*dx`` [m], ``v = v0 + iv*dv`` [m/s], passed as one tuple
``grid = (x0, dx, v0, dv)`` (floats, spacings > 0), and a boolean lookup table
``member[code + 1]`` (length 129, codes -1..127; see :func:`membership_table`) that says which
codes count as the orbit being asked about.  They import numpy, numba and math only; names
and units become arrays at the boundary (``atlas/query.py``).

Conventions shared by all methods
---------------------------------
* **Cell of a state u.** The four grid points of the cell containing u; a state on the last
  grid line belongs to the last cell.  Corners are numbered ``00 = (ix, iv)``,
  ``10 = (ix+1, iv)``, ``01 = (ix, iv+1)``, ``11 = (ix+1, iv+1)``.
* **Weights** W = 1/||u - v||, plain Euclidean distance over (x [m], v [m/s]) as the thesis
  does (3.8).  The units mix, so a distance of 0.01 "is" 1 cm or 1 cm/s.
* **Exactly on a grid point** (within :data:`SNAP_TOLERANCE` of a cell width in both axes, which
  absorbs the rounding between ``linspace`` coordinates and ``x0 + i*dx``): that point's label
  decides, for every method, and no weight is ever infinite.  OUTSIDE there means unknown.  For
  ``margin`` the point is accepted when its own margin is >= max(radius, 1), its distance to the
  basin's edge, so radius 0 and 1 give the label and larger radii stay robust.
* **Unknown**, never membership: off the grid, NaN or infinite, or any of the four corners
  OUTSIDE (code -1).  RA also needs its whole 4x4 neighbourhood on the grid with no OUTSIDE.

The methods (``method_id``)
---------------------------
* ``NNA`` (0): the label of the nearest corner.  Ties go to the first corner in the order
  00, 10, 01, 11.
* ``WAA`` (1): A(u) = sum of W over member corners / sum of W; member iff A(u) > alpha (strict,
  as MODEL.md says, so alpha = 1 accepts nothing; when all four corners are members A is exactly
  1.0, so every alpha < 1 accepts).
* ``CA`` (2), the reading chosen where MODEL.md and the thesis leave it open.  Two corners are
  *adjacent* when they share a cell edge (00-10, 00-01, 10-11, 01-11); the diagonals 00-11 and
  10-01 are not.  With S the member corners:

  - (i) all four in S: member.
  - (ii) S is one connected component of 2 or 3 corners (an edge pair, or three corners,
    which always form a connected "L"): member iff the distance from u to the *nearest* corner
    of S is < d (formula (ii) of the thesis: min over the stable points; the "bar of thickness
    d" is the union of discs of radius d around them).  Putting the three-corner case here,
    not in (iii), keeps CA monotone: adding a member corner to an edge pair never shrinks the
    accepted region.
  - (iii) otherwise, S is one corner or a diagonal pair (two components): member iff the
    distance from u to *every* corner of S is < d (formula (iii): the max).
  - S empty: not a member.
* ``RA`` (3): member iff all 16 points of the 4x4 neighbourhood (the cell's corners and the
  ring of twelve around them) are members.
* ``MARGIN`` (4), radius r >= 0: member iff the minimum :func:`basin_margin` over the cell's
  four corners is >= r + 1.  Relation to RA: a corner has margin >= 2 exactly when its 3x3
  neighbourhood is on the grid and in the basin, and the union of the four corners' 3x3
  neighbourhoods is the 4x4 block; so **RA membership == (min corner margin >= 2) == margin with
  radius 1**.  The unknown flags differ: margin says "not a member" (not unknown) where only the
  outer ring of the 4x4 block leaves the grid or touches OUTSIDE.

``predict`` considers the orbit codes 1..7 (P11, P12A, P12B, P13A, P13B, P13C, P21) as separate
orbits and returns the code a method accepts, or -1.  NNA, RA and MARGIN can accept at most one
code.  WAA and CA can accept two (WAA only when alpha < 0.5); then WAA returns the code with the
highest A(u) and CA the code whose nearest member corner is closest to u, ties to the lower code.
"""

import math

import numpy as np

from ._numba import jit
from .errors import BasinAtlasError
from .params import check_int, short_repr

#: Method ids of the kernels.
NNA = 0
WAA = 1
CA = 2
RA = 3
MARGIN = 4
#: method name (lower case) -> id.
METHOD_IDS = {"nna": NNA, "waa": WAA, "ca": CA, "ra": RA, "margin": MARGIN}

#: Results of :func:`classify_one`.
UNKNOWN = -1
NOT_MEMBER = 0
MEMBER = 1

#: A state closer than this fraction of a cell width (in both axes) to a grid point is on it.
SNAP_TOLERANCE = 1e-9

#: Length of a membership table: codes -1 (OUTSIDE) .. 127 (every int8 code), indexed by code + 1.
#: MODEL.md 4's codes end at 10 (TOO_HIGH); an [excitation] atlas's own orbits also use 11..127 (MODEL.md 10).
MEMBER_TABLE_SIZE = 129

#: The orbit codes ``predict`` chooses from: P11 .. P21 (MODEL.md section 4), and an [excitation]
#: atlas's catalogue codes 1..7 and FIRST_CATALOGUE_CODE..127 (MODEL.md 10; 8, 9, 10 keep their meaning).
FIRST_ORBIT_CODE = 1
LAST_ORBIT_CODE = 7
FIRST_CATALOGUE_CODE = 11

#: Largest margin an int8 array can hold; :func:`basin_margin` saturates at or below it.
MAX_MARGIN = 127

_OUTSIDE = -1


def membership_table(codes):
    """The boolean table ``member[code + 1]`` (length 129) that is True exactly for ``codes``.

    >>> membership_table((4, 5, 6)).nonzero()[0] - 1
    array([4, 5, 6])
    """
    table = np.zeros(MEMBER_TABLE_SIZE, dtype=np.bool_)
    if isinstance(codes, (str, bytes)) or not isinstance(codes, (list, tuple, set, frozenset, range, np.ndarray)):
        raise BasinAtlasError(f"codes={short_repr(codes)} is not a collection of label codes (got "
                              f"{type(codes).__name__}); give e.g. (4, 5, 6)")
    for code in np.asarray(list(codes), dtype=object).ravel():
        if isinstance(code, (bool, np.bool_)) or not isinstance(code, (int, np.integer)) or \
                not FIRST_ORBIT_CODE - 1 <= code <= MEMBER_TABLE_SIZE - 2:
            raise BasinAtlasError(f"codes contains {code!r}; valid member codes are 0..127 (OUTSIDE, -1, never counts)")
        table[code + 1] = True
    return table


# ----------------------------------------------------------------------------------------------
# Shared pieces; LLVM inlines them.  (numba's IR-level inline="always" miscompiled the batch
# loop here (numba 0.68): a state on a grid line landed in the wrong cell, so it is not used.)


@jit
def _axis(origin, spacing, count, value):
    """(cell index, fraction in [0, 1]) of ``value`` on one axis; index -1 off the axis or NaN."""
    position = (value - origin) / spacing
    # Written so that NaN fails the test; the tolerance lets a linspace end point on the grid.
    if count < 2 or not (position >= -SNAP_TOLERANCE and position <= (count - 1) + SNAP_TOLERANCE):
        return -1, 0.0
    if position < 0.0:
        position = 0.0
    index = int(position)
    if index > count - 2:
        index = count - 2  # the last grid line belongs to the last cell
    fraction = position - index
    if fraction > 1.0:
        fraction = 1.0
    return index, fraction


@jit
def _snapped_corner(fraction):
    """0 or 1 when ``fraction`` sits on the cell's lower or upper grid line, else -1."""
    if fraction <= SNAP_TOLERANCE:
        return 0
    if fraction >= 1.0 - SNAP_TOLERANCE:
        return 1
    return -1


@jit
def _squared_distances(tx, tv, dx, dv):
    """Squared physical distances from u (cell fractions tx, tv) to the corners 00, 10, 01, 11."""
    near_x = (tx * dx) ** 2
    far_x = ((1.0 - tx) * dx) ** 2
    near_v = (tv * dv) ** 2
    far_v = ((1.0 - tv) * dv) ** 2
    return near_x + near_v, far_x + near_v, near_x + far_v, far_x + far_v


@jit
def _distances(tx, tv, dx, dv):
    """Physical distances from u to the corners 00, 10, 01, 11 (u strictly off the corners)."""
    r00, r10, r01, r11 = _squared_distances(tx, tv, dx, dv)
    return math.sqrt(r00), math.sqrt(r10), math.sqrt(r01), math.sqrt(r11)


@jit
def _nearest_corner(tx, tv, dx, dv):
    """Index 0..3 (order 00, 10, 01, 11) of the nearest corner; ties to the first."""
    r00, r10, r01, r11 = _squared_distances(tx, tv, dx, dv)
    best, nearest = 0, r00
    if r10 < nearest:
        best, nearest = 1, r10
    if r01 < nearest:
        best, nearest = 2, r01
    if r11 < nearest:
        best = 3
    return best


@jit
def _weighted_average(s00, s10, s01, s11, r00, r10, r01, r11):
    """A(u) of the WAA (3.11) for member flags s and distances r; exactly 1.0 when all are members."""
    w00 = 1.0 / r00
    w10 = 1.0 / r10
    w01 = 1.0 / r01
    w11 = 1.0 / r11
    member_weight = 0.0
    if s00:
        member_weight += w00
    if s10:
        member_weight += w10
    if s01:
        member_weight += w01
    if s11:
        member_weight += w11
    if s00 and s10 and s01 and s11:
        return 1.0
    return member_weight / (((w00 + w10) + w01) + w11)


@jit
def _connectivity_accepts(s00, s10, s01, s11, r00, r10, r01, r11, thickness):
    """The CA decision (cases i-iii of the module docstring) for member flags s and distances r."""
    count = int(s00) + int(s10) + int(s01) + int(s11)
    if count == 4:
        return True
    if count == 0:
        return False
    diagonal_pair = count == 2 and ((s00 and s11) or (s10 and s01))
    nearest = np.inf
    farthest = 0.0
    if s00:
        nearest = min(nearest, r00)
        farthest = max(farthest, r00)
    if s10:
        nearest = min(nearest, r10)
        farthest = max(farthest, r10)
    if s01:
        nearest = min(nearest, r01)
        farthest = max(farthest, r01)
    if s11:
        nearest = min(nearest, r11)
        farthest = max(farthest, r11)
    if count >= 2 and not diagonal_pair:
        return nearest < thickness  # case (ii): one connected component of 2 or 3 corners
    return farthest < thickness  # case (iii): a single corner or a diagonal pair


@jit
def _neighbourhood_on_grid(labels, ix, iv):
    """True when the 4x4 block around cell (ix, iv) is on the grid and holds no OUTSIDE."""
    nx, nv = labels.shape
    if ix < 1 or iv < 1 or ix + 2 > nx - 1 or iv + 2 > nv - 1:
        return False
    for i in range(ix - 1, ix + 3):
        for j in range(iv - 1, iv + 3):
            if labels[i, j] == _OUTSIDE:
                return False
    return True


# ----------------------------------------------------------------------------------------------
# Membership of one orbit.


@jit
def _classify(labels, member, margin, grid, x, v, method_id, alpha, thickness, radius):
    x0, dx, v0, dv = grid
    nx, nv = labels.shape
    ix, tx = _axis(x0, dx, nx, x)
    iv, tv = _axis(v0, dv, nv, v)
    if ix < 0 or iv < 0:
        return UNKNOWN
    corner_x = _snapped_corner(tx)
    corner_v = _snapped_corner(tv)
    if corner_x >= 0 and corner_v >= 0:
        point_x = ix + corner_x
        point_v = iv + corner_v
        code = labels[point_x, point_v]
        if code == _OUTSIDE:
            return UNKNOWN
        if method_id == MARGIN:
            return MEMBER if margin[point_x, point_v] >= max(radius, 1) else NOT_MEMBER
        return MEMBER if member[code + 1] else NOT_MEMBER

    l00 = labels[ix, iv]
    l10 = labels[ix + 1, iv]
    l01 = labels[ix, iv + 1]
    l11 = labels[ix + 1, iv + 1]
    if l00 == _OUTSIDE or l10 == _OUTSIDE or l01 == _OUTSIDE or l11 == _OUTSIDE:
        return UNKNOWN
    s00 = member[l00 + 1]
    s10 = member[l10 + 1]
    s01 = member[l01 + 1]
    s11 = member[l11 + 1]

    if method_id == NNA:
        nearest = _nearest_corner(tx, tv, dx, dv)
        if nearest == 0:
            accepted = s00
        elif nearest == 1:
            accepted = s10
        elif nearest == 2:
            accepted = s01
        else:
            accepted = s11
    elif method_id == WAA:
        r00, r10, r01, r11 = _distances(tx, tv, dx, dv)
        accepted = _weighted_average(s00, s10, s01, s11, r00, r10, r01, r11) > alpha
    elif method_id == CA:
        r00, r10, r01, r11 = _distances(tx, tv, dx, dv)
        accepted = _connectivity_accepts(s00, s10, s01, s11, r00, r10, r01, r11, thickness)
    elif method_id == RA:
        if not _neighbourhood_on_grid(labels, ix, iv):
            return UNKNOWN
        accepted = True
        for i in range(ix - 1, ix + 3):
            for j in range(iv - 1, iv + 3):
                if not member[labels[i, j] + 1]:
                    accepted = False
    else:  # MARGIN
        smallest = min(min(margin[ix, iv], margin[ix + 1, iv]), min(margin[ix, iv + 1], margin[ix + 1, iv + 1]))
        accepted = smallest >= radius + 1
    return MEMBER if accepted else NOT_MEMBER


@jit
def classify_one(labels, member, margin, grid, x, v, method_id, alpha, thickness, radius):
    """Membership of one state (x [m], v [m/s]): MEMBER (1), NOT_MEMBER (0) or UNKNOWN (-1).

    Args:
        labels: int8 (nx, nv) label slice, nx, nv >= 2.
        member: bool (129,) table ``member[code + 1]``; ``member[0]`` (OUTSIDE) must be False.
        margin: int8 (nx, nv) :func:`basin_margin` of ``member``, read by MARGIN only (any 2-D
            int8 array otherwise).
        grid: ``(x0 [m], dx [m], v0 [m/s], dv [m/s])``, the grid origin and spacings (> 0).
        method_id: NNA, WAA, CA, RA or MARGIN.
        alpha: WAA threshold in [0, 1].  thickness: CA's d (> 0, physical units).
        radius: MARGIN's radius in cells (>= 0).
    """
    return _classify(labels, member, margin, grid, x, v, method_id, alpha, thickness, radius)


@jit
def classify_batch(labels, member, margin, grid, xs, vs, method_id, alpha, thickness, radius, out_member, out_unknown):
    """:func:`classify_one` for every state ``(xs[k], vs[k])`` (1-D float64), into bool ``out_member``
    and ``out_unknown`` (same length).  ``out_member`` is never True where ``out_unknown`` is."""
    for k in range(xs.shape[0]):
        status = _classify(labels, member, margin, grid, xs[k], vs[k], method_id, alpha, thickness, radius)
        out_member[k] = status == MEMBER
        out_unknown[k] = status == UNKNOWN


# ----------------------------------------------------------------------------------------------
# Which orbit: MODEL.md section 4 codes.


@jit
def _is_orbit(code):
    return (code >= FIRST_ORBIT_CODE and code <= LAST_ORBIT_CODE) or code >= FIRST_CATALOGUE_CODE


@jit
def _predict(labels, label_margin, grid, x, v, method_id, alpha, thickness, radius):
    x0, dx, v0, dv = grid
    nx, nv = labels.shape
    ix, tx = _axis(x0, dx, nx, x)
    iv, tv = _axis(v0, dv, nv, v)
    if ix < 0 or iv < 0:
        return -1
    corner_x = _snapped_corner(tx)
    corner_v = _snapped_corner(tv)
    if corner_x >= 0 and corner_v >= 0:
        point_x = ix + corner_x
        point_v = iv + corner_v
        code = labels[point_x, point_v]
        if not _is_orbit(code):
            return -1
        if method_id == MARGIN and label_margin[point_x, point_v] < max(radius, 1):
            return -1
        return code

    l00 = labels[ix, iv]
    l10 = labels[ix + 1, iv]
    l01 = labels[ix, iv + 1]
    l11 = labels[ix + 1, iv + 1]
    if l00 == _OUTSIDE or l10 == _OUTSIDE or l01 == _OUTSIDE or l11 == _OUTSIDE:
        return -1

    if method_id == NNA:
        nearest = _nearest_corner(tx, tv, dx, dv)
        code = l00 if nearest == 0 else l10 if nearest == 1 else l01 if nearest == 2 else l11
        return code if _is_orbit(code) else -1

    if method_id == RA:
        if not _is_orbit(l00) or not _neighbourhood_on_grid(labels, ix, iv):
            return -1
        for i in range(ix - 1, ix + 3):
            for j in range(iv - 1, iv + 3):
                if labels[i, j] != l00:
                    return -1
        return l00

    if method_id == MARGIN:
        if not _is_orbit(l00) or l10 != l00 or l01 != l00 or l11 != l00:
            return -1
        smallest = min(
            min(label_margin[ix, iv], label_margin[ix + 1, iv]),
            min(label_margin[ix, iv + 1], label_margin[ix + 1, iv + 1]),
        )
        return l00 if smallest >= radius + 1 else -1

    # WAA and CA: score every orbit code present at the corners, keep the best accepted one.
    r00, r10, r01, r11 = _distances(tx, tv, dx, dv)
    best_code = -1
    best_score = -np.inf
    for candidate in (l00, l10, l01, l11):
        if not _is_orbit(candidate):
            continue
        s00 = l00 == candidate
        s10 = l10 == candidate
        s01 = l01 == candidate
        s11 = l11 == candidate
        if method_id == WAA:
            score = _weighted_average(s00, s10, s01, s11, r00, r10, r01, r11)
            accepted = score > alpha
        else:
            accepted = _connectivity_accepts(s00, s10, s01, s11, r00, r10, r01, r11, thickness)
            nearest = np.inf
            if s00:
                nearest = min(nearest, r00)
            if s10:
                nearest = min(nearest, r10)
            if s01:
                nearest = min(nearest, r01)
            if s11:
                nearest = min(nearest, r11)
            score = -nearest
        if accepted and (score > best_score or (score == best_score and candidate < best_code)):
            best_code = candidate
            best_score = score
    return best_code


@jit
def predict_one(labels, label_margin, grid, x, v, method_id, alpha, thickness, radius):
    """Orbit code (1..7) that the method accepts for one state (x [m], v [m/s]), or -1.

    -1 means no orbit is accepted, or the answer is unknown (see the module docstring).
    ``label_margin[ix, iv]`` is, for a point labelled with an orbit code c, its margin in the
    basin of c (the sum over the seven orbits of their :func:`basin_margin` arrays); it is read
    by MARGIN only.  The other arguments are those of :func:`classify_one`.
    """
    return _predict(labels, label_margin, grid, x, v, method_id, alpha, thickness, radius)


@jit
def predict_batch(labels, label_margin, grid, xs, vs, method_id, alpha, thickness, radius, out_code):
    """:func:`predict_one` for every state ``(xs[k], vs[k])`` (1-D float64) into int8 ``out_code``."""
    for k in range(xs.shape[0]):
        out_code[k] = _predict(labels, label_margin, grid, xs[k], vs[k], method_id, alpha, thickness, radius)


# ----------------------------------------------------------------------------------------------
# Robust margin.


@jit
def basin_margin_into(labels, member, limit, out):
    """Fill int8 ``out`` (nx, nv) with :func:`basin_margin`; ``1 <= limit <= 127``.

    Two raster passes of the exact chessboard (L-infinity) distance transform (Rosenfeld &
    Pfaltz 1966): O(nx*nv).  A neighbour off the grid is the virtual ring, distance 0.
    """
    nx, nv = labels.shape
    distance = np.empty((nx, nv), dtype=np.int32)
    for i in range(nx):
        for j in range(nv):
            if not member[labels[i, j] + 1]:
                distance[i, j] = 0
                continue
            if i == 0 or j == 0 or j == nv - 1:
                distance[i, j] = 1
                continue
            nearest = min(min(distance[i - 1, j - 1], distance[i - 1, j]), min(distance[i - 1, j + 1], distance[i, j - 1]))
            distance[i, j] = nearest + 1
    for i in range(nx - 1, -1, -1):
        for j in range(nv - 1, -1, -1):
            if distance[i, j] <= 1:
                continue
            if i == nx - 1 or j == nv - 1:
                distance[i, j] = 1
                continue
            nearest = min(min(distance[i + 1, j + 1], distance[i + 1, j]), min(distance[i + 1, j - 1], distance[i, j + 1]))
            if nearest + 1 < distance[i, j]:
                distance[i, j] = nearest + 1
    for i in range(nx):
        for j in range(nv):
            out[i, j] = min(distance[i, j], limit)


@jit
def own_basin_margin_into(labels, limit, out):
    """Fill int8 ``out`` (nx, nv) with each point's margin in the basin of its own label, saturating at ``limit``.

    The Chebyshev distance, in cells, to the nearest grid point with a *different* label (the
    virtual ring counts as different). For a point labelled c it equals ``basin_margin`` of the
    one-code basin {c} there, and that basin's margin is 0 at every other point, so one pass of
    the two-pass raster transform gives the margins of every orbit at once (:func:`orbit_margins`):
    a neighbour with another label plays the part of a non-member (distance 0). Distances are
    capped at ``limit`` while they propagate (a capped value only ever feeds ``min(.., limit)``),
    so they fit ``out`` itself.
    """
    nx, nv = labels.shape
    for i in range(nx):
        for j in range(nv):
            if i == 0 or j == 0 or j == nv - 1:
                out[i, j] = 1
                continue
            code = labels[i, j]
            nearest = min(
                min(out[i - 1, j - 1] if labels[i - 1, j - 1] == code else 0,
                    out[i - 1, j] if labels[i - 1, j] == code else 0),
                min(out[i - 1, j + 1] if labels[i - 1, j + 1] == code else 0,
                    out[i, j - 1] if labels[i, j - 1] == code else 0),
            )
            out[i, j] = min(nearest + 1, limit)
    for i in range(nx - 1, -1, -1):
        for j in range(nv - 1, -1, -1):
            if out[i, j] <= 1:
                continue
            if i == nx - 1 or j == nv - 1:
                out[i, j] = 1
                continue
            code = labels[i, j]
            nearest = min(
                min(out[i + 1, j + 1] if labels[i + 1, j + 1] == code else 0,
                    out[i + 1, j] if labels[i + 1, j] == code else 0),
                min(out[i + 1, j - 1] if labels[i + 1, j - 1] == code else 0,
                    out[i, j + 1] if labels[i, j + 1] == code else 0),
            )
            if nearest + 1 < out[i, j]:
                out[i, j] = nearest + 1


@jit
def orbit_margin_into(labels, own, code, out):
    """Fill int8 ``out`` with ``own`` where ``labels == code``, else 0: the margin of the basin {code}."""
    nx, nv = labels.shape
    for i in range(nx):
        for j in range(nv):
            out[i, j] = own[i, j] if labels[i, j] == code else 0


def _margin_labels(labels) -> np.ndarray:
    """``labels`` as a contiguous 2-D int8 array, or one clear error."""
    try:
        labels = np.ascontiguousarray(labels)
    except (TypeError, ValueError) as error:  # ragged nested lists
        raise BasinAtlasError(f"labels={short_repr(labels)} is not an array ({error}); give a 2-D int8 array") from None
    if labels.ndim != 2 or labels.dtype != np.int8:
        raise BasinAtlasError(f"labels must be a 2-D int8 array; got dtype {labels.dtype} and shape {labels.shape}")
    return labels


def _margin_limit(limit) -> int:
    """``limit`` as an int in [1, 127] (int8 saturation), or one clear error."""
    if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or not 1 <= limit <= MAX_MARGIN:
        raise BasinAtlasError(f"limit={limit!r} is not valid; expected an integer in [1, {MAX_MARGIN}] (int8 saturation)")
    return int(limit)


def own_basin_margin(labels, limit=MAX_MARGIN):
    """Each point's margin in the basin of its own label: int8 (nx, nv); see :func:`own_basin_margin_into`.

    ``np.where(labels == c, own_basin_margin(labels), 0)`` (:func:`orbit_margin_into`) is
    ``basin_margin`` of the basin {c}.

    Args:
        labels: int8 (nx, nv) label slice.
        limit: saturation, an integer in [1, 127].
    """
    labels, limit = _margin_labels(labels), _margin_limit(limit)
    out = np.empty(labels.shape, dtype=np.int8)
    own_basin_margin_into(labels, limit, out)
    return out


def own_basin_margin_in_bands(labels, limit=MAX_MARGIN, bands=2, mapper=map):
    """:func:`own_basin_margin` computed as ``bands`` row bands, each on its own window: equal to it (tested).

    A margin saturates at ``limit``, so a point's value depends only on labels within ``limit``
    rows of it: each band is computed on a window reaching ``limit`` rows past it on either side,
    where the window's cut edge (taken as the grid's edge) is more than ``limit`` rows from every
    kept point. ``mapper`` (``map``, or a thread pool's ``map``: the kernel releases the GIL) runs
    the bands, so a large slice's margin uses several cores.
    """
    labels, limit = _margin_labels(labels), _margin_limit(limit)
    nx = labels.shape[0]
    bands = check_int("bands", bands, 1, 4096)
    if not callable(mapper):
        raise BasinAtlasError(f"mapper={short_repr(mapper)} is not callable; give map or a thread pool's map")
    bands = max(1, min(bands, nx // (2 * limit)))
    if bands == 1:
        return own_basin_margin(labels, limit)
    edges = [nx * k // bands for k in range(bands + 1)]

    def band(k):
        start, stop = edges[k], edges[k + 1]
        low, high = max(0, start - limit), min(nx, stop + limit)
        return own_basin_margin(labels[low:high], limit)[start - low:stop - low]

    return np.concatenate(list(mapper(band, range(bands))))


def orbit_margins(labels, codes, limit=MAX_MARGIN):
    """``basin_margin`` of each one-code basin {c} for c in ``codes``, stacked: int8 (len(codes), nx, nv).

    Equal to ``np.stack([basin_margin(labels, membership_table((c,)), limit) for c in codes])``
    (tested), from one raster pass (:func:`own_basin_margin`) instead of one per code.

    Args:
        labels: int8 (nx, nv) label slice.
        codes: label codes (the orbits' codes, 1..7).
        limit: saturation, an integer in [1, 127].
    """
    labels, limit = _margin_labels(labels), _margin_limit(limit)
    table = membership_table(codes)  # checks every code
    codes = [int(code) for code in np.asarray(list(codes), dtype=object).ravel()]
    if len(codes) > int(table.sum()):
        raise BasinAtlasError(f"codes={short_repr(codes)} repeats a code; give each orbit's code once")
    own = own_basin_margin(labels, limit)
    out = np.empty((len(codes), *labels.shape), dtype=np.int8)
    for position, code in enumerate(codes):
        orbit_margin_into(labels, own, np.int8(code), out[position])
    return out


def basin_margin(labels, member, limit=MAX_MARGIN):
    """Per grid point, the distance in cells to the basin's edge: int8 array (nx, nv).

    The Chebyshev (L-infinity) distance, in cells, from each grid point to the nearest grid point
    *not* in the basin (``member[code + 1]`` False), where the virtual ring just outside the grid
    counts as not in the basin; 0 for points not in the basin; saturating at ``limit``.  So a
    basin point on the grid's edge has margin 1, and margin >= k means the (2k-1) x (2k-1) square
    around the point lies on the grid and in the basin.  RA membership of a cell equals
    "min margin of its four corners >= 2" (see the module docstring).

    Args:
        labels: int8 (nx, nv) label slice.
        member: bool (129,) table ``member[code + 1]``, see :func:`membership_table`.
        limit: saturation, an integer in [1, 127].

    >>> labels = np.ones((5, 5), dtype=np.int8)
    >>> basin_margin(labels, membership_table((1,)))[:, 2]
    array([1, 2, 3, 2, 1], dtype=int8)
    """
    labels = _margin_labels(labels)
    try:
        member = np.asarray(member)
    except (TypeError, ValueError):  # a ragged list
        member = np.asarray(None)  # refused below, naming member
    if member.shape != (MEMBER_TABLE_SIZE,) or member.dtype != np.bool_:
        raise BasinAtlasError(
            f"member must be a bool table of length {MEMBER_TABLE_SIZE} (codes -1..127); "
            f"got dtype {member.dtype} and shape {member.shape}; build one with membership_table(codes)"
        )
    limit = _margin_limit(limit)
    out = np.empty(labels.shape, dtype=np.int8)
    basin_margin_into(labels, member, limit, out)
    return out
