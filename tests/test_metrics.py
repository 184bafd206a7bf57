"""Basin metrics (MODEL.md section 8): synthetic slices with known answers, brute-force references, atlases."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from basin_atlas import BasinAtlasError
from basin_atlas.atlas.metrics import (
    CORE_ORBITS,
    METRIC_OUTCOMES,
    OFFSETS,
    RADII,
    atlas_metrics,
    best_designs,
    box_entropy,
    metrics_table,
    slice_metrics,
    uncertain_fractions,
)
from basin_atlas.kernels import basin_margin, membership_table
from basin_atlas.kernels.labels import LABEL_CODES, ORBIT_NAMES, OUTSIDE, P11, P12A, P13A, P13B, P13C
from basin_atlas.workflows.cli import main

from conftest import read_arrays

LN2 = math.log(2.0)


def binary_entropy(p):
    return -(p * math.log(p) + (1 - p) * math.log(1 - p))


def union_index(name):
    return METRIC_OUTCOMES.index(name)


# ---------------------------------------------------------------------------------------- basin entropy


def test_half_plane_split_gives_the_analytic_boundary_entropy_for_the_box_layout():
    # 53 x 47 points, box 5: 10 x 9 complete boxes; the split at column 13 cuts box column 2 at 3 of 5 points.
    labels = np.full((53, 47), P11, dtype=np.int8)
    labels[:, 13:] = P12A
    labels[50:, :] = P13A  # the incomplete bottom edge boxes are dropped: this never counts
    labels[:, 45:] = P13B  # nor the incomplete right edge
    labels[0, 30] = OUTSIDE  # drops box (0, 6), a box without a boundary
    metrics = slice_metrics(labels, box=5)
    expected = binary_entropy(3 / 5)
    assert metrics.boxes[0] == 89 and metrics.boundary_boxes[0] == 10
    assert metrics.boundary_basin_entropy[0] == pytest.approx(expected, rel=1e-12)
    assert metrics.basin_entropy[0] == pytest.approx(expected * 10 / 89, rel=1e-12)
    assert metrics.boundary_basin_entropy[0] < LN2  # a smooth boundary is below Daza's fractal criterion


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 40), columns=st.integers(1, 40), split=st.integers(0, 40), box=st.integers(1, 7))
def test_half_plane_split_property(rows, columns, split, box):
    labels = np.full((rows, columns), P11, dtype=np.int8)
    labels[:, split:] = P12A
    n_boxes, n_boundary, s_b, s_bb = box_entropy(labels, box)
    row_boxes, column_boxes = rows // box, columns // box
    assert n_boxes == row_boxes * column_boxes
    cut = split % box != 0 and split < column_boxes * box
    if n_boxes == 0:
        assert math.isnan(s_b) and math.isnan(s_bb)
    elif not cut:
        assert (n_boundary, s_b) == (0, 0.0) and math.isnan(s_bb)
    else:
        assert n_boundary == row_boxes
        assert s_bb == pytest.approx(binary_entropy((split % box) / box), rel=1e-12)
        assert s_b == pytest.approx(s_bb / column_boxes, rel=1e-12)


@pytest.mark.parametrize("box", [2, 5, 8])
def test_checkerboard_of_boxes_aligned_with_the_boxes_has_zero_basin_entropy(box):
    i, j = np.indices((12 * box + box - 1, 9 * box + 1))  # ragged far edges are dropped
    labels = np.where(((i // box) + (j // box)) % 2 == 0, P11, P12A).astype(np.int8)
    metrics = slice_metrics(labels, box=box)
    assert metrics.basin_entropy[0] == 0.0 and metrics.boundary_boxes[0] == 0 and metrics.boxes[0] == 12 * 9
    assert math.isnan(metrics.boundary_basin_entropy[0])
    shifted = slice_metrics(np.roll(labels, 1, axis=1), box=box)  # misaligned by one point: every box is cut
    assert shifted.boundary_boxes[0] == shifted.boxes[0]
    assert shifted.basin_entropy[0] == pytest.approx(binary_entropy(1 / box), rel=1e-12)


def test_random_two_outcome_field_has_basin_entropy_near_ln2():
    rng = np.random.default_rng(7)
    labels = np.where(rng.random((600, 600)) < 0.5, P11, P12A).astype(np.int8)
    metrics = slice_metrics(labels, box=5)
    # The exact expectation of a box's entropy for 25 fair coin flips (a little below ln 2).
    expected = sum(math.comb(25, m) / 2**25 * (binary_entropy(m / 25) if 0 < m < 25 else 0.0) for m in range(26))
    standard_error = 0.1 / math.sqrt(metrics.boxes[0])  # the per-box entropy varies by well under 0.1
    assert metrics.basin_entropy[0] == pytest.approx(expected, abs=5 * standard_error)
    assert metrics.basin_entropy[0] == pytest.approx(LN2, abs=0.03)
    assert metrics.boundary_basin_entropy[0] > LN2 - 0.03
    # A random field has no smooth boundary: f(k) is flat, alpha ~ 0 and D ~ 2.
    assert metrics.uncertainty_exponent[0] == pytest.approx(0.0, abs=0.02)
    assert metrics.boundary_dimension[0] == pytest.approx(2.0, abs=0.02)


# --------------------------------------------------------------------------------- uncertainty exponent


@pytest.mark.parametrize("shape", ["line", "circle"])
def test_smooth_boundary_has_uncertainty_exponent_one_and_dimension_one(shape):
    i, j = np.indices((512, 512))
    if shape == "line":
        inside = j * 0.37 + i < 300
    else:
        inside = (i - 250.3) ** 2 + (j - 260.7) ** 2 < 170.0**2
    labels = np.where(inside, P11, P12A).astype(np.int8)
    metrics = slice_metrics(labels)
    assert np.all(np.diff(metrics.uncertain_fraction[0]) > 0)
    assert metrics.uncertainty_exponent[0] == pytest.approx(1.0, abs=0.05)
    assert metrics.boundary_dimension[0] == pytest.approx(1.0, abs=0.05)


def brute_uncertain(labels, k):
    nx, nv = labels.shape
    counted = uncertain = 0
    for i in range(nx):
        for j in range(nv):
            neighbours = [(i - k, j), (i + k, j), (i, j - k), (i, j + k)]
            if labels[i, j] == OUTSIDE or not all(0 <= a < nx and 0 <= b < nv for a, b in neighbours):
                continue
            values = [labels[a, b] for a, b in neighbours]
            if OUTSIDE in values:
                continue
            counted += 1
            uncertain += any(value != labels[i, j] for value in values)
    return counted, (uncertain / counted if counted else math.nan)


label_fields = st.tuples(st.integers(1, 24), st.integers(1, 24), st.integers(0, 2**32 - 1), st.integers(2, 11))


def random_labels(rows, columns, seed, codes):
    rng = np.random.default_rng(seed)
    return rng.integers(OUTSIDE, OUTSIDE + codes, size=(rows, columns)).astype(np.int8)


@settings(max_examples=40, deadline=None)
@given(label_fields)
def test_uncertain_fractions_equal_brute_force(field):
    labels = random_labels(*field)
    counted, fraction = uncertain_fractions(labels)
    for position, k in enumerate(OFFSETS):
        expected_count, expected_fraction = brute_uncertain(labels, k)
        assert counted[position] == expected_count
        np.testing.assert_equal(fraction[position], expected_fraction)


def test_uncertainty_exponent_is_nan_when_an_offset_sees_no_boundary():
    labels = np.full((40, 40), P11, dtype=np.int8)
    metrics = slice_metrics(labels)
    assert np.all(metrics.uncertain_fraction[0] == 0.0)
    assert math.isnan(metrics.uncertainty_exponent[0]) and math.isnan(metrics.boundary_dimension[0])
    assert math.isnan(slice_metrics(labels[:30, :30]).uncertain_fraction[0][-1])  # k = 16 has no point


# ------------------------------------------------------------------- fractions, convergence, robust core


def brute_core(labels, codes, r):
    basin = np.isin(labels, codes)
    nx, nv = labels.shape
    inside = 0
    for i, j in zip(*np.nonzero(basin)):
        lo_i, hi_i, lo_j, hi_j = i - (r - 1), i + r, j - (r - 1), j + r
        if lo_i >= 0 and lo_j >= 0 and hi_i <= nx and hi_j <= nv and basin[lo_i:hi_i, lo_j:hi_j].all():
            inside += 1
    return inside / basin.sum() if basin.sum() else math.nan


@settings(max_examples=40, deadline=None)
@given(label_fields, st.integers(1, 8))
def test_fractions_sum_to_one_and_every_per_outcome_metric_equals_brute_force(field, box):
    labels = random_labels(*field)
    labels[labels > 3] = P13B  # larger basins, so that some cores exist
    rng = np.random.default_rng(field[2])
    steps = rng.integers(0, 100, size=labels.shape).astype(np.int16)
    margin = np.stack([basin_margin(labels, membership_table((LABEL_CODES[o],)), 127) for o in ORBIT_NAMES])
    metrics = slice_metrics(labels, steps, margin, box=box)
    in_region = np.count_nonzero(labels != OUTSIDE)
    assert metrics.points_in_region == in_region
    if in_region:
        assert metrics.fraction[:-1].sum() == pytest.approx(1.0, rel=1e-12)
    for position, name in enumerate(METRIC_OUTCOMES):
        codes = (P13A, P13B, P13C) if name == "P13" else (LABEL_CODES[name],)
        members = np.isin(labels, codes)
        assert metrics.points[position] == members.sum()
        np.testing.assert_allclose(metrics.mean_steps[position], steps[members].mean() if members.any() else np.nan)
    for position, orbit in enumerate(CORE_ORBITS):
        codes = (P13A, P13B, P13C) if orbit == "P13" else (LABEL_CODES[orbit],)
        for r_position, r in enumerate(RADII):
            np.testing.assert_allclose(metrics.robust_core_fraction[position, r_position], brute_core(labels, codes, r))
    # The stored margin and the one computed from the labels give the same core.
    np.testing.assert_array_equal(slice_metrics(labels, steps, None, box=box).robust_core_fraction,
                                  metrics.robust_core_fraction)


def test_p13_union_partition_merges_the_three_phases():
    labels = np.full((30, 30), P13A, dtype=np.int8)
    labels[:, 12:] = P13B
    labels[:, 22:] = P13C
    metrics = slice_metrics(labels, box=5)
    assert metrics.boundary_boxes.tolist() == [2 * 6, 0]
    assert metrics.basin_entropy[1] == 0.0 and math.isnan(metrics.uncertainty_exponent[1])
    assert metrics.fraction[union_index("P13")] == 1.0
    assert metrics.robust_core_fraction[CORE_ORBITS.index("P13"), 0] == 1.0  # r = 1: the whole union


def test_bad_input_is_refused_with_a_clear_message():
    labels = np.ones((10, 10), dtype=np.int8)
    with pytest.raises(BasinAtlasError, match="box=0"):
        slice_metrics(labels, box=0)
    unwritten = labels.copy()
    unwritten[0, 0] = -128
    with pytest.raises(BasinAtlasError, match="never written"):
        slice_metrics(unwritten)
    with pytest.raises(BasinAtlasError, match="margin has shape"):
        slice_metrics(labels, margin=np.zeros((3, 10, 10), dtype=np.int8))
    with pytest.raises(BasinAtlasError, match="steps has shape"):
        slice_metrics(labels, steps=np.zeros((9, 10)))


# ---------------------------------------------------------------------------------------------- atlases


def assert_same_slice_metrics(dataset_point, eager):
    for name in ("points_in_region", "points", "fraction", "mean_steps", "robust_core_fraction", "boxes",
                 "boundary_boxes", "basin_entropy", "boundary_basin_entropy", "uncertainty_points",
                 "uncertain_fraction", "uncertainty_exponent", "boundary_dimension"):
        np.testing.assert_array_equal(dataset_point[name].values, getattr(eager, name), err_msg=name)


def test_metrics_on_an_atlas_equal_the_eager_metrics_of_its_slices(small_store):
    metrics = atlas_metrics(small_store, box=4)
    assert dict(metrics.sizes) == {"restitution": 2, "apex_height": 1, "impact_acceleration": 1, "stroke": 1,
                                   "chaos_acceleration": 1, "phase": 1, "outcome": len(METRIC_OUTCOMES),
                                   "orbit": len(CORE_ORBITS), "radius": 4, "offset": 5, "partition": 2}
    np.testing.assert_array_equal(metrics.restitution.values, [0.75, 0.8])
    arrays = read_arrays(small_store)
    for r in range(2):
        labels, steps = arrays["label"][r, 0, 0, 0, 0, 0], arrays["steps"][r, 0, 0, 0, 0, 0]
        eager = slice_metrics(labels, steps, arrays["margin"][:, r, 0, 0, 0, 0, 0], box=4)
        assert_same_slice_metrics(metrics.isel(restitution=r, apex_height=0, impact_acceleration=0, stroke=0,
                                               chaos_acceleration=0, phase=0), eager)
        assert eager.points_in_region > 0 and eager.fraction[union_index("P11")] > 0.1
    fractions = metrics.fraction.sel(outcome=[name for name in METRIC_OUTCOMES if name != "P13"]).sum("outcome")
    np.testing.assert_allclose(fractions.values, 1.0, rtol=1e-12)
    best = {row["orbit"]: row for row in best_designs(metrics, 2)}
    core = metrics.robust_core_fraction.sel(orbit="P11", radius=2).values.ravel()
    assert best["P11"]["robust_core_fraction"] == np.nanmax(core)
    assert best["P11"]["selection"]["restitution"] == [0.75, 0.8][int(np.nanargmax(core))]
    with pytest.raises(BasinAtlasError, match="radius=3"):
        best_designs(metrics, 3)
    table = metrics_table(metrics)
    assert len(table) == 2 * len(METRIC_OUTCOMES)
    assert table.query("outcome == 'P11'")["fraction"].tolist() == metrics.fraction.sel(outcome="P11").values.ravel().tolist()


def test_incomplete_atlas_is_refused(small_spec, tmp_path):
    from basin_atlas.kernels import orbit_catalogue
    from basin_atlas.pipeline import TilePlan
    from basin_atlas.pipeline.metadata import initialize_store

    store = tmp_path / "empty.zarr"
    plan = TilePlan.from_spec(small_spec)
    catalogues = {index: orbit_catalogue(small_spec.parameters_at(index), small_spec.settings)
                  for index in small_spec.parameter_indices()}
    initialize_store(store, small_spec, plan, catalogues)
    with pytest.raises(BasinAtlasError, match="incomplete"):
        atlas_metrics(store)


def test_metrics_command_writes_the_cube_table_report_and_figure(small_store, tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["metrics", str(small_store), "--out", str(out), "--box", "4", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "best design" in result.output and "S_bb" in result.output
    written = xr.open_zarr(out / "metrics.zarr")
    expected = atlas_metrics(small_store, box=4)
    xr.testing.assert_identical(written.load(), expected)
    table = pd.read_csv(out / "metrics.csv")
    assert len(table) == 2 * len(METRIC_OUTCOMES) and set(table.outcome) == set(METRIC_OUTCOMES)
    report = (out / "metrics.md").read_text()
    assert "## Best design" in report and "| P13 |" in report
    assert (out / "continuation.png").stat().st_size > 10_000
    bad = CliRunner().invoke(main, ["metrics", str(tmp_path / "missing.zarr"), "--out", str(out)])
    assert bad.exit_code == 1 and bad.output.strip().startswith("Error:") and len(bad.output.strip().splitlines()) == 1


def test_metrics_study_writes_nothing_and_the_writer_renders_only_the_formats_asked_for(small_store, tmp_path):
    import json

    from basin_atlas.atlas.metrics import metrics_rows, metrics_study
    from basin_atlas.atlas.report import write_result

    result = metrics_study(small_store, box=4, radius=4)
    assert list(tmp_path.iterdir()) == []
    written = write_result(result, tmp_path / "out", formats=("csv", "json"))
    assert sorted(path.name for path in (tmp_path / "out").iterdir()) == ["metrics.csv", "metrics.json"]
    assert list(written) == ["table", "json"]
    table = pd.read_csv(written["table"])
    assert len(table) == len(metrics_rows(result.metrics)) == 2 * len(METRIC_OUTCOMES)
    document = json.loads(written["json"].read_text())
    expected = best_designs(result.metrics, 4)
    assert [row["orbit"] for row in document["best_designs"]] == [row["orbit"] for row in expected]
    assert document["radius"] == 4 and document["attrs"]["box_size"] == 4
    with pytest.raises(BasinAtlasError, match=r"formats=\('pdf',\)"):
        write_result(result, tmp_path / "bad", formats=("pdf",))
    with pytest.raises(BasinAtlasError, match=r"radius=3"):
        metrics_study(small_store, radius=3)


def test_continuation_figure_has_one_column_per_swept_axis(small_store, tmp_path):
    from basin_atlas.atlas.figures import basin_continuation_figure

    metrics = atlas_metrics(small_store)
    figure = basin_continuation_figure(metrics, radius=2)
    assert len(figure.axes) == 3
    lines = figure.axes[0].get_lines()
    assert len(lines) == len(CORE_ORBITS)
    np.testing.assert_array_equal(lines[0].get_ydata(), metrics.fraction.sel(outcome="P11").values.ravel())


@pytest.mark.slow
def test_metrics_spec_builds_and_measures_a_restitution_sweep(tmp_path):
    out = tmp_path / "spec"
    spec = tmp_path / "sweep.toml"
    from basin_atlas.workflows.spec_catalog import builtin_spec_text

    text = builtin_spec_text("metrics").replace("n = 256", "n = 64").replace("x = 128", "x = 64").replace(
        "v = 128", "v = 64")
    spec.write_text(text)
    result = CliRunner().invoke(main, ["metrics", str(spec), "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    metrics = xr.open_zarr(out / "metrics.zarr").load()
    assert metrics.sizes["restitution"] >= 5
    for r in range(metrics.sizes["restitution"]):
        atlas = read_arrays(out / "atlas.zarr")
        eager = slice_metrics(atlas["label"][r, 0, 0, 0, 0, 0], atlas["steps"][r, 0, 0, 0, 0, 0],
                              atlas["margin"][:, r, 0, 0, 0, 0, 0])
        assert_same_slice_metrics(metrics.isel(restitution=r, apex_height=0, impact_acceleration=0, stroke=0,
                                               chaos_acceleration=0, phase=0), eager)
    shutil.rmtree(out / "atlas.zarr")
