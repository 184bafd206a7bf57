"""Tests of kernels/interpolate.py: the thesis's interpolation classifiers (3.2) and the margin.

The kernels are compared with slow, obviously-correct pure-Python references written here
(graph components by search for CA, brute force for the margin), with hand-computed values for
the situations of thesis Fig. 3.5 (WAA) and Fig. 3.6 (CA), and with hypothesis properties.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from basin_atlas.kernels.interpolate import (
    CA,
    MARGIN,
    METHOD_IDS,
    NNA,
    RA,
    SNAP_TOLERANCE,
    WAA,
    basin_margin,
    classify_batch,
    classify_one,
    membership_table,
    predict_batch,
    predict_one,
)

ALL_METHODS = (NNA, WAA, CA, RA, MARGIN)
PROPERTY = settings(max_examples=80, deadline=None)


class Grid:
    """A label slice on a uniform grid, with linspace coordinates as the atlas stores them."""

    def __init__(self, labels, x=(0.0, 1.0), v=(0.0, 1.0)):
        self.labels = np.ascontiguousarray(labels, dtype=np.int8)
        nx, nv = self.labels.shape
        self.x = np.linspace(x[0], x[1], nx)
        self.v = np.linspace(v[0], v[1], nv)
        self.x0, self.dx = self.x[0], (self.x[-1] - self.x[0]) / (nx - 1)
        self.v0, self.dv = self.v[0], (self.v[-1] - self.v[0]) / (nv - 1)
        self.grid = (float(self.x0), float(self.dx), float(self.v0), float(self.dv))  # the kernels' grid tuple

    def classify(self, member, xs, vs, method, alpha=0.85, d=0.3, radius=1):
        """(member, unknown) bool arrays of the batch kernel."""
        xs = np.atleast_1d(np.asarray(xs, dtype=np.float64))
        vs = np.atleast_1d(np.asarray(vs, dtype=np.float64))
        margin = basin_margin(self.labels, member)
        out_member = np.empty(xs.size, dtype=np.bool_)
        out_unknown = np.empty(xs.size, dtype=np.bool_)
        classify_batch(self.labels, member, margin, self.grid, xs, vs, method, alpha, d, radius, out_member, out_unknown)
        return out_member, out_unknown

    def predict(self, xs, vs, method, alpha=0.85, d=0.3, radius=1):
        xs = np.atleast_1d(np.asarray(xs, dtype=np.float64))
        vs = np.atleast_1d(np.asarray(vs, dtype=np.float64))
        label_margin = sum(basin_margin(self.labels, membership_table((code,))) for code in range(1, 8))
        out = np.empty(xs.size, dtype=np.int8)
        predict_batch(self.labels, label_margin.astype(np.int8), self.grid, xs, vs, method, alpha, d, radius, out)
        return out


def one_cell(stable_corners, dx=1.0, dv=1.0):
    """A 2x2 grid (one cell [0, dx] x [0, dv]) whose corners named in ``stable_corners`` are P11 (1),
    the others UNRESOLVED (0).  Corner names: "00" = (x0, v0), "10" = (x0 + dx, v0), "01", "11"."""
    labels = np.zeros((2, 2), dtype=np.int8)
    for name in stable_corners:
        labels[int(name[0]), int(name[1])] = 1
    return Grid(labels, x=(0.0, dx), v=(0.0, dv))


P11_ONLY = membership_table((1,))


def accepts(grid, x, v, method, **options):
    member, unknown = grid.classify(P11_ONLY, [x], [v], method, **options)
    assert not unknown[0]
    return bool(member[0])


# ------------------------------------------------------------------------------------------------
# Slow references.


def reference_margin(labels, member):
    """Brute force: Chebyshev distance to the nearest non-basin point, the ring around the grid included."""
    inside = member[labels.astype(np.int64) + 1]
    padded = np.zeros((inside.shape[0] + 2, inside.shape[1] + 2), dtype=bool)
    padded[1:-1, 1:-1] = inside
    background = np.argwhere(~padded)
    result = np.zeros(inside.shape, dtype=np.int64)
    for i, j in np.argwhere(inside):
        result[i, j] = np.max(np.abs(background - (i + 1, j + 1)), axis=1).min()
    return result


def reference_classify(grid, member, x, v, method, alpha, d, radius):
    """Pure-Python classifier of MODEL.md section 6 with the documented conventions: 1, 0 or -1 (unknown)."""
    labels = grid.labels
    nx, nv = labels.shape
    if not (math.isfinite(x) and math.isfinite(v)):
        return -1
    fx = (x - grid.x0) / grid.dx
    fv = (v - grid.v0) / grid.dv
    tolerance = SNAP_TOLERANCE
    if not (-tolerance <= fx <= nx - 1 + tolerance and -tolerance <= fv <= nv - 1 + tolerance):
        return -1
    fx = min(max(fx, 0.0), nx - 1.0)
    fv = min(max(fv, 0.0), nv - 1.0)
    ix = min(int(math.floor(fx)), nx - 2)
    iv = min(int(math.floor(fv)), nv - 2)
    corners = [(ix, iv), (ix + 1, iv), (ix, iv + 1), (ix + 1, iv + 1)]
    in_basin = lambda point: bool(member[labels[point] + 1])  # noqa: E731
    for corner in corners:  # exactly on a grid point: its label decides
        if abs(fx - corner[0]) <= tolerance and abs(fv - corner[1]) <= tolerance:
            if labels[corner] == -1:
                return -1
            if method == MARGIN:
                return int(reference_margin(labels, member)[corner] >= max(radius, 1))
            return int(in_basin(corner))
    if any(labels[c] == -1 for c in corners):
        return -1
    distance = [math.hypot((fx - i) * grid.dx, (fv - j) * grid.dv) for i, j in corners]
    stable = [in_basin(c) for c in corners]
    if method == NNA:
        return int(stable[distance.index(min(distance))])
    if method == WAA:
        weights = [1.0 / r for r in distance]
        # Strict, as MODEL.md 6 says: A(u) is exactly 1.0 when all four are members, so alpha = 1 accepts nothing.
        average = 1.0 if all(stable) else sum(w for w, s in zip(weights, stable) if s) / sum(weights)
        return int(average > alpha)
    if method == CA:
        if all(stable):
            return 1
        members = [k for k in range(4) if stable[k]]
        if not members:
            return 0
        # Components of the stable corners in the 4-cycle 00-10-11-01-00, by search.
        edges = {(0, 1), (0, 2), (1, 3), (2, 3)}
        seen, frontier = {members[0]}, [members[0]]
        while frontier:
            k = frontier.pop()
            for j in members:
                if j not in seen and (min(k, j), max(k, j)) in edges:
                    seen.add(j)
                    frontier.append(j)
        connected = len(seen) == len(members)
        if len(members) >= 2 and connected:
            return int(min(distance[k] for k in members) < d)
        return int(max(distance[k] for k in members) < d)
    block = [(i, j) for i in range(ix - 1, ix + 3) for j in range(iv - 1, iv + 3)]
    if method == RA:
        if ix < 1 or iv < 1 or ix + 2 >= nx or iv + 2 >= nv or any(labels[p] == -1 for p in block):
            return -1
        return int(all(in_basin(p) for p in block))
    margin = reference_margin(labels, member)
    return int(min(margin[c] for c in corners) >= radius + 1)


# ------------------------------------------------------------------------------------------------
# Strategies.

label_grids = st.tuples(st.integers(2, 9), st.integers(2, 9), st.integers(0, 2**32 - 1)).map(
    lambda args: np.random.default_rng(args[2]).choice(
        np.array([-1, 0, 1, 1, 1, 2, 4, 5, 7, 9], dtype=np.int8), size=args[:2]
    )
)
member_tables = st.sets(st.integers(0, 10), max_size=4).map(lambda codes: membership_table(sorted(codes)))
methods = st.sampled_from(ALL_METHODS)


def scattered_states(grid, seed, count=40):
    """States over and around the grid: interior, on grid lines and points, off the grid, NaN."""
    rng = np.random.default_rng(seed)
    span_x = grid.x[-1] - grid.x[0]
    span_v = grid.v[-1] - grid.v[0]
    xs = rng.uniform(grid.x[0] - 0.1 * span_x, grid.x[-1] + 0.1 * span_x, count)
    vs = rng.uniform(grid.v[0] - 0.1 * span_v, grid.v[-1] + 0.1 * span_v, count)
    xs[:8] = rng.choice(grid.x, 8)  # on grid lines ...
    vs[:4] = rng.choice(grid.v, 4)  # ... and on grid points
    xs[8], vs[9] = np.nan, np.nan
    return xs, vs


# ------------------------------------------------------------------------------------------------
# Against the references.


@PROPERTY
@given(labels=label_grids, member=member_tables, limit=st.integers(1, 127))
def test_margin_equals_brute_force(labels, member, limit):
    expected = np.minimum(reference_margin(labels, member), limit)
    np.testing.assert_array_equal(basin_margin(labels, member, limit), expected)


def test_margin_of_a_square_basin_by_hand():
    labels = np.zeros((7, 6), dtype=np.int8)
    labels[:, :] = 1
    labels[3, 4] = 0  # one hole
    margin = basin_margin(labels, P11_ONLY)
    np.testing.assert_array_equal(margin[:, 1], [1, 2, 2, 2, 2, 2, 1])
    np.testing.assert_array_equal(margin[3], [1, 2, 2, 1, 0, 1])
    np.testing.assert_array_equal(basin_margin(labels, P11_ONLY, limit=1), (labels == 1).astype(np.int8))


@PROPERTY
@given(
    labels=label_grids,
    member=member_tables,
    method=methods,
    seed=st.integers(0, 2**32 - 1),
    alpha=st.floats(0.0, 1.0),
    d=st.floats(0.01, 1.5),
    radius=st.integers(0, 3),
)
def test_kernels_equal_the_pure_python_reference(labels, member, method, seed, alpha, d, radius):
    grid = Grid(labels, x=(-0.03, 0.4), v=(-1.0, 1.0))
    xs, vs = scattered_states(grid, seed)
    got_member, got_unknown = grid.classify(member, xs, vs, method, alpha, d, radius)
    expected = [reference_classify(grid, member, x, v, method, alpha, d, radius) for x, v in zip(xs, vs)]
    np.testing.assert_array_equal(got_unknown, [e == -1 for e in expected])
    np.testing.assert_array_equal(got_member, [e == 1 for e in expected])
    margin = basin_margin(grid.labels, member)
    for k in range(xs.size):  # the scalar path agrees with the batch path
        status = classify_one(grid.labels, member, margin, grid.grid, xs[k], vs[k], method, alpha, d, radius)
        assert status == expected[k]


# ------------------------------------------------------------------------------------------------
# Properties of MODEL.md section 6.


@PROPERTY
@given(labels=label_grids, member=member_tables, method=methods, radius=st.integers(0, 1), data=st.data())
def test_a_state_on_a_grid_point_returns_that_points_label(labels, member, method, radius, data):
    grid = Grid(labels, x=(-0.03, 2.0), v=(-6.3, 6.3))
    i = data.draw(st.integers(0, labels.shape[0] - 1))
    j = data.draw(st.integers(0, labels.shape[1] - 1))
    got_member, got_unknown = grid.classify(member, [grid.x[i]], [grid.v[j]], method, alpha=0.99, d=1e-9, radius=radius)
    assert got_unknown[0] == (labels[i, j] == -1)
    assert got_member[0] == bool(member[labels[i, j] + 1])
    code = grid.predict([grid.x[i]], [grid.v[j]], method, radius=radius)[0]
    assert code == (labels[i, j] if 1 <= labels[i, j] <= 7 else -1)


def test_margin_on_a_grid_point_needs_its_own_margin_beyond_radius_one():
    labels = np.ones((7, 7), dtype=np.int8)
    grid = Grid(labels)
    # The centre has margin 4, the grid's edge margin 1.
    for radius, expected in ((1, True), (3, True), (4, True), (5, False)):
        assert accepts(grid, grid.x[3], grid.v[3], MARGIN, radius=radius) is expected
    assert accepts(grid, grid.x[0], grid.v[3], MARGIN, radius=1) is True
    assert accepts(grid, grid.x[0], grid.v[3], MARGIN, radius=2) is False


@PROPERTY
@given(labels=label_grids, member=member_tables, method=methods, seed=st.integers(0, 2**32 - 1))
def test_unknown_is_never_membership(labels, member, method, seed):
    grid = Grid(labels)
    got_member, got_unknown = grid.classify(member, *scattered_states(grid, seed), method, alpha=0.0, d=10.0, radius=0)
    assert not np.any(got_member & got_unknown)


@pytest.mark.parametrize("method", ALL_METHODS)
def test_off_grid_nan_and_next_to_outside_are_unknown(method):
    labels = np.ones((8, 8), dtype=np.int8)
    labels[5, 5] = -1
    grid = Grid(labels)
    everything = membership_table(range(11))
    h = grid.dx
    xs = [-1e-6, 1.0 + 1e-6, 0.5, np.nan, 0.5, np.inf, -np.inf, 4.5 * h, 5.5 * h, 4.2 * h, 5.01 * h]
    vs = [0.5, 0.5, -0.01, 0.5, np.nan, 0.5, 0.5, 4.5 * h, 5.5 * h, 4.9 * h, 5.0 * h]
    got_member, got_unknown = grid.classify(everything, xs, vs, method, alpha=0.0, d=10.0, radius=0)
    assert got_unknown.all()
    assert not got_member.any()
    # On grid points and in cells away from OUTSIDE, the same table does accept.
    ok_member, ok_unknown = grid.classify(everything, [2.5 * h, 5 * h], [2.5 * h, 4 * h], method, alpha=0.0, d=10.0,
                                          radius=0)  # fmt: skip
    assert ok_member.all() and not ok_unknown.any()


def test_ra_is_unknown_where_its_ring_leaves_the_grid_or_touches_outside():
    labels = np.ones((6, 6), dtype=np.int8)
    labels[5, 5] = -1
    grid = Grid(labels)
    h = grid.dx
    # Cell (0, 2): the ring leaves the grid.  Cell (2, 2): all 16 in the basin.  Cell (3, 3): its
    # ring holds (5, 5), OUTSIDE, while its corners do not.
    xs, vs = [0.5 * h, 2.5 * h, 3.5 * h], [2.5 * h, 2.5 * h, 3.5 * h]
    member, unknown = grid.classify(P11_ONLY, xs, vs, RA)
    np.testing.assert_array_equal(unknown, [True, False, True])
    np.testing.assert_array_equal(member, [False, True, False])
    # The margin, radius 1, agrees on membership but calls those cells "not a member", not unknown.
    member, unknown = grid.classify(P11_ONLY, xs, vs, MARGIN, radius=1)
    np.testing.assert_array_equal(unknown, [False, False, False])
    np.testing.assert_array_equal(member, [False, True, False])


@PROPERTY
@given(labels=label_grids, member=member_tables, seed=st.integers(0, 2**32 - 1), alpha=st.floats(0.0, 1.0, exclude_max=True))
def test_ra_implies_waa_for_every_alpha_below_one(labels, member, seed, alpha):
    grid = Grid(labels)
    xs, vs = scattered_states(grid, seed)
    ra, _ = grid.classify(member, xs, vs, RA)
    waa, _ = grid.classify(member, xs, vs, WAA, alpha=alpha)
    assert np.all(waa[ra])


@PROPERTY
@given(labels=label_grids, member=member_tables, seed=st.integers(0, 2**32 - 1))
def test_ra_equals_margin_radius_one_and_min_corner_margin_at_least_two(labels, member, seed):
    grid = Grid(labels)
    xs, vs = scattered_states(grid, seed)
    ra_member, ra_unknown = grid.classify(member, xs, vs, RA)
    margin_member, margin_unknown = grid.classify(member, xs, vs, MARGIN, radius=1)
    np.testing.assert_array_equal(ra_member, margin_member)
    assert np.all(ra_unknown[margin_unknown])  # RA is unknown wherever margin is (and more often)
    margin = basin_margin(grid.labels, member)
    nx, nv = labels.shape
    for ix in range(nx - 1):
        for iv in range(nv - 1):
            centre_x = grid.x0 + (ix + 0.5) * grid.dx
            centre_v = grid.v0 + (iv + 0.37) * grid.dv
            ra, _ = grid.classify(member, [centre_x], [centre_v], RA)
            corners = margin[ix : ix + 2, iv : iv + 2]
            assert ra[0] == (corners.min() >= 2)


def test_margin_radius_two_needs_a_six_by_six_block():
    labels = np.zeros((10, 10), dtype=np.int8)
    labels[2:8, 2:8] = 1
    grid = Grid(labels)
    h = grid.dx
    assert accepts(grid, 4.5 * h, 4.5 * h, MARGIN, radius=2)  # corners (4..5) have margin 2 + 1 = 3
    assert not accepts(grid, 3.5 * h, 4.5 * h, MARGIN, radius=2)
    assert accepts(grid, 3.5 * h, 4.5 * h, MARGIN, radius=1) == accepts(grid, 3.5 * h, 4.5 * h, RA)


# ------------------------------------------------------------------------------------------------
# Thesis Fig. 3.5: WAA on one cell.


def waa_score(weights_of_stable, all_weights):
    return sum(weights_of_stable) / sum(all_weights)


def test_waa_one_stable_corner_by_hand():
    grid = one_cell(["00"])
    r00, r10, r01, r11 = math.hypot(0.1, 0.1), math.hypot(0.9, 0.1), math.hypot(0.1, 0.9), math.hypot(0.9, 0.9)
    score = waa_score([1 / r00], [1 / r00, 1 / r10, 1 / r01, 1 / r11])
    assert score == pytest.approx(0.702514, abs=1e-6)
    assert accepts(grid, 0.1, 0.1, WAA, alpha=score - 1e-9)
    assert not accepts(grid, 0.1, 0.1, WAA, alpha=score + 1e-9)


def test_waa_adjacent_pair_tops_out_on_the_midline_so_alpha_085_accepts_only_lobes():
    grid = one_cell(["00", "10"])
    # On the midline x = 0.5, A = r_far / (r_near + r_far): at v = 0.1 that is 0.66878.
    near, far = math.hypot(0.5, 0.1), math.hypot(0.5, 0.9)
    assert far / (near + far) == pytest.approx(0.668780, abs=1e-6)
    assert accepts(grid, 0.5, 0.1, WAA, alpha=0.66)
    assert not accepts(grid, 0.5, 0.1, WAA, alpha=0.67)
    assert accepts(grid, 0.5, 0.5, WAA, alpha=0.499) and not accepts(grid, 0.5, 0.5, WAA, alpha=0.5)
    assert not accepts(grid, 0.5, 0.02, WAA, alpha=0.85)
    assert accepts(grid, 0.05, 0.05, WAA, alpha=0.85) and accepts(grid, 0.95, 0.05, WAA, alpha=0.85)


def test_waa_accepted_area_shrinks_with_alpha_and_all_four_accept_everything():
    grid = one_cell(["00", "10", "01"])
    ticks = (np.arange(40) + 0.5) / 40
    xs, vs = (a.ravel() for a in np.meshgrid(ticks, ticks))
    fractions = [grid.classify(P11_ONLY, xs, vs, WAA, alpha=alpha)[0].mean() for alpha in (0.5, 0.8, 0.85, 0.9, 0.99)]
    assert all(a > b for a, b in zip(fractions, fractions[1:]))
    assert fractions[0] > 0.9 and fractions[-1] < 0.05
    full = one_cell(["00", "10", "01", "11"])
    assert full.classify(P11_ONLY, xs, vs, WAA, alpha=0.999999)[0].all()
    assert not full.classify(P11_ONLY, xs, vs, WAA, alpha=1.0)[0].any()  # A(u) > 1 never holds


def test_waa_weights_are_physical_distances_not_cell_fractions():
    grid = one_cell(["00"], dx=0.01, dv=1.0)
    # u at cell fractions (0.5, 0.1): physically 0.005 m and 0.1 m/s from corner 00.
    r_near, r_far = math.hypot(0.005, 0.1), math.hypot(0.005, 0.9)
    physical = waa_score([1 / r_near], [1 / r_near, 1 / r_near, 1 / r_far, 1 / r_far])
    assert physical == pytest.approx(0.45, abs=1e-3)  # cell fractions would give 0.334
    assert accepts(grid, 0.005, 0.1, WAA, alpha=0.44)
    assert not accepts(grid, 0.005, 0.1, WAA, alpha=0.46)


# ------------------------------------------------------------------------------------------------
# Thesis Fig. 3.6: CA on one cell, thickness d = 0.3.


def test_ca_case_i_all_four_accepts_the_whole_cell():
    grid = one_cell(["00", "10", "01", "11"])
    assert all(accepts(grid, x, v, CA, d=1e-6) for x, v in ((0.5, 0.5), (0.01, 0.99), (0.7, 0.2)))


def test_ca_case_ii_edge_pair_accepts_discs_around_the_pair():
    grid = one_cell(["00", "10"])
    assert accepts(grid, 0.1, 0.2, CA, d=0.3)  # 0.224 from 00
    assert accepts(grid, 0.9, 0.25, CA, d=0.3)  # 0.269 from 10
    assert not accepts(grid, 0.5, 0.2, CA, d=0.3)  # 0.539 from both
    assert not accepts(grid, 0.5, 0.05, CA, d=0.3)  # 0.502: the discs, not a bar along the edge
    assert accepts(grid, 0.5, 0.05, CA, d=0.51)
    assert not accepts(grid, 0.1, 0.9, CA, d=0.3)  # near the unstable corner 01


def test_ca_three_corners_are_connected_so_the_nearest_stable_corner_decides():
    grid = one_cell(["00", "10", "01"])
    assert accepts(grid, 0.2, 0.9, CA, d=0.3)  # 0.224 from 01, though 1.17 from 10
    assert not accepts(grid, 0.8, 0.8, CA, d=0.3)  # 0.82 from 01 and from 10
    # Monotone: adding the third corner to the edge pair never removes accepted states.
    ticks = (np.arange(30) + 0.5) / 30
    xs, vs = (a.ravel() for a in np.meshgrid(ticks, ticks))
    pair = one_cell(["00", "10"]).classify(P11_ONLY, xs, vs, CA, d=0.3)[0]
    triple = grid.classify(P11_ONLY, xs, vs, CA, d=0.3)[0]
    assert np.all(triple[pair]) and triple.sum() > pair.sum()


def test_ca_case_iii_single_corner_and_diagonal_pair_need_every_stable_corner_within_d():
    single = one_cell(["11"])
    assert accepts(single, 0.9, 0.9, CA, d=0.3)  # 0.141
    assert not accepts(single, 0.6, 0.6, CA, d=0.3)  # 0.566
    diagonal = one_cell(["00", "11"])
    assert accepts(diagonal, 0.5, 0.5, CA, d=0.75)  # 0.707 from both
    assert not accepts(diagonal, 0.5, 0.5, CA, d=0.7)
    assert not accepts(diagonal, 0.1, 0.1, CA, d=0.75)  # 0.14 from 00 but 1.27 from 11
    assert not one_cell([]).classify(P11_ONLY, [0.5], [0.5], CA, d=10.0)[0][0]


# ------------------------------------------------------------------------------------------------
# NNA, and predict.


def test_nna_takes_the_nearest_corner_and_ties_go_to_corner_00_first():
    grid = Grid(np.array([[1, 0], [0, 0]]))
    assert accepts(grid, 0.49, 0.3, NNA) and not accepts(grid, 0.51, 0.3, NNA)
    assert accepts(grid, 0.5, 0.5, NNA)  # equidistant: corner 00 wins


def test_last_grid_line_belongs_to_the_last_cell():
    labels = np.zeros((3, 3), dtype=np.int8)
    labels[1:, 1:] = 1  # the last cell's corners
    grid = Grid(labels)  # x, v in {0, 0.5, 1}
    assert accepts(grid, 1.0, 0.75, CA, d=1e-6)  # on x = 1: the cell [0.5, 1] x [0.5, 1], all four P11
    assert accepts(grid, 1.0 + 0.1 * SNAP_TOLERANCE, 0.75, CA, d=1e-6)  # rounding past the end is tolerated
    member, unknown = grid.classify(P11_ONLY, [0.75], [1.0], RA)  # the ring leaves the grid
    assert unknown[0] and not member[0]


@PROPERTY
@given(labels=label_grids, method=methods, seed=st.integers(0, 2**32 - 1), alpha=st.floats(0.5, 1.0))
def test_predict_agrees_with_classify_per_orbit(labels, method, seed, alpha):
    grid = Grid(labels)
    xs, vs = scattered_states(grid, seed)
    codes = grid.predict(xs, vs, method, alpha=alpha, d=0.3)
    accepted = np.array([grid.classify(membership_table((c,)), xs, vs, method, alpha=alpha, d=0.3)[0]
                         for c in range(1, 8)])  # fmt: skip
    label_margin = sum(basin_margin(grid.labels, membership_table((c,))) for c in range(1, 8)).astype(np.int8)
    for k in range(xs.size):
        if codes[k] == -1:
            # Only CA can accept two orbits when alpha >= 0.5; otherwise -1 means none accepted.
            assert not accepted[:, k].any()
        else:
            assert accepted[codes[k] - 1, k]
            assert accepted[:, k].sum() == 1 or method == CA
        single = predict_one(grid.labels, label_margin, grid.grid, xs[k], vs[k], method, alpha, 0.3, 1)
        assert single == codes[k]


def test_predict_breaks_ties_by_score():
    labels = np.array([[1, 7], [7, 1]], dtype=np.int8)  # diagonal pairs of P11 and P21
    grid = Grid(labels)
    # WAA with alpha < 0.5 accepts both near the centre; the higher A(u) wins.
    assert grid.predict([0.45], [0.45], WAA, alpha=0.1)[0] == 1  # nearer the P11 corner 00
    assert grid.predict([0.55], [0.45], WAA, alpha=0.1)[0] == 7
    assert grid.predict([0.5], [0.5], WAA, alpha=0.1)[0] == 1  # exact tie: the lower code
    # CA with a thick d accepts both diagonal pairs; the nearer stable corner wins.
    assert grid.predict([0.5], [0.48], CA, d=0.9)[0] == 1  # corners 00 and 10 equally near: the lower code
    assert grid.predict([0.52], [0.49], CA, d=0.9)[0] == 7  # nearest corner is 10 (P21)
    assert grid.predict([0.5], [0.5], CA, d=0.9)[0] == 1


def test_method_ids_are_the_documented_names():
    assert METHOD_IDS == {"nna": NNA, "waa": WAA, "ca": CA, "ra": RA, "margin": MARGIN}


def test_membership_table_and_basin_margin_reject_bad_input():
    with pytest.raises(ValueError, match="codes contains -1"):
        membership_table((-1,))
    with pytest.raises(ValueError, match="limit=0"):
        basin_margin(np.zeros((3, 3), np.int8), P11_ONLY, 0)
    with pytest.raises(ValueError, match="limit=128"):
        basin_margin(np.zeros((3, 3), np.int8), P11_ONLY, 128)
    with pytest.raises(ValueError, match="member must be a bool table"):
        basin_margin(np.zeros((3, 3), np.int8), np.zeros(11, bool))
    with pytest.raises(ValueError, match="2-D int8"):
        basin_margin(np.zeros((3, 3), np.int64), P11_ONLY)
