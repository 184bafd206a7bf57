"""An explicit piecewise parabola as the paddle (MODEL.md 10): the exact map and its Jacobian, Newton's orbits,
the classifier and tile kernel, a stored atlas (build, verify, readers) and the bifurcation diagram.

The pieces are tested against the sinusoid path: N pieces whose accelerations are the sine's mean
acceleration over each piece (so the velocity is the sine's at every piece end and the cycle closes)
give the sinusoid's orbits, labels and period-doubling threshold. The fitted acceleration is a
staircase with steps of about Gamma g 2 pi / N, which bounds how far the threshold may move.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner

from basin_atlas.kernels import SimulationSettings
from basin_atlas.kernels.excitation import piecewise_excitation, sinusoid
from basin_atlas.kernels.orbit_search import catalogue_rows, find_orbits, flip_parameter, sweep_branches
from basin_atlas.kernels.piecewise import piecewise_impact_step, piecewise_phase_tile_kernel
from basin_atlas.kernels.sinusoid import harmonic_phase_tile_kernel
from basin_atlas.pipeline import build, parse_spec, verify_store
from basin_atlas.pipeline.spec import SpecError
from basin_atlas.workflows.cli import main

GRAVITY = 9.81


def fitted_sine(gamma, frequency=10.0, pieces=16384):
    """The piecewise parabola of ``pieces`` equal pieces through the sinusoid's velocity at every piece end."""
    amplitude, omega, period = gamma * GRAVITY / (2 * math.pi * frequency) ** 2, 2 * math.pi * frequency, 1 / frequency
    t = np.arange(pieces + 1) * period / pieces
    velocity = amplitude * omega * np.cos(omega * t)
    return piecewise_excitation(np.full(pieces, period / pieces), np.diff(velocity) / (period / pieces), 0.0,
                                amplitude * omega)


def spec_text(pieces=64, extra=""):
    excitation = fitted_sine(1.2, pieces=pieces)
    table = excitation.trajectory
    return (f'title = "pieces"\n[excitation]\nkind = "piecewise"\ndurations = {table.durations.tolist()}\n'
            f"accelerations = {np.asarray(table.accelerations).tolist()}\nstart_velocity = {table.start_velocity!r}\n"
            f"[model]\nrestitution = 0.5\n{extra}")


def test_the_piecewise_map_jacobian_matches_finite_differences():
    pieces = fitted_sine(1.6, pieces=256)
    paddle, out, plus, minus = pieces.kernel_args(), np.empty(6), np.empty(6), np.empty(6)
    for t, v in [(0.013, 0.6), (0.041, 0.35), (0.07, 0.9)]:
        assert piecewise_impact_step(paddle, GRAVITY, 0.5, t, v, out)
        for column, (dt, dv) in ((2, (1e-7, 0.0)), (3, (0.0, 1e-6))):
            assert piecewise_impact_step(paddle, GRAVITY, 0.5, t + dt, v + dv, plus)
            assert piecewise_impact_step(paddle, GRAVITY, 0.5, t - dt, v - dv, minus)
            step = 2 * (dt + dv)
            assert out[column] == pytest.approx((plus[0] - minus[0]) / step, rel=1e-4, abs=1e-6)
            assert out[column + 2] == pytest.approx((plus[1] - minus[1]) / step, rel=1e-4, abs=1e-5)


def test_newton_on_the_pieces_finds_the_sinusoids_orbits():
    pieces, sine = fitted_sine(1.2), sinusoid(gamma=1.2, frequency=10.0)
    found, expected = find_orbits(pieces, 0.5, k_max=2), find_orbits(sine, 0.5, k_max=2)
    assert [(o.l, o.k, o.stable) for o in found] == [(o.l, o.k, o.stable) for o in expected]
    assert any(o.stable for o in found)
    for a, b in zip(found, expected):
        np.testing.assert_allclose(a.impact_times, b.impact_times, atol=1e-6 * sine.period)
        np.testing.assert_allclose(a.v_post, b.v_post, rtol=1e-6)
        assert a.eigenvalue_modulus == pytest.approx(b.eigenvalue_modulus, rel=1e-3)


def test_the_period_doubling_threshold_of_16384_pieces_is_the_sinusoids():
    pieces = fitted_sine(1.2)
    p11 = next(o for o in find_orbits(pieces, 0.5, l_max=1, k_max=1) if o.stable)
    threshold = flip_parameter(lambda gamma: pieces.replace(gamma=gamma), 0.5, p11, 1.2, 2.0, tolerance=1e-9)
    theory = math.sqrt(math.pi**2 / 9 + 100 / 81)  # MODEL.md 10, e = 0.5
    # measured 1.2e-4; the staircase's relative step 2 pi / N bounds it by Gamma_PD 2 pi / 16384 = 5.9e-4
    assert abs(threshold - theory) < theory * 2 * math.pi / 16384


