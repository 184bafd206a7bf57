"""Tests of atlas/query.py: opening real zarr stores, selection, classification, fast paths, errors."""

import dataclasses
import inspect

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from basin_atlas import atlas
from basin_atlas.atlas.query import (
    CA_THICKNESS_FRACTION,
    DEFAULT_OPTIONS,
    Atlas,
    AtlasSlice,
    QueryOptions,
    open_atlas,
    query_options,
)
from basin_atlas.atlas.schema import DIMS
from basin_atlas.kernels.interpolate import basin_margin, membership_table
from basin_atlas.kernels.labels import ORBIT_NAMES

GRAVITY = 9.81
DEFAULTS = {"restitution": [0.8], "apex_height": [0.1], "impact_acceleration": [-4.905], "stroke": [0.03],
            "chaos_acceleration": [19.62], "phase": [0.75]}  # fmt: skip


def reference_like_labels(nx=24, nv=20, h_max=2.0, stroke=0.03):
    """Labels on the MODEL.md section 5 grid: OUTSIDE off R, a P11 block, a P12A block, P13 phases, REST."""
    x = np.linspace(-stroke, h_max, nx)
    speed = np.sqrt(2 * GRAVITY * (h_max + stroke))
    v = np.linspace(-speed, speed, nv)
    labels = np.full((nx, nv), 9, dtype=np.int8)  # REST
    if nx >= 20 and nv >= 18:
        labels[2:10, 4:14] = 1  # P11
        labels[12:20, 6:12] = 2  # P12A
        labels[1:4, 15:18] = (4, 5, 6)  # P13A, P13B, P13C side by side
    else:
        labels[1:-1, 1:-1] = 1
    grid_x, grid_v = np.meshgrid(x, v, indexing="ij")
    labels[np.abs(grid_v) >= np.sqrt(2 * GRAVITY * np.maximum(h_max - grid_x, 0.0))] = -1
    return labels, x, v


def write_atlas(path, slices, coords=None, *, x=None, v=None, margin=None, consolidated=False):
    """Write an atlas store with the schema's eight dims.  ``slices`` has shape (*selection lengths, nx, nv)."""
    coords = {**DEFAULTS, **(coords or {})}
    slices = np.asarray(slices, dtype=np.int8)
    shape = tuple(len(coords[name]) for name in DIMS[:6]) + slices.shape[-2:]
    labels = slices.reshape(shape)
    all_coords = {name: np.asarray(coords[name], dtype=np.float64) for name in DIMS[:6]}
    all_coords["x"] = np.linspace(-0.03, 2.0, shape[6]) if x is None else x
    all_coords["v"] = np.linspace(-6.31, 6.31, shape[7]) if v is None else v
    variables = {"label": (DIMS, labels), "steps": (DIMS, np.ones(shape, dtype=np.int16))}
    if margin is not None:
        variables["margin"] = (("orbit",) + DIMS, np.asarray(margin, dtype=np.int8))
        all_coords["orbit"] = np.array(ORBIT_NAMES, dtype=object)
    xr.Dataset(variables, coords=all_coords).to_zarr(path, mode="w-", zarr_format=3, consolidated=consolidated)
    return str(path)


@pytest.fixture
def reference_store(tmp_path):
    labels, x, v = reference_like_labels()
    return write_atlas(tmp_path / "reference.zarr", labels, x=x, v=v), labels, x, v


def centre_of(x, v, i, j):
    """A state inside cell (i, j), away from its corners."""
    return x[i] + 0.4 * (x[1] - x[0]), v[j] + 0.45 * (v[1] - v[0])


# ------------------------------------------------------------------------------------------------
# Opening.


@pytest.mark.filterwarnings("ignore:Consolidated metadata is currently not part")
@pytest.mark.parametrize("consolidated", [False, True])
def test_open_exposes_the_dataset_and_is_the_package_entry_point(tmp_path, consolidated):
    labels, x, v = reference_like_labels()
    path = write_atlas(tmp_path / "a.zarr", labels, x=x, v=v, consolidated=consolidated)
    opened = atlas.open(path)
    assert atlas.open is open_atlas and isinstance(opened, Atlas)
    assert isinstance(opened.dataset, xr.Dataset)
    assert opened.dataset["label"].dims == DIMS
    np.testing.assert_array_equal(opened.dataset["label"].values.reshape(labels.shape), labels)


