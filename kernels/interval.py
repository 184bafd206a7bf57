"""Closed intervals of floats with outward rounding, for proofs (:mod:`kernels.certify`).

An interval is a tuple ``(lo, hi)`` of floats with ``lo <= hi``.  Every operation computes its
bounds in round-to-nearest and widens each one by one ulp with :func:`math.nextafter`, so the
result contains the exact real result for every pair of reals in the operands: IEEE arithmetic
(``+ - * /`` and ``math.sqrt``) is correctly rounded, so the exact value lies within half an ulp
of the computed one.  Plain Python floats, no numba: a proof runs once, before the tiles.
"""

import math

_INF = math.inf


def down(x):
    """The float below ``x`` (one ulp), the lower bound of an exact result rounded to ``x``."""
    return math.nextafter(x, -_INF)


def up(x):
    """The float above ``x`` (one ulp)."""
    return math.nextafter(x, _INF)


def point(x):
    """The degenerate interval ``[x, x]`` of a float (exact)."""
    return (x, x)


_next = math.nextafter


def add(a, b):
    return (_next(a[0] + b[0], -_INF), _next(a[1] + b[1], _INF))


def sub(a, b):
    return (_next(a[0] - b[1], -_INF), _next(a[1] - b[0], _INF))


def neg(a):
    return (-a[1], -a[0])


def mul(a, b):
    a0, a1 = a
    b0, b1 = b
    if a0 >= 0.0 and b0 >= 0.0:
        return (_next(a0 * b0, -_INF), _next(a1 * b1, _INF))
    p = (a0 * b0, a0 * b1, a1 * b0, a1 * b1)
    return (_next(min(p), -_INF), _next(max(p), _INF))


def scale(c, a):
    """``c * a`` for a float ``c`` (exact as given)."""
    if c >= 0:
        return (_next(c * a[0], -_INF), _next(c * a[1], _INF))
    return (_next(c * a[1], -_INF), _next(c * a[0], _INF))


def sqr(a):
    lo, hi = a
    if lo >= 0:
        return (down(lo * lo), up(hi * hi))
    if hi <= 0:
        return (down(hi * hi), up(lo * lo))
    return (0.0, up(max(lo * lo, hi * hi)))


def div(a, b):
    """``a / b``; raises ZeroDivisionError when ``b`` contains 0 (a proof then fails)."""
    if b[0] <= 0.0 <= b[1]:
        raise ZeroDivisionError("interval divisor contains 0")
    q = (a[0] / b[0], a[0] / b[1], a[1] / b[0], a[1] / b[1])
    return (down(min(q)), up(max(q)))


def sqrt(a):
    """``sqrt(a)``; raises ValueError when ``a`` has negative members."""
    if a[0] < 0.0:
        raise ValueError("sqrt of an interval with negative members")
    return (max(0.0, down(math.sqrt(a[0]))), up(math.sqrt(a[1])))


def hull(a, b):
    return (min(a[0], b[0]), max(a[1], b[1]))


def width(a):
    return a[1] - a[0]


def midpoint(a):
    return 0.5 * (a[0] + a[1])


def matmul(a, b):
    """Product of two 2x2 interval matrices (nested tuples, row major)."""
    return tuple(
        tuple(add(mul(a[i][0], b[0][j]), mul(a[i][1], b[1][j])) for j in range(2)) for i in range(2)
    )


def matvec(a, x):
    """2x2 interval matrix times interval 2-vector."""
    return tuple(add(mul(a[i][0], x[0]), mul(a[i][1], x[1])) for i in range(2))


def points(matrix):
    """A float 2x2 matrix as a degenerate interval matrix."""
    return tuple(tuple(point(float(value)) for value in row) for row in matrix)


def spectral_norm_bound(b):
    """An upper bound of the largest singular value over every real 2x2 matrix in the interval matrix ``b``.

    ``|B| <= |mid B| + |B - mid B|_F``: linear in the widths.  (The closed form below alone is not:
    near a scaled rotation, where both singular values meet, its square root turns a width eps
    into an error of order sqrt(eps).)
    """
    mid = tuple(tuple(midpoint(entry) for entry in row) for row in b)
    radius = 0.0
    for row, mrow in zip(b, mid, strict=True):
        for entry, m in zip(row, mrow, strict=True):
            r = up(max(up(entry[1] - m), up(m - entry[0])))
            radius = up(radius + up(r * r))
    return up(_closed_form_norm(points(mid)) + up(math.sqrt(radius)))


def _closed_form_norm(b):
    """An upper bound of the largest singular value over every real 2x2 matrix in the interval matrix ``b``.

    For a 2x2 matrix with squared Frobenius norm F and determinant D, sigma_max^2 =
    (F + sqrt(F^2 - 4 D^2)) / 2, increasing in F and decreasing in D^2: take F's upper and D^2's
    lower bound.
    """
    frobenius = add(add(sqr(b[0][0]), sqr(b[0][1])), add(sqr(b[1][0]), sqr(b[1][1])))
    det = sub(mul(b[0][0], b[1][1]), mul(b[0][1], b[1][0]))
    det_sq_lo = sqr(det)[0]
    f_hi = frobenius[1]
    # F^2 - 4 D^2 >= 0 for every real matrix; rounding may push the bound slightly negative.
    disc = sub(sqr(point(f_hi)), scale(4.0, point(det_sq_lo)))
    root = math.sqrt(max(disc[1], 0.0))
    return up(math.sqrt(up(up(f_hi + up(root)) * 0.5)))
