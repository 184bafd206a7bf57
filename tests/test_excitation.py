"""Excitations of MODEL.md section 10 (kernels.excitation): construction, derived values and refusals."""

import math
import pickle

import numpy as np
import pytest

from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.kernels.excitation import Harmonics, gamma_of, periodic_roots, piecewise_excitation, sinusoid

G = 9.81


def test_sinusoid_from_gamma_and_from_amplitude_agree():
    by_gamma = sinusoid(gamma=2.5, frequency=12.0)
    by_amplitude = sinusoid(amplitude=by_gamma.amplitude, frequency=12.0)
    assert by_gamma == by_amplitude and hash(by_gamma) == hash(by_amplitude)
    assert math.isclose(by_gamma.gamma, 2.5, rel_tol=1e-15)
    assert math.isclose(gamma_of(by_gamma.amplitude, 12.0), 2.5, rel_tol=1e-15)
    assert by_gamma.period == 1 / 12.0
    assert pickle.loads(pickle.dumps(by_gamma)) == by_gamma


def test_state_is_the_sine_and_its_derivatives():
    excitation = sinusoid(amplitude=0.01, frequency=5.0, phase=0.3)
    t = np.linspace(0, 0.4, 7)
    w = 2 * math.pi * 5.0
    x, v, a = excitation.state(t)
    np.testing.assert_allclose(x, 0.01 * np.sin(w * t + 0.3), atol=1e-16)
    np.testing.assert_allclose(v, 0.01 * w * np.cos(w * t + 0.3), atol=1e-14)
    np.testing.assert_allclose(a, -0.01 * w * w * np.sin(w * t + 0.3), atol=1e-12)


@pytest.mark.parametrize("gamma", [1.5, 2.0, 4.0])
def test_sinusoid_release_is_where_sin_equals_one_over_gamma(gamma):
    excitation = sinusoid(gamma=gamma, frequency=10.0, phase=1.0)
    (t,) = excitation.release_times
    theta = excitation.omega * t + 1.0
    assert math.isclose(math.sin(theta), 1 / gamma, rel_tol=1e-13) and math.cos(theta) > 0
    assert 0 <= t < excitation.period


@pytest.mark.parametrize("gamma", [0.5, 1.0])
def test_no_release_at_or_below_gamma_one(gamma):
    assert sinusoid(gamma=gamma, frequency=10.0).release_times.size == 0


def test_harmonics_release_times_are_the_downward_crossings_of_minus_g():
    excitation = Harmonics([0.004, 0.001], 10.0, [1, 3], [0.0, 0.7])
    releases = excitation.release_times
    assert releases.size >= 1
    for t in releases:
        _, _, a = excitation.state(t)
        assert abs(a + G) < 1e-9
        assert excitation.state(t - 1e-6)[2] > -G > excitation.state(t + 1e-6)[2]
    # Between the releases found, a dense sample finds no other downward crossing.
    t = np.linspace(0, excitation.period, 200001)
    a = excitation.state(t)[2] + G
    dense = t[1:][(a[:-1] >= 0) & (a[1:] < 0)]
    assert dense.size == releases.size
    np.testing.assert_allclose(dense, releases, atol=excitation.period / 200000)


def test_periodic_roots_finds_every_root_of_a_cosine_with_its_slope():
    roots = periodic_roots(lambda t: math.cos(3 * t), lambda t: -3 * math.sin(3 * t), 3.0, 9.0, 2 * math.pi)
    expected = [(math.pi / 6 + j * math.pi / 3) for j in range(6)]
    np.testing.assert_allclose([t for t, _ in roots], expected, atol=1e-13)
    assert [s for _, s in roots] == [-1, 1, -1, 1, -1, 1]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(amplitude=0.0, frequency=10.0), "amplitude=0.0"),
        (dict(amplitude=-0.01, frequency=10.0), "amplitude=-0.01"),
        (dict(amplitude=0.01, frequency=0.0), "frequency=0.0"),
        (dict(amplitude=0.01, frequency=-3.0), "frequency=-3.0"),
        (dict(amplitude=math.nan, frequency=10.0), "not finite"),
        (dict(amplitude=0.01, frequency=math.inf), "not finite"),
        (dict(gamma=0.0, frequency=10.0), "gamma=0.0"),
        (dict(gamma=math.inf, frequency=10.0), "not finite"),
        (dict(gamma=2.0, amplitude=0.01, frequency=10.0), "exactly one of"),
        (dict(frequency=10.0), "exactly one of"),
        (dict(amplitude=0.01, frequency=10.0, phase=math.nan), "not finite"),
    ],
)
def test_a_sinusoid_that_cannot_be_built_is_refused(kwargs, message):
    with pytest.raises(BasinAtlasError, match=message):
        sinusoid(**kwargs)


def test_gamma_below_one_is_valid():
    assert sinusoid(gamma=0.3, frequency=10.0).gamma == pytest.approx(0.3)