def test_open_takes_an_fsspec_url(reference_store):
    path, labels, x, v = reference_store
    opened = open_atlas("file://" + path)
    member, unknown = opened.classify(*centre_of(x, v, 4, 6), orbit="P11", method="ra")
    assert bool(member) and not bool(unknown)


def test_slices_load_lazily_through_a_bounded_lru_cache(tmp_path):
    labels, x, v = reference_like_labels(8, 8)
    stack = np.stack([labels, labels, labels])
    path = write_atlas(tmp_path / "phases.zarr", stack, {"phase": [0.25, 0.5, 0.75]}, x=x, v=v)
    opened = open_atlas(path, cache_size=2)
    first = opened.slice(phase=0.25)
    assert isinstance(first, AtlasSlice) and opened.slice(phase=0.25) is first  # cached
    opened.slice(phase=0.5)
    opened.slice(phase=0.75)  # evicts 0.25, the least recently used
    assert opened.slice(phase=0.75) is opened.slice(phase=0.75)
    assert opened.slice(phase=0.25) is not first
    assert first.selection["phase"] == 0.25


def test_selection_by_value_reaches_the_right_slice(tmp_path):
    nx, nv = 6, 6
    # Each (restitution, phase) slice is filled with its own orbit code.
    codes = np.array([[1, 2], [3, 7]], dtype=np.int8)  # [restitution index, phase index]
    slices = np.broadcast_to(codes[:, None, None, None, None, :, None, None], (2, 1, 1, 1, 1, 2, nx, nv))
    coords = {"restitution": [0.75, 0.8], "phase": [0.25, 0.75]}
    path = write_atlas(tmp_path / "sweep.zarr", slices, coords)
    opened = open_atlas(path)
    x, v = 0.5, 0.3
    for e_index, restitution in enumerate((0.75, 0.8)):
        for p_index, phase in enumerate((0.25, 0.75)):
            code = opened.predict(x, v, method="nna", restitution=restitution, phase=phase)
            assert code == codes[e_index, p_index]
    with pytest.raises(ValueError, match=r"restitution=0.7 is not in the atlas; available values are \[0.75, 0.8\]"):
        opened.classify(x, v, orbit="P11", method="nna", restitution=0.7, phase=0.25)
    with pytest.raises(ValueError, match=r"phase=0.5 is not in the atlas; available values are \[0.25, 0.75\]"):
        opened.classify(x, v, orbit="P11", method="nna", restitution=0.8, phase=0.5)
    with pytest.raises(ValueError, match=r"phase must be given: the atlas holds 2 values, \[0.25, 0.75\]"):
        opened.classify(x, v, orbit="P11", method="nna", restitution=0.8)
    with pytest.raises(ValueError, match="unknown parameter keyword.*'restitutoin'.*'restitution'"):
        opened.classify(x, v, orbit="P11", method="nna", restitutoin=0.8, phase=0.25)
    # The length-1 axes may be given too. Values match within a relative 1e-9 (atlas.schema.selection_index),
    # so a value that went through arithmetic or text still selects its slice, and only that one.
    assert opened.predict(x, v, method="nna", restitution=0.8, phase=0.75, stroke=0.03) == 7
    assert 0.7 + 0.1 != 0.8 and opened.predict(x, v, method="nna", restitution=0.7 + 0.1, phase=0.75) == 7
    with pytest.raises(ValueError, match=r"restitution=0.8000001 is not in the atlas"):
        opened.predict(x, v, method="nna", restitution=0.8000001, phase=0.75)
    with pytest.raises(ValueError, match=r"restitution='0.8' is not a number"):
        opened.predict(x, v, method="nna", restitution="0.8", phase=0.75)
    with pytest.raises(ValueError, match=r"stroke=0.031 is not in the atlas; available values are \[0.03\]"):
        opened.predict(x, v, method="nna", restitution=0.8, phase=0.75, stroke=0.031)


def test_open_rejects_stores_that_are_not_atlases(tmp_path):
    path = tmp_path / "other.zarr"
    xr.Dataset({"temperature": (("x",), np.zeros(3))}, coords={"x": np.arange(3.0)}).to_zarr(
        path, zarr_format=3, consolidated=False
    )
    with pytest.raises(ValueError, match="no 'label' variable"):
        open_atlas(path)
    labels, _, _ = reference_like_labels(6, 6)
    uneven = write_atlas(tmp_path / "uneven.zarr", labels, x=np.array([0.0, 0.1, 0.2, 0.4, 0.5, 0.6]))
    with pytest.raises(ValueError, match="axis 'x' is not a uniform increasing grid"):
        open_atlas(uneven)
    with pytest.raises(ValueError, match="cache_size=0"):
        open_atlas(uneven, cache_size=0)


