"""The chaos attractor study (issue 5, item 1): kernels.chaos against analytic facts, and the workflow end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from basin_atlas import atlas
from basin_atlas.atlas.attractor import (
    OVERLAP_METHODS,
    lyapunov_sweep,
    overlap_fractions,
    sensitivity_runs,
    study_cases,
)
from basin_atlas.atlas.studies import run_attractor_study
from basin_atlas.kernels import ModelParameters, chaos_trajectory, impact_sequence
from basin_atlas.kernels.chaos import bottom_point_states, height_bound, impact_step, lyapunov_exponents
from basin_atlas.pipeline import build, parse_spec
from basin_atlas.workflows.cli import main

G = 9.81
E = 0.8

#: The attractor spec (three strokes, as in Tables 3.2/3.3) on a 32 x 32 grid: one tile per slice.
TINY_ATTRACTOR_SPEC = """
title = "tiny attractor atlas"
[grid]
x = { n = 32 }
v = { n = 32 }
[tiles]
x = 32
v = 32
[sweep]
"chaos.stroke" = [0.02, 0.025, 0.03]
"""


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    store = tmp_path_factory.mktemp("attractor") / "tiny.zarr"
    build(parse_spec(TINY_ATTRACTOR_SPEC), store, workers=1, progress=False)
    return store


def p1_fixed_point(stroke, acceleration):
    """The P1 chaos orbit (one impact per period T_c) on the -a_c piece: (impact time [s], post-impact velocity [m/s])."""
    period = math.sqrt(32 * stroke / acceleration)
    top_speed = math.sqrt(2 * stroke * acceleration)
    paddle_speed = G * period * (1 - E) / (2 * (1 + E))  # v+ = g T_c / 2 = -e v- + (1 + e) u
    return (top_speed - paddle_speed) / acceleration, G * period / 2


# ----------------------------------------------------------------------------------- impact map


def test_impact_step_follows_the_simulation_and_its_jacobian_matches_finite_differences():
    trajectory = chaos_trajectory(0.03, 2 * G)
    sequence = impact_sequence(trajectory, 0.5, 0.0, restitution=E, max_impacts=200, release_at_rest=True)
    for n in range(100, 160):
        t, v = sequence.times[n], sequence.v_post[n]
        if sequence.times[n + 1] - t < 1e-3:
            continue  # a rest: the simulation releases the ball, the map does not
        t_next, v_next, jacobian = impact_step(trajectory, t, v, restitution=E)
        assert t_next == pytest.approx(sequence.times[n + 1], abs=1e-12)
        assert v_next == pytest.approx(sequence.v_post[n + 1], abs=1e-12)
        step = 1e-7
        numeric = np.empty((2, 2))
        for column, (dt, dv) in enumerate(((step, 0.0), (0.0, step))):
            plus = impact_step(trajectory, t + dt, v + dv, restitution=E)[:2]
            minus = impact_step(trajectory, t - dt, v - dv, restitution=E)[:2]
            numeric[:, column] = np.subtract(plus, minus) / (2 * step)
        np.testing.assert_allclose(jacobian, numeric, rtol=1e-5, atol=1e-6 * np.abs(jacobian).max())
        # det J = -e (v_n - u_n) / (v^-_{n+1} - u_{n+1}) (kernels.chaos docstring).
        u_before = trajectory.state(t)[1]
        u_after = trajectory.state(t_next)[1]
        v_pre = v - G * (t_next - t)
        assert np.linalg.det(jacobian) == pytest.approx(-E * (v - u_before) / (v_pre - u_after), rel=1e-9)


def test_p1_fixed_point_is_a_fixed_point_of_the_map():
    acceleration = 0.9 * G
    t, v = p1_fixed_point(0.03, acceleration)
    trajectory = chaos_trajectory(0.03, acceleration)
    t_next, v_next, _ = impact_step(trajectory, t, v, restitution=E)
    assert t_next - t == pytest.approx(trajectory.period, abs=1e-12)
    assert v_next == pytest.approx(v, abs=1e-12)


# ------------------------------------------------------------------------------------- Lyapunov


def test_largest_lyapunov_exponent_is_clearly_positive_at_2g_and_the_sum_is_2_ln_e():
    estimate = lyapunov_exponents(chaos_trajectory(0.03, 2 * G), 0.5, 0.0, restitution=E, impacts=5000)
    assert not estimate.came_to_rest and estimate.sticking_cycle == 0
    assert 1.5 < estimate.largest < 1.9  # 1.69 per impact over 20,000 impacts
    assert 3.0 < estimate.largest_per_second < 4.5  # 3.7 per second
    # The determinant telescopes to e^2 per impact; resets and end effects leave a small remainder.
    assert estimate.largest + estimate.smallest == pytest.approx(2 * math.log(E), abs=0.02)


def test_lyapunov_exponents_on_the_stable_p1_orbit_below_g_equal_ln_e():
    # At a = -0.9 g the P1 impact has complex eigenvalues of modulus e (MODEL.md 7, (4.17)): both exponents ln e.
    acceleration = 0.9 * G
    t, v = p1_fixed_point(0.03, acceleration)
    trajectory = chaos_trajectory(0.03, acceleration)
    x = trajectory.state(t)[0]
    estimate = lyapunov_exponents(trajectory, x, v * 1.001, start_time=t, restitution=E, impacts=5000, transient=100)
    assert estimate.largest == pytest.approx(math.log(E), abs=2e-3)
    assert estimate.smallest == pytest.approx(math.log(E), abs=2e-3)
    assert estimate.rests == 0


def test_absorbing_regimes_give_minus_infinity():
    # a_c = 1.025 g: the flight from the release point returns to rest after 16 impacts, every time.
    cycle = lyapunov_exponents(chaos_trajectory(0.03, 1.025 * G), 0.3, 0.0, restitution=E, impacts=5000)
    assert cycle.sticking_cycle == 16 and cycle.largest == -math.inf and not cycle.came_to_rest
    # a_c = 0.5 g < g: no piece falls faster than the ball, so a resting ball is never released.
    rest = lyapunov_exponents(chaos_trajectory(0.03, 0.5 * G), 0.3, 0.0, restitution=E, impacts=5000)
    assert rest.came_to_rest and rest.largest == -math.inf


def test_lyapunov_rejects_bad_input_with_the_value():
    with pytest.raises(ValueError, match=r"impacts=0"):
        lyapunov_exponents(chaos_trajectory(), 0.5, 0.0, impacts=0)
    with pytest.raises(ValueError, match=r"restitution=1\.5"):
        lyapunov_exponents(chaos_trajectory(), 0.5, 0.0, restitution=1.5)


# ---------------------------------------------------------------------- samples and Proposition 1


@pytest.mark.parametrize("stroke", [0.02, 0.03])
def test_proposition_1_bound_holds_over_the_samples(stroke):
    states = bottom_point_states(stroke, 2 * G, 0.5, samples=20_000, burn_in=100, restitution=E)
    bound = height_bound(stroke, 2 * G, E)
    assert bound == pytest.approx(162 * stroke)  # ((1.8/0.2)^2 * 2) A
    apex = np.where(states.resting, states.position, states.position + states.velocity**2 / (2 * G))
    assert apex.max() == states.max_apex <= bound
    # The sampled apex is the run's true maximum: it exceeds what a flight between two bottom points reaches.
    period = math.sqrt(32 * stroke / (2 * G))
    assert states.max_apex > stroke + G * period**2 / 2
    # The bound is conservative by a factor of about 2.4 (thesis: 4.86 m against ~2.06 m at A = 0.03).
    assert 2.0 < bound / states.max_apex < 2.8
    # Resting balls sit on the paddle at the bottom point (-A, 0); every sample is above the paddle.
    assert np.all(states.position[states.resting] == pytest.approx(-stroke))
    assert states.position.min() >= -stroke - 1e-12


def test_height_bound_matches_model_section_7():
    assert height_bound(0.03, 2 * G) == pytest.approx(4.86, abs=1e-12)
    with pytest.raises(ValueError, match=r"stroke=-0\.01"):
        height_bound(-0.01, 2 * G)


def test_bottom_point_states_reject_a_ball_below_the_paddle():
    with pytest.raises(ValueError, match=r"position=-0\.1 m is below the paddle"):
        bottom_point_states(0.03, 2 * G, -0.1)


# ----------------------------------------------------------------------------------- sensitivity


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_sensitivity_runs_separate_within_a_handful_of_impacts(seed):
    result = sensitivity_runs(ModelParameters(), np.random.default_rng(seed))
    assert abs(result["height_a"][0] - result["height_b"][0]) == pytest.approx(1e-5, rel=1e-6)
    # No resemblance after a handful of impacts (thesis: six); 1.7 per impact gives ln(1000)/1.7 ~ 4.
    assert 2 <= result["separation_impact"] <= 8
    # Before the separation the two runs stay within the 1 cm threshold.
    before = result["time"] < result["separation_time"]
    assert np.all(np.abs(result["height_a"][before] - result["height_b"][before]) <= 0.01)


# ------------------------------------------------------------------------------- overlap, workflow


def test_overlap_fractions_are_fractions_and_reproducible(tiny_store):
    opened = atlas.open(tiny_store)
    cases, swept = study_cases(opened)
    assert swept == ["stroke"] and [case.parameters.stroke for case in cases] == [0.02, 0.025, 0.03]
    case = cases[-1]
    atlas_slice = opened.slice(phase=0.75, **case.selection)
    runs = []
    for _ in range(2):
        states = bottom_point_states(0.03, 2 * G, 0.4, samples=5000, restitution=E)
        runs.append({method: overlap_fractions(atlas_slice, states.position, states.velocity, method)
                     for method in OVERLAP_METHODS})
    assert runs[0] == runs[1]
    for fractions in runs[0].values():
        orbit_total = sum(fractions[orbit] for orbit in ("P13", "P12A", "P12B", "P11", "P21"))
        assert all(0.0 <= value <= 1.0 for value in fractions.values())
        assert orbit_total + fractions["unknown"] + fractions["none"] == pytest.approx(1.0 + fractions["several"])
        assert fractions["P11"] > 0.1  # P11 has the largest basin; the thesis finds 0.30 (WAA)
    # WAA with alpha = 0.85 > 1/2 accepts at most one orbit: the labels partition the samples.
    assert runs[0]["waa"]["several"] == 0.0


def test_study_rejects_an_atlas_without_the_bottom_phase(tmp_path):
    store = tmp_path / "phase.zarr"
    build(parse_spec(TINY_ATTRACTOR_SPEC.replace("[sweep]", "[switch]\nphase = [0.5]\n[sweep]")), store,
          workers=1, progress=False)
    with pytest.raises(ValueError, match=r"phase = 0\.75"):
        study_cases(atlas.open(store))


@pytest.mark.slow
def test_cli_builds_the_spec_and_writes_every_file_reproducibly(tmp_path):
    spec = tmp_path / "attractor.toml"
    spec.write_text(TINY_ATTRACTOR_SPEC)
    arguments = ["--samples", "2000", "--seed", "7", "--lyapunov-impacts", "300", "--burn-in", "200"]
    first = CliRunner().invoke(main, ["attractor", str(spec), "--out", str(tmp_path / "one"), "--workers", "1",
                                      *arguments])
    assert first.exit_code == 0, first.output
    assert "largest Lyapunov exponent at a_c = 2 g" in first.output
    out = tmp_path / "one"
    expected = ["attractor.md", "attractor_samples.npz", "strange_attractor.png", "sensitivity.png",
                "onset_of_chaos.png", "lyapunov.png"]
    expected += [f"attractor_over_basins_A{stroke:g}.png" for stroke in (0.02, 0.025, 0.03)]
    expected += [f"{table}.{suffix}" for table in ("overlap_waa", "overlap_ca", "height_bound", "lyapunov")
                 for suffix in ("md", "csv")]
    summary = (out / "attractor.md").read_text()
    for name in expected:
        assert (out / name).stat().st_size > 0, name
        assert name.split(".")[0] in summary or name == "attractor.md", name
    samples = np.load(out / "attractor_samples.npz")
    assert samples["position"].shape == (3, 2000)
    np.testing.assert_array_equal(samples["stroke"], [0.02, 0.025, 0.03])
    bound_rows = (out / "height_bound.csv").read_text().splitlines()
    assert len(bound_rows) == 4 and all(row.endswith("True") for row in bound_rows[1:])

    # The same seed on the store just built reproduces every number.
    second = CliRunner().invoke(main, ["attractor", str(out / "atlas.zarr"), "--out", str(tmp_path / "two"),
                                       *arguments])
    assert second.exit_code == 0, second.output
    for table in ("overlap_waa.csv", "overlap_ca.csv", "height_bound.csv", "lyapunov.csv"):
        assert (tmp_path / "two" / table).read_text() == (out / table).read_text(), table
    np.testing.assert_array_equal(np.load(tmp_path / "two" / "attractor_samples.npz")["velocity"],
                                  samples["velocity"])


def test_run_attractor_study_rejects_bad_arguments(tiny_store, tmp_path):
    with pytest.raises(ValueError, match=r"samples=0"):
        run_attractor_study(atlas.open(tiny_store), tmp_path, samples=0)
    with pytest.raises(ValueError, match=r"onset_accelerations=\[-1\.0\]"):
        run_attractor_study(atlas.open(tiny_store), tmp_path, samples=10, onset_accelerations=[-1.0])


def test_study_rejects_a_store_without_its_spec(tiny_store, tmp_path):
    from basin_atlas.kernels.errors import BasinAtlasError

    dataset = atlas.open(tiny_store).dataset.copy()
    dataset.attrs = {name: value for name, value in dataset.attrs.items() if name != "spec_toml"}
    with pytest.raises(BasinAtlasError, match=r"no 'spec_toml' attribute"):
        study_cases(atlas.Atlas(dataset))
    with pytest.raises(BasinAtlasError, match=r"no 'spec_toml' attribute"):
        run_attractor_study(atlas.Atlas(dataset), tmp_path / "study", samples=10)
    assert not (tmp_path / "study").exists()  # nothing written before the error


def test_study_cases_carry_the_stored_model(tiny_store):
    opened = atlas.open(tiny_store)
    spec = parse_spec(opened.dataset.attrs["spec_toml"])  # pipeline's parser is the reference
    cases, _ = study_cases(opened)
    assert [case.parameters for case in cases] == [spec.parameters_at(index) for index in spec.parameter_indices()]
    assert all(case.settings == spec.settings for case in cases)


def test_lyapunov_sweep_with_a_progress_bar_gives_the_same_rows():
    rows = [lyapunov_sweep(ModelParameters(), [1.5, 2.0], np.random.default_rng(3), impacts=200, transient=50,
                           runs=2, progress=progress) for progress in (False, True)]
    assert rows[0] == rows[1] and [row["a_c / g"] for row in rows[0]] == [1.5, 2.0]


def test_figures_are_plain_figures_and_importing_them_keeps_the_backend():
    import subprocess
    import sys

    # A fresh interpreter: the user chose a backend before importing basin-atlas; it must stay chosen,
    # and no pyplot (global figure state) may be loaded by the figures.
    script = ("import sys, matplotlib; matplotlib.use('svg'); "
              "import basin_atlas.atlas.plots, basin_atlas.atlas.figures, basin_atlas.atlas.attractor; "
              "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend(); "
              "assert 'matplotlib.pyplot' not in sys.modules")
    subprocess.run([sys.executable, "-c", script], check=True)
    from matplotlib.figure import Figure

    from basin_atlas.atlas.figures import lyapunov_figure

    rows = lyapunov_sweep(ModelParameters(), [2.0], np.random.default_rng(0), impacts=100, transient=10, runs=1)
    assert isinstance(lyapunov_figure(rows, E), Figure)  # an atlas.plots.inline_figure (shows in notebooks)
