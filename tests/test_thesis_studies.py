"""Continuation, feasibility (Fig. 2.6) and Chapter 4 stability: against closed forms and the simulator."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from basin_atlas.atlas.feasibility import FEASIBILITY_KEYS, feasibility_study
from basin_atlas.atlas.stability import (
    STABILITY_KEYS,
    SWITCHING_KEYS,
    analytic_modulus,
    finite_difference_moduli,
    impact_piece_basins,
    switching_comparison,
)
from basin_atlas.atlas.study_spec import parse_study_spec
from basin_atlas.kernels import ModelParameters, SimulationSettings, StabilizingDesign, classify_states
from basin_atlas.kernels import labels as L
from basin_atlas.kernels.chaos import stability_limit
from basin_atlas.kernels.continuation import (
    OrbitNotFound,
    continue_orbit,
    orbit_fixed_point,
    solve_fixed_point,
)
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.kernels.feasibility import drop_balls

G = 9.81
E = 0.8


# ------------------------------------------------------------------------------------ continuation


def test_p11_period_doubling_over_ap_matches_4_17():
    branch = continue_orbit(orbit_fixed_point(), "impact_acceleration", np.linspace(-4.905, -11.0, 120))
    assert branch.end_reason == ""
    [event] = branch.events
    assert event.kind == "period_doubling"
    assert abs(event.value - (-2 * G * (1 + E**2) / (1 + E) ** 2)) < 1e-6
    assert event.stable_side == "above" and abs(event.eigenvalue + 1) < 1e-5
    # |lambda| along the exact-map branch is (4.17) everywhere.
    assert np.max(np.abs(branch.modulus - analytic_modulus(branch.values, E, G))) < 1e-9
    low, high = branch.stable_interval()
    assert low > event.value and high == pytest.approx(-4.905)
    # Central differences of the simulated map agree too (MODEL.md section 7: to 1e-6).
    a = np.array([-11.0, -9.5, -6.0, -2.5])
    assert np.max(np.abs(finite_difference_moduli(ModelParameters(), a) - analytic_modulus(a, E, G))) < 1e-6


def test_p11_period_doubling_over_restitution_closed_form():
    # At a_p = -9.85 the limit 2g(1+e^2)/(1+e)^2 falls to |a_p| at e = r - sqrt(r^2 - 1), r = |a|/(2g - |a|).
    a = 9.85
    params = ModelParameters(impact_acceleration=-a)
    r = a / (2 * G - a)
    expected = r - math.sqrt(r * r - 1)
    branch = continue_orbit(orbit_fixed_point(params), "restitution", np.linspace(0.8, 0.95, 60), params)
    [event] = branch.events
    assert event.kind == "period_doubling" and abs(event.value - expected) < 1e-6
    assert event.stable_side == "below"


def test_p11_upper_end_of_the_stable_interval():
    # The fold (eigenvalue +1) of (4.17) is at a_p = 0, where p(+1) = -a_p (1 + e)^2 / g vanishes; no design
    # closes there: the impact piece (c v1 / |a_p| long) no longer fits in the period below
    # |a_p| = c g (1 - e) / (2 (1 + e)).  The branch ends exactly there, still stable, with no fold.
    c = 3.5
    boundary = -c * G * (1 - E) / (2 * (1 + E))
    branch = continue_orbit(orbit_fixed_point(), "impact_acceleration", np.linspace(-4.905, -0.5, 200))
    assert branch.end_reason.startswith("design")
    assert abs(branch.end_value - boundary) < 1e-6
    assert not branch.events
    assert np.all(branch.fold > 0) and np.allclose(branch.fold, -branch.values * (1 + E) ** 2 / G, rtol=1e-8)
    assert np.all(branch.stable) and branch.modulus[-1] == pytest.approx(E, abs=1e-9)


@pytest.mark.parametrize(("orbit", "k"), [("P12", 2), ("P13", 3)])
def test_p1k_branch_over_c_ends_at_its_closed_form(orbit, k):
    # P1k sits on the impact piece where the paddle moves at k v1, so it exists for c > k only.
    branch = continue_orbit(orbit_fixed_point(orbit=orbit), "start_velocity_factor", np.linspace(3.5, 1.5, 100),
                            name=orbit)
    assert branch.end_reason.startswith("border collision (impact 0") and "newton" in branch.end_reason
    assert abs(branch.end_value - k) < 1e-6


def test_branches_are_continuous_and_exact():
    # P12's impact time is v1 / a_p in closed form, along the whole branch.
    branch = continue_orbit(orbit_fixed_point(orbit="P12"), "impact_acceleration", np.linspace(-4.905, -9.0, 200))
    v1 = G * math.sqrt(2 * 0.1 / G) * (1 - E) / (1 + E)
    assert np.max(np.abs(branch.times - v1 / branch.values)) < 1e-10
    p21 = continue_orbit(orbit_fixed_point(orbit="P21"), "apex_height", np.linspace(0.1, 0.2, 200))
    assert p21.end_reason == ""
    assert np.max(np.abs(np.diff(p21.times))) < 2e-3
    assert np.max(np.abs(np.diff(p21.modulus))) < 2e-2


def test_newton_failure_is_reported():
    design = StabilizingDesign(ModelParameters())
    with pytest.raises(OrbitNotFound, match="no P11 fixed point"):
        solve_fixed_point(design, 1, 1, 0.05, 30.0)
    with pytest.raises(OrbitNotFound, match="no P13 fixed point|P13"):
        orbit_fixed_point(ModelParameters(start_velocity_factor=2.5), "P13")
    with pytest.raises(BasinAtlasError, match="parameter='gravity'"):
        continue_orbit(orbit_fixed_point(), "gravity", [9.81, 9.7])


# ------------------------------------------------------------------------------------- feasibility


def _feasibility_spec(text):
    return parse_study_spec(text, {"feasibility": FEASIBILITY_KEYS})


def test_feasibility_apexes_and_catalogue():
    result = feasibility_study(_feasibility_spec("[feasibility]\nfrequencies = 4\ndrops = 300\n"))
    ds = result.dataset
    assert result.problems == []
    h1 = ds["apex_height"].values
    for name, k in (("P11", 1), ("P12A", 2), ("P12B", 2), ("P13A", 3), ("P13B", 3), ("P13C", 3)):
        reached = ds["count"].sel(orbit=name).values > 0
        above = ds["apex_above_impact"].sel(orbit=name, impact=0).values
        assert np.all(np.abs(above[reached] - k * k * h1[reached]) < 1e-9), name
    assert ds["count"].sel(orbit="P11").values.all() and ds["count"].sel(orbit="P21").values.all()
    reached = ds["count"].values > 0
    assert np.all(ds["in_catalogue"].values[reached])
    assert ds["count"].sel(orbit="OTHER").values.sum() == 0
    assert np.all(ds["outcome_count"].values.sum(axis=1) == 300)
    assert np.allclose(ds["frequency"].values, 1 / (2 * np.sqrt(2 * h1 / G)))
    assert h1.max() == pytest.approx(2.0 / 9)  # P13's apex 9 h1 just fits under the height limit


def test_drop_kernel_agrees_with_the_classifier():
    heights = np.linspace(0.01, 2.0, 200)
    drop = drop_balls(heights)
    design = drop.design
    labels, steps = classify_states(heights, np.zeros_like(heights), trajectory=design.trajectory,
                                    join_time=design.trajectory.start_time, stabilizing_period=design.period,
                                    t0=design.trajectory.start_time)
    assert np.array_equal(labels, drop.labels) and np.array_equal(steps, drop.steps)
    orbit = (drop.labels >= L.P11) & (drop.labels <= L.P21)
    assert np.all(np.isfinite(drop.times[orbit])) and np.all(drop.orders[orbit] >= 1)


# ---------------------------------------------------------------------------- Chapter 4 stability


def test_impact_piece_basins_converge_to_their_orbit():
    section = {**STABILITY_KEYS, "tau_points": 41, "w_points": 41}
    params, settings = ModelParameters(), SimulationSettings()
    basins, failures = impact_piece_basins(params, settings, section)
    assert failures == [] and [b.orbit for b in basins] == ["P11", "P12", "P13", "P21"]
    design = StabilizingDesign(params)
    codes = {"P11": (L.P11,), "P12": (L.P12A, L.P12B), "P13": (L.P13A, L.P13B, L.P13C), "P21": (L.P21,)}
    for basin in basins:
        counts = [basin.converged(n).sum() for n in (10, 20, 50, 100)]
        assert counts == sorted(counts) and counts[-1] > 0, basin.orbit
        # A converged initial condition, simulated by the atlas's classifier from that impact, reaches the orbit.
        i, j = np.argwhere(basin.converged(100))[::7].T
        t = basin.point.time + basin.taus[i]
        v_pre = basin.point.velocity_before + G * basin.ws[j]
        x, u = np.array([design.trajectory.state(s)[:2] for s in t]).T
        v_post = -E * v_pre + (1 + E) * u
        labels, _ = classify_states(x, v_post, trajectory=design.trajectory, join_time=design.trajectory.start_time,
                                    stabilizing_period=design.period, t0=t)
        assert np.mean(np.isin(labels, codes[basin.orbit])) > 0.95, basin.orbit
    p11 = basins[0]
    centre = np.argmin(np.abs(p11.taus)), np.argmin(np.abs(p11.ws))
    assert 0 <= p11.iterations[centre] <= 10


def test_switching_comparison_rows():
    params, settings = ModelParameters(), SimulationSettings()
    basins, _ = impact_piece_basins(params, settings, {**STABILITY_KEYS, "tau_points": 61, "w_points": 61})
    section = {**SWITCHING_KEYS, "trials": 12, "give_up": 15.0, "phases": 8, "grid": 96}
    rows = switching_comparison(params, settings, basins, section, 100)
    assert {(r.chapter, r.orbit, r.method) for r in rows} == {
        (c, o, m) for c in (3, 4) for o in ("P11", "P12", "P13", "P21") for m in ("nna", "waa", "ca", "ra")}
    for r in rows:
        assert 0 <= r.verified <= r.switched <= r.trials == 12
        assert r.reliability == r.verified / 12
        assert math.isnan(r.mean_switch_time) == (r.switched == 0)
    p11 = next(r for r in rows if (r.chapter, r.orbit, r.method) == (4, "P11", "nna"))
    assert p11.reliability >= 0.75
    # RA accepts a subset of what NNA accepts around every grid point, so it never switches earlier.
    for chapter in (3, 4):
        nna = next(r for r in rows if (r.chapter, r.orbit, r.method) == (chapter, "P11", "nna"))
        ra = next(r for r in rows if (r.chapter, r.orbit, r.method) == (chapter, "P11", "ra"))
        assert ra.switched <= nna.switched


def test_study_spec_errors():
    with pytest.raises(BasinAtlasError, match=r"\[feasibility\] has no key 'drop'"):
        _feasibility_spec("[feasibility]\ndrop = 3\n")
    with pytest.raises(BasinAtlasError, match=r"unknown section \[grid\]"):
        _feasibility_spec("[grid]\nx = 3\n")
    spec = _feasibility_spec("[model]\nrestitution = 0.75\n[feasibility]\ndrops = 7\n")
    assert spec.params.restitution == 0.75 and spec.section("feasibility")["drops"] == 7
    assert stability_limit(0.75) == pytest.approx(2 * G * (1 + 0.75**2) / 1.75**2)


def test_builtin_study_specs_spell_out_the_defaults():
    from basin_atlas.atlas.study_spec import load_study_spec
    from basin_atlas.workflows.spec_catalog import builtin_spec_names, builtin_study_spec_text

    sections = {"feasibility": {"feasibility": FEASIBILITY_KEYS},
                "stability": {"stability": STABILITY_KEYS, "switching": SWITCHING_KEYS}}
    for name, keys in sections.items():
        spec = load_study_spec(name, keys, builtin_study_spec_text)
        assert spec.params == ModelParameters() and spec.settings == SimulationSettings()
        for section, defaults in keys.items():
            assert spec.section(section) == defaults, (name, section)
        assert name not in builtin_spec_names()  # not an atlas spec


def test_cli_feasibility(tmp_path):
    from basin_atlas.workflows.cli import main

    spec = tmp_path / "f.toml"
    spec.write_text("[feasibility]\nfrequencies = 3\ndrops = 60\n")
    result = CliRunner().invoke(main, ["feasibility", str(spec), "--out", str(tmp_path / "f"), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "P11: reached at 3 frequencies" in result.output and "problems: 0" in result.output
    assert (tmp_path / "f" / "feasibility.png").exists() and (tmp_path / "f" / "feasibility.zarr").exists()
    import xarray as xr

    assert xr.open_zarr(tmp_path / "f" / "feasibility.zarr", consolidated=False)["count"].shape == (3, 8)
    bad = CliRunner().invoke(main, ["feasibility", "nonexistent-spec", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 1 and bad.output.count("Error:") == 1


@pytest.mark.slow
def test_cli_stability(tmp_path):
    from basin_atlas.workflows.cli import main

    spec = tmp_path / "s.toml"
    spec.write_text('[stability]\nparameters = ["impact_acceleration"]\nsteps = 40\nfd_points = 5\n'
                    "tau_points = 21\nw_points = 21\n")
    result = CliRunner().invoke(main, ["stability", str(spec), "--out", str(tmp_path / "s"), "--no-switching",
                                       "--no-progress"])
    assert result.exit_code == 0, result.output
    assert re.search(r"P11 over impact_acceleration: period_doubling at -9\.9311111", result.output)
    for name in ("branches.zarr", "local_stability.png", "impact_basins.png", "impact_basins.zarr", "stability.md"):
        assert (tmp_path / "s" / name).exists(), name
