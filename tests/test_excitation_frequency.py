"""The excitation's frequency as an atlas axis (MODEL.md 10): a (Gamma, f) sweep of the vibrated ball, built,
verified, its branches continued across f, and read by slice(frequency=...), info, plot, metrics, export and publish.

At a fixed Gamma and e the sinusoid's dynamics only rescale with f (times as 1/f, velocities as 1/f,
positions as 1/f^2), so the branches found at 10 Hz and 20 Hz must be the same orbits: the same impact
phases t f and the same f v, a check the continuation across f must pass to 1e-9.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner

from basin_atlas.kernels import SimulationSettings
from basin_atlas.kernels.excitation import sinusoid
from basin_atlas.kernels.labels import LABEL_CODES
from basin_atlas.kernels.orbit_search import catalogue_rows, continue_orbit, find_orbits
from basin_atlas.kernels.sinusoid import harmonic_phase_tile_kernel
from basin_atlas.pipeline import build, parse_spec, verify_store
from basin_atlas.pipeline.spec import SpecError
from basin_atlas.workflows.cli import main

SPEC = """title = "vibrated ball, 2 x 2 (Gamma, f)"
[excitation]
kind = "sinusoid"
gamma = 1.2
frequency = 10.0
[model]
restitution = 0.5
[sweep]
"excitation.gamma" = [1.2, 1.6]
"excitation.frequency" = [10.0, 20.0]
[grid]
x = { n = 16 }
v = { n = 16 }
[tiles]
x = 16
v = 16
"""


@pytest.fixture(scope="module")
def spec():
    return parse_spec(SPEC)


@pytest.fixture(scope="module")
def store(spec, tmp_path_factory):
    path = tmp_path_factory.mktemp("frequency") / "frequency.zarr"
    build(spec, path, workers=2, progress=False)
    return path


def test_the_frequency_is_an_axis_and_the_grid_covers_the_largest_stroke(spec):
    assert spec.dims == ("restitution", "gamma", "frequency", "phase", "x", "v")
    assert spec.parameter_axes() == {"restitution": (0.5,), "gamma": (1.2, 1.6), "frequency": (10.0, 20.0)}
    assert parse_spec(spec.to_toml()) == spec and parse_spec(spec.to_toml()).spec_hash == spec.spec_hash
    # each slice keeps its Gamma; its amplitude is Gamma g / omega^2
    for index in spec.parameter_indices():
        paddle = spec.excitation_at(index)
        gamma, frequency = spec.axis_values("gamma")[index[1]], spec.axis_values("frequency")[index[2]]
        assert paddle.frequency == frequency and paddle.gamma == pytest.approx(gamma, rel=1e-14)
        assert paddle.amplitudes[0] == pytest.approx(gamma * 9.81 / (2 * math.pi * frequency) ** 2, rel=1e-14)
    # one (x, v) grid serves every slice: its floor is the largest stroke, Gamma 1.6 at 10 Hz
    stroke = 1.6 * 9.81 / (2 * math.pi * 10.0) ** 2
    assert spec.grid_x.minimum == pytest.approx(-stroke, rel=1e-12)
    assert spec.grid_v.maximum == pytest.approx(math.sqrt(2 * 9.81 * (spec.settings.height_limit + stroke)), rel=1e-12)
    # unswept, the frequency is an axis of length 1 and the paddle is the spec's own
    single = parse_spec(SPEC.replace('"excitation.frequency" = [10.0, 20.0]\n', ""))
    assert single.axis_values("frequency") == (10.0,) and single.excitation_at((0, 1, 0)) == single.paddle.replace(gamma=1.6)


@pytest.mark.parametrize("text, message", [
    (SPEC.replace("gamma = 1.2\n", "amplitude = 0.003\n", 1).replace('"excitation.gamma" = [1.2, 1.6]\n', ""),
     "at a fixed amplitude each frequency has its own Gamma"),
    (SPEC.replace("[10.0, 20.0]", "[0.0, 20.0]"), "excitation.frequency"),
    (SPEC.replace("[10.0, 20.0]", "[20.0, 10.0]"), "excitation.frequency"),
    ('[sweep]\n"excitation.frequency" = [10.0, 20.0]', "unknown key 'excitation.frequency' in [sweep]"),
])
def test_bad_frequency_sweeps_are_refused_naming_the_key(text, message):
    with pytest.raises(SpecError) as error:
        parse_spec(text)
    assert message in str(error.value)


def test_continuation_across_the_frequency_keeps_the_orbit_scaled():
    start, end = (sinusoid(gamma=1.2, frequency=10.0), 0.5), (sinusoid(gamma=1.2, frequency=40.0), 0.5)
    p11 = next(orbit for orbit in find_orbits(*start, l_max=1, k_max=1) if orbit.stable)
    continued = continue_orbit(p11, start, end)
    assert continued is not None
    # time and velocity scale as 1/f at a fixed Gamma: the same orbit, a quarter of the period later
    assert continued.impact_times[0] * 40.0 % 1.0 == pytest.approx(p11.impact_times[0] * 10.0 % 1.0, abs=1e-9)
    assert continued.v_post[0] * 40.0 == pytest.approx(p11.v_post[0] * 10.0, rel=1e-9)


def test_the_branches_are_the_same_orbits_at_every_frequency(spec, store):
    ds = xr.open_zarr(store)
    assert ds.frequency.values.tolist() == [10.0, 20.0] and ds.frequency.attrs["units"] == "Hz"
    assert ds.orbit_exists.dims[-3:] == ("restitution", "gamma", "frequency")
    exists = ds.orbit_exists.values  # (orbit, restitution, gamma, frequency)
    np.testing.assert_array_equal(exists[..., 0], exists[..., 1])
    np.testing.assert_array_equal(ds.orbit_stable.values[..., 0], ds.orbit_stable.values[..., 1])
    assert [name for name, _ in spec.orbits][0] == "P11" and exists.any()
    period = 1.0 / ds.frequency.values
    phase = ds.orbit_impact_time.values / period  # (orbit, impact, restitution, gamma, frequency), cycles
    scaled = ds.orbit_impact_velocity.values * ds.frequency.values
    np.testing.assert_allclose(phase[..., 0], phase[..., 1], atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(scaled[..., 0], scaled[..., 1], rtol=1e-9, equal_nan=True)
    np.testing.assert_allclose(ds.orbit_eigenvalue_modulus.values[..., 0], ds.orbit_eigenvalue_modulus.values[..., 1],
                               rtol=1e-7, equal_nan=True)


def test_every_stored_slice_equals_the_kernel_run_directly_and_verifies(spec, store):
    assert verify_store(store).ok
    ds = xr.open_zarr(store)
    settings = SimulationSettings(classification="model")
    for position, index in enumerate(spec.branch_path()):
        paddle = spec.excitation_at(index)
        label = np.empty((spec.grid_x.n, spec.grid_v.n), dtype=np.int8)
        steps = np.empty(label.shape, dtype=np.int16)
        harmonic_phase_tile_kernel(spec.x(), spec.v(), paddle.kernel_args(), settings.kernel_args(), paddle.gravity,
                                   0.5, catalogue_rows(spec.branches, position), 0.0, label, steps)
        where = dict(restitution=index[0], gamma=index[1], frequency=index[2], phase=0)
        np.testing.assert_array_equal(ds.label.isel(where).values, label)
        np.testing.assert_array_equal(ds.steps.isel(where).values, steps)
    # the same Gamma at two frequencies: different basins on the one (x, v) grid
    assert (ds.label.isel(gamma=0, frequency=0).values != ds.label.isel(gamma=0, frequency=1).values).any()
    assert (ds.label.values == LABEL_CODES["P11"]).any()


def test_readers_select_by_frequency(spec, store, tmp_path):
    from basin_atlas import BasinAtlasError, open_atlas
    from basin_atlas.atlas.export import export_slice
    from basin_atlas.atlas.metrics import atlas_metrics

    atlas = open_atlas(store)
    assert atlas.selection_dims == ("restitution", "gamma", "frequency", "phase")
    ds = xr.open_zarr(store)
    atlas_slice = atlas.slice(gamma=1.2, frequency=20.0)
    np.testing.assert_array_equal(atlas_slice.labels, ds.label.isel(restitution=0, gamma=0, frequency=1, phase=0).values)
    with pytest.raises(BasinAtlasError, match="frequency"):
        atlas.slice(gamma=1.2, frequency=15.0)
    metrics = atlas_metrics(store)
    assert metrics["fraction"].dims == ("restitution", "gamma", "frequency", "phase", "outcome")
    exported = export_slice(store, tmp_path / "slice.npz", format="npz", gamma=1.6, frequency=20.0)
    with np.load(exported) as data:
        np.testing.assert_array_equal(data["label"], atlas.slice(gamma=1.6, frequency=20.0).labels)
    runner = CliRunner()
    info = runner.invoke(main, ["info", str(store)])
    assert info.exit_code == 0, info.output
    assert "frequency [Hz]: 10, 20" in info.output, info.output
    figure = tmp_path / "basins.png"
    plot = runner.invoke(main, ["plot", str(store), "--out", str(figure), "--gamma", "1.2", "--frequency", "20"])
    assert plot.exit_code == 0, plot.output
    assert figure.stat().st_size > 10_000
    unselected = runner.invoke(main, ["plot", str(store), "--out", str(tmp_path / "b.png"), "--gamma", "1.2"])
    assert unselected.exit_code == 1 and "frequency" in unselected.output.strip().splitlines()[-1]


def test_publish_and_verify_a_publication_of_a_frequency_sweep(store, tmp_path):
    from basin_atlas.publication import verify_publication

    out = tmp_path / "published"
    result = CliRunner().invoke(main, ["publish", str(store), "--out", str(out), "--creator",
                                       "Ada Lovelace <ada@example.org>", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert verify_publication(out).ok
    assert "| frequency | 2 | 10 | 20 | Hz |" in (out / "README.md").read_text()
    stac = json.loads((out / "stac" / "collection.json").read_text())
    assert list(stac["cube:dimensions"])[:6] == ["restitution", "gamma", "frequency", "phase", "x", "v"]


def test_the_branch_path_visits_every_slice_once_through_neighbours():
    spec = parse_spec(SPEC.replace("[grid]", '"model.restitution" = [0.5, 0.6, 0.7]\n[grid]')
                      .replace("[10.0, 20.0]", "[10.0, 15.0, 20.0]"))
    path = spec.branch_path()
    assert sorted(path) == spec.parameter_indices() and len(set(path)) == 3 * 2 * 3
    assert all(sum(abs(a - b) for a, b in zip(p, q)) == 1 for p, q in zip(path, path[1:]))
    # with one frequency it is the (e, Gamma) path of an atlas without a frequency sweep
    single = parse_spec(SPEC.replace('"excitation.frequency" = [10.0, 20.0]\n', "")
                        .replace("[grid]", '"model.restitution" = [0.5, 0.6]\n[grid]'))
    assert single.branch_path() == [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)]


def test_a_sum_of_harmonics_keeps_its_shape_and_gamma_across_the_frequency():
    spec = parse_spec('[excitation]\nkind = "harmonics"\namplitudes = [0.002, 0.0005]\nharmonics = [1, 2]\n'
                      'phases = [0.0, 0.5]\nfrequency = 10.0\n[sweep]\n"excitation.frequency" = [10.0, 30.0]\n'
                      "[grid]\nx = { n = 12 }\nv = { n = 12 }\n")
    low, high = spec.excitation_at((0, 0, 0)), spec.excitation_at((0, 0, 1))
    assert low == spec.paddle and high.frequency == 30.0 and high.gamma == pytest.approx(low.gamma, rel=1e-14)
    np.testing.assert_allclose(high.amplitudes, low.amplitudes / 9.0, rtol=1e-14)
    assert spec.grid_x.minimum == -low.max_position