def test_a_slice_with_unwritten_tiles_is_refused(tmp_path):
    labels, x, v = reference_like_labels(8, 8)
    labels[:4, :4] = -128  # the schema's fill value: never written
    opened = open_atlas(write_atlas(tmp_path / "holes.zarr", labels, x=x, v=v))
    with pytest.raises(ValueError, match="16 points never written"):
        opened.classify(0.1, 0.1, orbit="P11", method="nna")


# ------------------------------------------------------------------------------------------------
# Classification through the atlas.


def test_classify_answers_the_hand_built_atlas(reference_store):
    path, labels, x, v = reference_store
    opened = open_atlas(path)
    inside_p11 = centre_of(x, v, 5, 8)
    inside_p12a = centre_of(x, v, 15, 8)
    for method in ("nna", "waa", "ca", "ra", "margin", "WAA", "Ra"):
        member, unknown = opened.classify(*inside_p11, orbit="P11", method=method)
        assert member.shape == () and bool(member) and not bool(unknown)
        member, unknown = opened.classify(*inside_p12a, orbit="P11", method=method)
        assert not bool(member) and not bool(unknown)
        assert opened.predict(*inside_p12a, method=method) == 2
        assert opened.predict(*inside_p11, method=method) == 1
    # A state whose cell touches OUTSIDE (top of the x range, where R is narrow) is unknown.
    edge = centre_of(x, v, 22, 0)
    assert labels[22:24, 0:2].min() == -1
    for method in ("nna", "waa", "ca", "ra", "margin"):
        member, unknown = opened.classify(*edge, orbit="P11", method=method)
        assert bool(unknown) and not bool(member)
        assert opened.predict(*edge, method=method) == -1


def test_grid_points_return_their_labels_through_the_atlas(reference_store):
    path, labels, x, v = reference_store
    opened = open_atlas(path)
    grid_x, grid_v = np.meshgrid(x, v, indexing="ij")
    for method in ("nna", "waa", "ca", "ra", "margin"):
        for orbit in ("P11", "P12A", "P13", "P13B"):
            member, unknown = opened.classify(grid_x, grid_v, orbit=orbit, method=method, options=QueryOptions(alpha=0.99, d=1e-6))
            np.testing.assert_array_equal(unknown, labels == -1)
            np.testing.assert_array_equal(member, np.isin(labels, {"P11": [1], "P12A": [2], "P13": [4, 5, 6],
                                                                   "P13B": [5]}[orbit]))  # fmt: skip
        codes = opened.predict(grid_x, grid_v, method=method)
        np.testing.assert_array_equal(codes, np.where((labels >= 1) & (labels <= 7), labels, -1))


def test_p13_is_the_union_of_its_three_phases(reference_store):
    path, labels, x, v = reference_store
    opened = open_atlas(path)
    rng = np.random.default_rng(3)
    xs = rng.uniform(x[0], x[4], 2000)
    vs = rng.uniform(v[14], v[19], 2000)
    union, _ = opened.classify(xs, vs, orbit="P13", method="waa", options={"alpha": 0.6})
    phases = [opened.classify(xs, vs, orbit=name, method="waa", options={"alpha": 0.6})[0] for name in ("P13A", "P13B", "P13C")]
    # Each phase alone is a thin strip that WAA at 0.6 rarely accepts; their union is accepted more.
    assert np.all(union[np.logical_or.reduce(phases)])
    assert union.sum() > np.logical_or.reduce(phases).sum()