@pytest.mark.parametrize(
    "args, message",
    [
        (([0.004, 0.001], 10.0, [1]), "one per amplitude"),
        (([0.004, 0.001], 10.0), "harmonics=None"),
        (([0.004, 0.001], 10.0, [1, 0]), "harmonics\\[1\\]=0"),
        (([0.004, 0.001], 10.0, [1, 2.5]), "not an integer"),
        (([0.004, -0.001], 10.0, [1, 2]), "amplitudes\\[1\\]=-0.001"),
        (([0.004, 0.001], 10.0, [1, 2], [0.0]), "one per amplitude"),
    ],
)
def test_bad_harmonics_are_refused(args, message):
    with pytest.raises(BasinAtlasError, match=message):
        Harmonics(*args)


def test_piecewise_excitation_must_close():
    good = piecewise_excitation([0.05, 0.05], [-20.0, 20.0], 0.0, 0.5)
    assert good.period == pytest.approx(0.1)
    with pytest.raises(BasinAtlasError, match="does not close"):
        piecewise_excitation([0.05, 0.06], [-20.0, 20.0], 0.0, 0.5)
    with pytest.raises(BasinAtlasError, match="piece 1 has duration=0.0"):
        piecewise_excitation([0.05, 0.0], [-20.0, 20.0])
    with pytest.raises(BasinAtlasError, match="piece 0 has acceleration=nan"):
        piecewise_excitation([0.05, 0.05], [math.nan, 20.0])


def test_excitation_sections_build_each_kind_and_refuse_unknown_keys():
    from basin_atlas.kernels.excitation import PiecewiseExcitation, excitation_from_mapping

    assert excitation_from_mapping({"kind": "sinusoid", "amplitude": 0.01, "frequency": 5.0}).amplitude == 0.01
    harmonics = excitation_from_mapping({"kind": "harmonics", "amplitudes": [0.004, 0.001], "harmonics": [1, 2],
                                         "frequency": 10.0})  # fmt: skip
    assert harmonics.harmonics == (1, 2)
    pieces = excitation_from_mapping({"kind": "piecewise", "durations": [0.05, 0.05], "accelerations": [-20.0, 20.0],
                                      "start_velocity": 0.5})  # fmt: skip
    assert isinstance(pieces, PiecewiseExcitation)
    with pytest.raises(BasinAtlasError, match="unknown key\\(s\\) \\['amplitudes'\\]"):
        excitation_from_mapping({"kind": "sinusoid", "amplitudes": [0.01], "frequency": 5.0})
    with pytest.raises(BasinAtlasError, match="kind='square'"):
        excitation_from_mapping({"kind": "square", "frequency": 5.0})
    with pytest.raises(BasinAtlasError, match="needs frequency"):
        excitation_from_mapping({"kind": "sinusoid", "gamma": 2.0})
    with pytest.raises(BasinAtlasError, match="does not close"):
        excitation_from_mapping({"kind": "piecewise", "durations": [0.05, 0.07], "accelerations": [-20.0, 20.0]})


def test_the_five_line_vibrated_spec_and_its_checks():
    from pathlib import Path

    from basin_atlas.atlas.bifurcation import parse_vibrated_spec

    text = (Path(__file__).resolve().parents[1] / "workflows" / "specs" / "vibrated.toml").read_text()
    assert len(text.strip().splitlines()) == 5
    spec = parse_vibrated_spec(text)
    assert spec.excitation == sinusoid(gamma=1.2, frequency=10.0) and spec.restitution == 0.8
    assert spec.gammas == (1.2,) and spec.restitutions == (0.8,)
    swept = parse_vibrated_spec(text + '[sweep]\n"excitation.gamma" = [1.1, 1.3]\n"model.restitution" = [0.5, 0.8]\n')
    assert swept.gammas == (1.1, 1.3) and swept.restitutions == (0.5, 0.8)
    with pytest.raises(BasinAtlasError, match="unknown section"):
        parse_vibrated_spec(text + "[chaos]\nstroke = 0.03\n")
    with pytest.raises(BasinAtlasError, match="must be increasing"):
        parse_vibrated_spec(text + '[sweep]\n"excitation.gamma" = [1.3, 1.1]\n')
    with pytest.raises(BasinAtlasError, match="no \\[excitation\\]"):
        parse_vibrated_spec("title = 'x'\n")


def test_the_five_line_spec_is_also_an_atlas_spec_over_e_and_gamma():
    from basin_atlas.pipeline import parse_spec

    spec = parse_spec('[excitation]\nkind = "sinusoid"\ngamma = 1.2\nfrequency = 10.0\n')
    assert spec.dims == ("restitution", "gamma", "frequency", "phase", "x", "v")
    assert spec.parameter_axes() == {"restitution": (0.8,), "gamma": (1.2,), "frequency": (10.0,)}


def test_ragged_harmonics_are_refused_naming_harmonics():
    """The slow signature fuzz found harmonics=[[0.5, 0.1], [0.2]] raising numpy's ValueError."""
    from basin_atlas.kernels.errors import BasinAtlasError
    from basin_atlas.kernels.excitation import Harmonics

    with pytest.raises(BasinAtlasError, match="harmonics="):
        Harmonics(1.0, 1.0, harmonics=[[0.5, 0.1], [0.2]])
