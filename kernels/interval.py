"""Closed intervals of floats with outward rounding, for proofs (:mod:`kernels.certify`).

An interval is a tuple ``(lo, hi)`` of floats, or of equal-shape float64 arrays (a batch of
intervals, one per element: the prover evaluates a whole cover of boxes at once).  Every operation
computes its bounds in round-to-nearest and widens each by at least one ulp, so the result contains
the exact real result for all reals in the operands: IEEE ``+ - * /`` and ``sqrt`` are correctly
rounded, so the exact value lies within half an ulp of the computed one.

The widening is ``x +- (|x| 2^-52 + 2^-1074)`` rather than ``nextafter``: numpy's ``nextafter`` costs
about 27 ns an element against 7 ns for these four vectorized operations, and the rounding was two
thirds of the prover's time.  It is at least one ulp: ``ulp(x) <= |x| 2^-52`` is a float (a power of
two times a float), ``2^-1074`` is the subnormal spacing, and round-to-nearest is monotonic, so the
sum lands at or beyond the neighbouring float (see :func:`up`).  No numba: a proof runs once per
parameter point (and is cached by the pipeline), before the tiles.

Division by an interval that contains 0 and the square root of negative members give the whole
line ``(-inf, inf)`` (or NaN): callers test their preconditions (a divisor of one sign) and any
comparison with such a result fails.
"""

import math

import numpy as np

_INF = math.inf
_ULP = 2.0**-52  # ulp(x) <= |x| 2^-52 for every normal x (the spacing of floats in x's binade)
_TINY = 2.0**-1074  # the spacing of subnormals: the ulp of 0 and of every |x| < 2^-1021


def down(x):
    """A float at or below the float(s) below ``x``: the lower bound of an exact result rounded to ``x``.

    ``x - (|x| 2^-52 + 2^-1074)``: the step is at least ``ulp(x)`` (exact product, or a subnormal
    rounded to nearest, still a multiple of 2^-1074 that is at least the ulp), so the difference
    rounds to ``x``'s lower neighbour or below.  ``-inf`` stays ``-inf``; ``+inf`` gives NaN, which
    fails every comparison of the proof.
    """
    return x - (np.abs(x) * _ULP + _TINY)


def up(x):
    """A float at or above the float(s) above ``x`` (see :func:`down`); ``+inf`` stays, ``-inf`` gives NaN."""
    return x + (np.abs(x) * _ULP + _TINY)


def point(x):
    """The degenerate interval ``[x, x]`` (exact)."""
    return (x, x)


def add(a, b):
    return (down(a[0] + b[0]), up(a[1] + b[1]))


def sub(a, b):
    return (down(a[0] - b[1]), up(a[1] - b[0]))


def mul(a, b):
    p, q, r, s = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    return (down(np.minimum(np.minimum(p, q), np.minimum(r, s))), up(np.maximum(np.maximum(p, q), np.maximum(r, s))))


def scale(c, a):
    """``c * a`` for a float ``c`` (exact as given)."""
    if c >= 0:
        return (down(c * a[0]), up(c * a[1]))
    return (down(c * a[1]), up(c * a[0]))


def sqr(a):
    lo, hi = a
    low_sq, high_sq = lo * lo, hi * hi
    smallest = np.where(lo >= 0, low_sq, np.where(hi <= 0, high_sq, 0.0))
    return (np.maximum(down(smallest), 0.0), up(np.maximum(low_sq, high_sq)))


def div(a, b):
    """``a / b``; the whole line where ``b`` contains 0."""
    zero = (b[0] <= 0.0) & (b[1] >= 0.0)
    b0, b1 = np.where(zero, 1.0, b[0]), np.where(zero, 1.0, b[1])
    p, q, r, s = a[0] / b0, a[0] / b1, a[1] / b0, a[1] / b1
    lo = down(np.minimum(np.minimum(p, q), np.minimum(r, s)))
    hi = up(np.maximum(np.maximum(p, q), np.maximum(r, s)))
    return (np.where(zero, -_INF, lo), np.where(zero, _INF, hi))


def sqrt(a):
    """``sqrt(a)``; NaN where ``a`` has negative members."""
    negative = a[0] < 0.0
    lo = np.sqrt(np.where(negative, 0.0, a[0]))
    hi = np.sqrt(np.maximum(a[1], 0.0))
    return (np.where(negative, np.nan, np.maximum(down(lo), 0.0)), up(hi))


def midpoint(a):
    return 0.5 * (a[0] + a[1])


def matmul(a, b):
    """Product of two 2x2 interval matrices (nested tuples, row major)."""
    return tuple(tuple(add(mul(a[i][0], b[0][j]), mul(a[i][1], b[1][j])) for j in range(2)) for i in range(2))


def matvec(a, x):
    """2x2 interval matrix times interval 2-vector."""
    return tuple(add(mul(a[i][0], x[0]), mul(a[i][1], x[1])) for i in range(2))


def points(matrix):
    """A float 2x2 matrix as a degenerate interval matrix."""
    return tuple(tuple(point(float(value)) for value in row) for row in matrix)


def spectral_norm_bound(b):
    """An upper bound of the largest singular value over every real 2x2 matrix in the interval matrix ``b``.

    ``|B| <= |mid B| + |B - mid B|_F``: linear in the widths.  (The closed form of
    :func:`_closed_form_norm` alone is not: near a scaled rotation, where both singular values
    meet, its square root turns a width eps into an error of order sqrt(eps).)
    """
    mid = tuple(tuple(midpoint(entry) for entry in row) for row in b)
    radius = 0.0
    for row, mrow in zip(b, mid, strict=True):
        for entry, m in zip(row, mrow, strict=True):
            r = up(np.maximum(up(entry[1] - m), up(m - entry[0])))
            radius = up(radius + up(r * r))
    return up(_closed_form_norm(tuple(tuple(point(m) for m in row) for row in mid)) + up(np.sqrt(radius)))


def _closed_form_norm(b):
    """sigma_max of a 2x2 matrix from F = |B|_F^2 and D = det B: sigma_max^2 = (F + sqrt(F^2 - 4 D^2)) / 2.

    Increasing in F and decreasing in D^2: an upper bound from F's upper and D^2's lower bound.
    """
    frobenius = add(add(sqr(b[0][0]), sqr(b[0][1])), add(sqr(b[1][0]), sqr(b[1][1])))
    det_sq_lo = sqr(sub(mul(b[0][0], b[1][1]), mul(b[0][1], b[1][0])))[0]
    f_hi = frobenius[1]
    disc = sub(sqr(point(f_hi)), scale(4.0, point(det_sq_lo)))
    root = np.sqrt(np.maximum(disc[1], 0.0))  # F^2 - 4 D^2 >= 0 for real matrices
    return up(np.sqrt(up(up(f_hi + up(root)) * 0.5)))