def test_arrays_keep_their_shape_and_scalars_match_the_batch(reference_store):
    path, _, x, v = reference_store
    opened = open_atlas(path)
    rng = np.random.default_rng(0)
    xs = rng.uniform(x[0] - 0.1, x[-1] + 0.1, (30, 7))
    vs = rng.uniform(v[0] - 0.1, v[-1] + 0.1, (30, 7))
    xs[0, 0] = np.nan
    fast = opened.slice()
    for method in ("nna", "waa", "ca", "ra", "margin"):
        member, unknown = opened.classify(xs, vs, orbit="P11", method=method, options=QueryOptions(d=0.2))
        codes = opened.predict(xs, vs, method=method, options=QueryOptions(d=0.2))
        assert member.shape == unknown.shape == codes.shape == (30, 7) and codes.dtype == np.int8
        assert unknown[0, 0] and not member[0, 0] and codes[0, 0] == -1
        for k in range(0, xs.size, 7):
            i, j = divmod(k, 7)
            assert fast.classify_one(xs[i, j], vs[i, j], orbit="P11", method=method, options=QueryOptions(d=0.2)) == (member[i, j], unknown[i, j])
            assert fast.predict_one(float(xs[i, j]), float(vs[i, j]), method=method, options=QueryOptions(d=0.2)) == codes[i, j]


def test_margin_method_uses_the_stored_margin_unless_it_is_saturated_below_the_radius(tmp_path):
    labels, x, v = reference_like_labels()
    computed = np.stack([basin_margin(labels, membership_table((code,))) for code in range(1, 8)])
    # A doctored store margin shows which one is read: P11 is 0 everywhere (it cannot resolve any
    # radius), P12A saturates at 2 and has a hole at (15, 8), deep inside its basin.
    stored = computed.copy()
    stored[0] = 0
    stored[1] = np.minimum(stored[1], 2)
    stored[1, 15, 8] = 0
    assert computed[1, 15:17, 8:10].min() >= 3
    path = write_atlas(tmp_path / "margin.zarr", labels, x=x, v=v, margin=stored.reshape((7,) + (1,) * 6 + labels.shape))
    opened = open_atlas(path)
    fast = opened.slice()
    np.testing.assert_array_equal(fast.margin("P11", radius=1), computed[0])  # stored max 0 < 2: computed
    np.testing.assert_array_equal(fast.margin("P12A", radius=1), stored[1])  # stored reaches 2 = radius + 1: read
    np.testing.assert_array_equal(fast.margin("P12A", radius=2), computed[1])  # saturated below 3: computed
    np.testing.assert_array_equal(fast.margin("P13"), basin_margin(labels, membership_table((4, 5, 6))))
    hole = centre_of(x, v, 15, 8)
    assert not opened.classify(*hole, orbit="P12A", method="margin", options=QueryOptions(radius=1))[0]  # the stored hole
    assert opened.predict(*hole, method="margin", options=QueryOptions(radius=1)) == -1
    assert opened.classify(*hole, orbit="P12A", method="ra")[0]  # RA reads the labels
    assert opened.classify(*hole, orbit="P12A", method="margin", options=QueryOptions(radius=2))[0]  # computed: corners >= 3
    assert opened.predict(*hole, method="margin", options=QueryOptions(radius=2)) == 2


def test_margin_radius_zero_with_a_stored_margin_of_zero_falls_back_to_the_labels(tmp_path):
    labels, x, v = reference_like_labels()
    stored = np.zeros((7,) + (1,) * 6 + labels.shape, dtype=np.int8)  # a broken store, or one never finalized
    opened = open_atlas(write_atlas(tmp_path / "zero.zarr", labels, x=x, v=v, margin=stored))
    member, unknown = opened.classify(*centre_of(x, v, 5, 8), orbit="P11", method="margin", options=QueryOptions(radius=0))
    assert bool(member) and not bool(unknown)


def test_ra_equals_margin_radius_one_through_the_atlas(reference_store):
    path, _, x, v = reference_store
    opened = open_atlas(path)
    rng = np.random.default_rng(5)
    xs = rng.uniform(x[0], x[-1], 5000)
    vs = rng.uniform(v[0], v[-1], 5000)
    for orbit in ("P11", "P12A", "P13"):
        ra, _ = opened.classify(xs, vs, orbit=orbit, method="ra")
        margin, _ = opened.classify(xs, vs, orbit=orbit, method="margin", options=QueryOptions(radius=1))
        np.testing.assert_array_equal(ra, margin)
        assert ra.any() or orbit == "P13"
        wider, _ = opened.classify(xs, vs, orbit=orbit, method="margin", options=QueryOptions(radius=2))
        assert np.all(ra[wider]) and wider.sum() < max(ra.sum(), 1)


# ------------------------------------------------------------------------------------------------
# Bad input.