def test_the_piecewise_tile_kernel_labels_as_the_sinusoid_does():
    pieces, sine = fitted_sine(1.2), sinusoid(gamma=1.2, frequency=10.0)
    rules = SimulationSettings(classification="model").kernel_args()
    xs, vs = np.linspace(-0.003, 2.0, 40), np.linspace(-6.3, 6.3, 40)
    labels = []
    for excitation, kernel in ((sine, harmonic_phase_tile_kernel), (pieces, piecewise_phase_tile_kernel)):
        branches = sweep_branches([(excitation, 0.5)])
        label, steps = np.empty((40, 40), np.int8), np.empty((40, 40), np.int16)
        kernel(xs, vs, excitation.kernel_args(), rules, GRAVITY, 0.5, catalogue_rows(branches, 0), 0.0, label, steps)
        labels.append(label)
    assert (labels[0] == 1).sum() > 100  # P11's basin
    assert np.mean(labels[0] == labels[1]) > 0.99


# ------------------------------------------------------------------------------------------ the atlas
@pytest.fixture(scope="module")
def spec():
    return parse_spec(spec_text(extra='[sweep]\n"model.restitution" = [0.5, 0.6]\n[grid]\nx = { n = 16 }\nv = { n = 16 }\n'))


@pytest.fixture(scope="module")
def store(spec, tmp_path_factory):
    path = tmp_path_factory.mktemp("pieces") / "pieces.zarr"
    build(spec, path, workers=1, progress=False)
    return path


def test_a_piecewise_atlas_builds_verifies_and_equals_the_kernel(spec, store):
    assert spec.dims == ("restitution", "gamma", "frequency", "phase", "x", "v")
    assert parse_spec(spec.to_toml()) == spec and parse_spec(spec.to_toml()).spec_hash == spec.spec_hash
    assert spec.grid_x.minimum == pytest.approx(spec.paddle.min_position) and spec.orbits[0] == ("P11", 1)
    assert verify_store(store).ok
    ds = xr.open_zarr(store)
    assert ds.attrs["excitation_kind"] == "piecewise" and ds.attrs["excitation_pieces"] == 64
    settings = SimulationSettings(classification="model")
    for position, index in enumerate(spec.branch_path()):
        label = np.empty((16, 16), np.int8)
        steps = np.empty((16, 16), np.int16)
        piecewise_phase_tile_kernel(spec.x(), spec.v(), spec.paddle.kernel_args(), settings.kernel_args(), GRAVITY,
                                    spec.parameters_at(index).restitution, catalogue_rows(spec.branches, position),
                                    0.0, label, steps)  # fmt: skip
        where = dict(restitution=index[0], gamma=0, frequency=0, phase=0)
        np.testing.assert_array_equal(ds.label.isel(where).values, label)
        np.testing.assert_array_equal(ds.steps.isel(where).values, steps)
    assert (ds.label.values == 1).any()
    runner = CliRunner()
    info = runner.invoke(main, ["info", str(store)])
    assert info.exit_code == 0 and "kind = piecewise, durations = [64 values]" in info.output, info.output
    assert runner.invoke(main, ["verify", str(store)]).exit_code == 0


@pytest.mark.parametrize("extra, message", [
    ('[sweep]\n"excitation.gamma" = [1.2, 1.4]\n', 'the pieces fix the paddle\'s Gamma and frequency'),
    ('[sweep]\n"excitation.frequency" = [10.0, 20.0]\n', 'the pieces fix the paddle\'s Gamma and frequency'),
])
def test_piecewise_sweeps_of_gamma_or_frequency_are_refused(extra, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(spec_text(extra=extra))


def test_pieces_that_do_not_close_are_refused_at_spec_check():
    text = ('[excitation]\nkind = "piecewise"\ndurations = [0.05, 0.06]\naccelerations = [-20.0, 20.0]\n'
            "start_velocity = 0.5\n")
    with pytest.raises(SpecError, match="does not close"):
        parse_spec(text)


def test_the_bifurcation_diagram_of_pieces(tmp_path):
    path = tmp_path / "pieces.toml"
    path.write_text(spec_text())
    runner = CliRunner()
    result = runner.invoke(main, ["bifurcation", str(path), "--range", "1.1:1.7", "--values", "24", "--states", "6",
                                  "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "period doubling of P11 at gamma = 1.4" in result.output  # 64 pieces: 1.498, the sine's 1.527
    with np.load(tmp_path / "out" / "bifurcation.npz") as data:
        assert np.isfinite(data["phase"]).any()
    basins = runner.invoke(main, ["bifurcation", str(path), "--range", "1.1:1.7", "--basins", "--out",
                                  str(tmp_path / "b")])
    assert basins.exit_code == 1 and "--basins needs kind 'sinusoid' or 'harmonics'" in basins.output