@pytest.mark.parametrize(
    "arguments, message",
    [
        (dict(x=np.zeros(3), v=np.zeros(4)), r"x and v must have the same shape.*\(3,\).*\(4,\)"),
        (dict(x="fast"), r"x='fast' is not an array of real numbers"),
        (dict(orbit="P31"), r"orbit='P31' is not a known orbit; valid orbits are \['P11'"),
        (dict(orbit=None), r"orbit=None is not a known orbit"),
        (dict(method="bilinear"), r"method='bilinear' is not a known method; valid methods are \['ca', 'margin'"),
        (dict(options=dict(alpha=1.5)), r"alpha=1.5 is outside the valid range \[0.0, 1.0\]"),
        (dict(options=dict(alpha=np.nan)), r"alpha=nan is not finite"),
        (dict(options=dict(d=0.0)), r"d=0.0 is outside the valid range \(0.0, inf\)"),
        (dict(options=dict(d=-1)), r"d=-1 is outside the valid range"),
        (dict(options=dict(radius=-1)), r"radius=-1 is outside the valid range \[0, 126\]"),
        (dict(options=dict(radius=1.5)), r"radius=1.5 is not an integer"),
        (dict(options=dict(radius=127)), r"radius=127 is outside the valid range \[0, 126\]"),
        (dict(restitution=0.85), r"restitution=0.85 is not in the atlas; available values are \[0.8\]"),
        (dict(options=dict(alpha=0.9, beta=1)), r"options has unknown key\(s\) \['beta'\]"),
        (dict(options=0.9), r"options=0.9 is not a QueryOptions or a mapping"),
        (dict(alpha=0.9), r"unknown parameter keyword\(s\) \['alpha'\]"),  # options go in options=
    ],
)
def test_bad_input_raises_value_errors_that_name_the_argument(reference_store, arguments, message):
    path, _, _, _ = reference_store
    opened = open_atlas(path)
    call = dict(x=np.zeros(3), v=np.zeros(3), orbit="P11", method="waa") | arguments
    with pytest.raises(ValueError, match=message):
        opened.classify(call.pop("x"), call.pop("v"), **call)


def test_the_scalar_fast_path_rejects_bad_input_too(reference_store):
    path, _, _, _ = reference_store
    fast = open_atlas(path).slice()
    with pytest.raises(ValueError, match="x='0.1' is not a real number"):
        fast.classify_one("0.1", 0.0, orbit="P11", method="waa")
    with pytest.raises(ValueError, match=r"v=array\(\[0., 0.\]\) is not a real number"):
        fast.predict_one(0.1, np.zeros(2), method="waa")
    with pytest.raises(ValueError, match="method='waa2'"):
        fast.classify_one(0.1, 0.0, orbit="P11", method="waa2")
    fast.classify_one(0.1, 0.0, orbit="P11", method="margin", options={"radius": 1})  # remembered ...
    with pytest.raises(ValueError, match=r"radius=1.0 is not an integer"):
        fast.classify_one(0.1, 0.0, orbit="P11", method="margin", options={"radius": 1.0})  # ... but 1.0 is not 1
    with pytest.raises(ValueError, match="orbit=\\['P11'\\]"):
        fast.classify_one(0.1, 0.0, orbit=["P11"], method="nna")


# ------------------------------------------------------------------------------------------------
# The options object.


def test_query_options_are_validated_frozen_and_the_one_home_of_the_defaults():
    assert DEFAULT_OPTIONS == QueryOptions() == QueryOptions(alpha=0.85, d=None, radius=1)
    assert QueryOptions(alpha=1, d=2, radius=np.int64(3)) == QueryOptions(alpha=1.0, d=2.0, radius=3)
    assert type(QueryOptions(alpha=1).alpha) is float and type(QueryOptions(radius=np.int64(3)).radius) is int
    assert hash(QueryOptions(alpha=1)) == hash(QueryOptions(alpha=1.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_OPTIONS.alpha = 0.5
    # d=None is a quarter of the cell diagonal; a given d is used as is.
    assert QueryOptions().thickness(0.04) == CA_THICKNESS_FRACTION * 0.04
    assert QueryOptions(d=0.3).thickness(0.04) == 0.3
    # Every query takes the options as one object (None: the defaults), never as separate keywords.
    for function in (Atlas.classify, Atlas.predict, AtlasSlice.classify, AtlasSlice.predict,
                     AtlasSlice.classify_one, AtlasSlice.predict_one):  # fmt: skip
        parameters = inspect.signature(function).parameters
        assert parameters["options"].default is None, function
        assert not {field.name for field in dataclasses.fields(QueryOptions)} & set(parameters), function
    assert query_options(None) is DEFAULT_OPTIONS and query_options({"d": 0.3}) == QueryOptions(d=0.3)


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(alpha=-0.1), r"alpha=-0.1 is outside the valid range \[0.0, 1.0\]"),
        (dict(alpha="high"), r"alpha='high' is not a real number"),
        (dict(d=np.inf), r"d=inf is not finite"),
        (dict(d=-2.0), r"d=-2.0 is outside the valid range \(0.0, inf\); d is CA's thickness"),
        (dict(radius=True), r"radius=True is not an integer"),
        (dict(radius=200), r"radius=200 is outside the valid range \[0, 126\]"),
    ],
)
def test_query_options_errors_name_the_option_the_value_and_the_range(options, message):
    with pytest.raises(ValueError, match=message):
        QueryOptions(**options)


def test_the_default_ca_thickness_is_a_quarter_of_the_cell_diagonal(reference_store):
    path, labels, x, v = reference_store
    fast = open_atlas(path).slice()
    diagonal = float(np.hypot(x[1] - x[0], v[1] - v[0]))
    xs, vs = np.meshgrid(np.linspace(x[0], x[-1], 97), np.linspace(v[0], v[-1], 89), indexing="ij")
    default, _ = fast.classify(xs, vs, orbit="P11", method="ca")
    explicit, _ = fast.classify(xs, vs, orbit="P11", method="ca", options={"d": CA_THICKNESS_FRACTION * diagonal})
    np.testing.assert_array_equal(default, explicit)
    wider, _ = fast.classify(xs, vs, orbit="P11", method="ca", options={"d": 0.5 * diagonal})
    assert wider.sum() > default.sum()


@settings(max_examples=150, deadline=None)
@given(shape=st.tuples(st.integers(1, 12), st.integers(1, 12)), codes=st.lists(st.sampled_from([-1, 0, 1, 2, 4, 7, 9]), min_size=1, max_size=4),
       seed=st.integers(0, 2**32 - 1), limit=st.integers(1, 127))
def test_one_pass_orbit_margins_equal_one_basin_margin_per_orbit(shape, codes, seed, limit):
    """The build's one-pass margins (kernels.orbit_margins) are exactly basin_margin of each one-code basin."""
    from basin_atlas.kernels import orbit_margins

    labels = np.random.default_rng(seed).choice(np.array(codes, dtype=np.int8), size=shape)
    labels[: shape[0] // 2, : shape[1] // 2] = codes[0]  # a block, so margins above 1 occur
    expected = np.stack([basin_margin(labels, membership_table((code,)), limit) for code in range(1, 8)])
    np.testing.assert_array_equal(orbit_margins(labels, range(1, 8), limit), expected)


def test_one_pass_margins_saturate_like_basin_margin_on_a_large_basin():
    """Distances beyond the int8 saturation (a 400 x 410 basin) are capped exactly as basin_margin caps them."""
    from basin_atlas.kernels import orbit_margins

    labels = np.full((400, 410), 2, dtype=np.int8)
    labels[10:20, 10:14] = 1
    labels[0, 0] = -1
    expected = np.stack([basin_margin(labels, membership_table((code,))) for code in range(1, 8)])
    assert expected.max() == 127
    np.testing.assert_array_equal(orbit_margins(labels, range(1, 8)), expected)


@settings(max_examples=100, deadline=None)
@given(rows=st.integers(1, 60), columns=st.integers(1, 9), limit=st.integers(1, 6), bands=st.integers(1, 5),
       seed=st.integers(0, 2**32 - 1))
def test_own_margin_in_row_bands_equals_one_pass(rows, columns, limit, bands, seed):
    """The build's margin in row bands (a window reaching `limit` rows past each band) is the one-pass margin."""
    from basin_atlas.kernels import own_basin_margin, own_basin_margin_in_bands

    rng = np.random.default_rng(seed)
    labels = np.where(rng.random((rows, columns)) < 0.9, 1, rng.integers(-1, 8, size=(rows, columns))).astype(np.int8)
    np.testing.assert_array_equal(own_basin_margin_in_bands(labels, limit, bands), own_basin_margin(labels, limit))
