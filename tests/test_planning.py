"""Reliability study, planner and pattern study on a small real atlas built by the pipeline."""

import collections
import dataclasses
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from basin_atlas import atlas, kernels
from basin_atlas.atlas.evaluation import reliability_study
from basin_atlas.atlas.patterns import all_patterns, pattern_study
from basin_atlas.atlas.planner import assignments, find_assignment, initial_balls, orbit_name, plan, replay
from basin_atlas.atlas.switching import SwitchPoint, switch_candidates
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.pipeline import build, parse_spec
from basin_atlas.workflows.cli import main

SPEC = """
title = "planning test atlas"
[grid]
x = { n = 96 }
v = { n = 96 }
[tiles]
x = 48
v = 48
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("planning") / "atlas.zarr"
    build(parse_spec(SPEC), path, workers=1, progress=False)
    return path


@pytest.fixture(scope="module")
def small_atlas(store):
    return atlas.open(store)


def test_all_patterns_are_the_125_multisets():
    patterns = all_patterns()
    assert len(patterns) == 125 and len(set(patterns)) == 125
    assert collections.Counter(len(p) for p in patterns) == {1: 5, 2: 15, 3: 35, 4: 70}


def test_switch_candidates_are_phase_instants():
    times, index = switch_candidates(1.0, 0.2, [0.75, 0.25], 2.0)
    assert np.all(np.diff(times) > 0) and times[0] > 1.0 and times[-1] <= 2.0
    np.testing.assert_allclose(times[index == 0], 1.0 + 0.2 * np.arange(1, 6))  # bottom points after the start
    np.testing.assert_allclose(times[index == 1], 1.1 + 0.2 * np.arange(5))


def test_reliability_study_is_deterministic_and_fractions(small_atlas):
    kwargs = dict(trials=20, seed=5, noise_levels=(0.0, 1e-2), give_up=60.0)
    first = reliability_study(small_atlas, **kwargs)
    second = reliability_study(small_atlas, **kwargs)
    assert first.to_csv() == second.to_csv()  # (NaN switching times compare unequal as floats)
    assert len(first.rows) == 5 * 5 * 2
    for row in first.rows:
        assert row.reliability == row.verified / row.trials
        assert row.verified <= row.switched <= row.trials
        assert row.gave_up == row.trials - row.switched
    # The direct method simulates the state it switches on; without noise it is never wrong.
    for orbit in first.orbits:
        row = first.row(orbit, "direct", 0.0)
        assert row.verified == row.switched
    assert first.row("P11", "ra").reliability >= first.row("P11", "nna").reliability - 0.2
    assert "| P13 |" in first.to_markdown() and first.to_csv().count("\n") == 51


def test_reliability_study_bad_input(small_atlas):
    with pytest.raises(ValueError, match="method='fast' is not a known method"):
        reliability_study(small_atlas, trials=2, methods=["fast"])
    with pytest.raises(ValueError, match="orbit='P14' is not a known orbit"):
        reliability_study(small_atlas, trials=2, orbits=["P14"])
    with pytest.raises(ValueError, match="noise level -0.1"):
        reliability_study(small_atlas, trials=2, noise_levels=[-0.1])
    with pytest.raises(ValueError, match="trials=0"):
        reliability_study(small_atlas, trials=0)
    with pytest.raises(BasinAtlasError, match=r"noise_levels=\[\] must be a non-empty list"):
        reliability_study(small_atlas, trials=2, noise_levels=[])
    with pytest.raises(BasinAtlasError, match=r"methods=\[\] must be a non-empty list of names, e.g. \['nna'"):
        reliability_study(small_atlas, trials=2, methods=[])


def test_identical_balls_without_noise_stay_together():
    """Bit-identical balls under chaos never separate; with the default noise they do within 50 impacts."""
    params = kernels.ModelParameters()
    design = kernels.StabilizingDesign(params)
    chaos, _ = kernels.chaos_paddle(params, 0.0)
    x0, v0, e = initial_balls(design, 2, 3, restitution_noise=0.0, start_perturbation=0.0)
    balls = kernels.BallStates(0.0, x0, v0, e)
    x, v, _ = balls.sample(chaos, np.linspace(0.1, 500.0, 5000))
    assert np.array_equal(x[0], x[1]) and np.array_equal(v[0], v[1])

    separated = 0
    for seed in range(10):
        x0, v0, e = initial_balls(design, 2, seed, restitution_noise=0.005, start_perturbation=1e-6)
        balls = kernels.BallStates(0.0, x0, v0, e)
        times = np.linspace(0.05, 60.0, 12000)
        x, v, _ = balls.sample(chaos, times)
        apart = np.flatnonzero(np.abs(x[0] - x[1]) > 0.01)
        single = kernels.BallStates(0.0, x0[:1], v0[:1], e[:1])
        single.sample(chaos, times[: apart[0] + 1] if apart.size else times)
        if apart.size and single.impacts[0] <= 50:
            separated += 1
    assert separated == 10


def test_identical_balls_cannot_take_two_orbits(small_atlas):
    result = plan(small_atlas, "P11,P12A", method="waa", seed=1, restitution_noise=0.0, start_perturbation=0.0, give_up=60.0)
    assert not result.success and result.attempts == []


@pytest.mark.parametrize(
    "pattern, member, expect",
    [
        # Ball 0 only ever fits P12A, ball 1 only P11: the first candidate where both hold is 2.
        (("P11", "P12A"), {"P11": [[1, 0, 0, 0], [0, 0, 1, 1]], "P12A": [[0, 1, 1, 0], [0, 0, 0, 0]]}, (2, ("P12A", "P11"))),
        # Repeated orbit: both balls must be P11.
        (("P11", "P11"), {"P11": [[1, 1, 0, 1], [0, 1, 1, 1]]}, (1, ("P11", "P11"))),
        # Three balls, pattern with a repeat; candidate 0 has two balls in P13 but nobody in P11.
        (("P11", "P13", "P13"), {"P11": [[0, 0, 1], [0, 1, 0], [0, 0, 0]], "P13": [[1, 1, 0], [1, 0, 1], [1, 0, 1]]}, (2, ("P11", "P13", "P13"))),
        # No assignment at all.
        (("P11", "P21"), {"P11": [[1, 1], [1, 1]], "P21": [[0, 0], [0, 0]]}, (None, None)),
    ],
)
def test_assignment(pattern, member, expect):
    member = {k: np.array(v, dtype=bool) for k, v in member.items()}
    assert find_assignment(member, pattern) == expect


def test_assignments_are_distinct_permutations():
    assert len(assignments(("P11", "P11", "P12A", "P13"))) == 12
    assert len(assignments(("P11", "P12A", "P12B", "P13"))) == 24


@pytest.mark.parametrize("method", ["ra", "waa", "direct"])
def test_successful_plan_really_yields_the_pattern(small_atlas, method):
    pattern = ("P11", "P12A")
    result = plan(small_atlas, pattern, method=method, seed=4, give_up=120.0)
    assert result.success
    switch = SwitchPoint(result.params, result.settings, result.attempts[-1].phase)
    x = np.array([b.switch_position for b in result.balls])
    v = np.array([b.switch_velocity for b in result.balls])
    e = np.array([b.restitution for b in result.balls])
    labels, _ = switch.outcome(x, v, restitution=e)
    assert collections.Counter(orbit_name(c) for c in labels) == collections.Counter(pattern)
    # The replay passes through the recorded switch states.
    heights, _ = replay(result, np.array([result.switch_time]))
    np.testing.assert_allclose(heights[:, 0], x, atol=1e-12)
    assert result.time_to_pattern == pytest.approx(result.switch_time - result.chaos_start)


def test_plan_is_reproducible(small_atlas):
    a = plan(small_atlas, "P11,P12B,P13", method="waa", seed=11, give_up=120.0, measurement_noise=1e-3)
    b = plan(small_atlas, "P11,P12B,P13", method="waa", seed=11, give_up=120.0, measurement_noise=1e-3)
    assert a.to_dict() == b.to_dict()
    json.dumps(a.to_dict())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(pattern="P11,P14"), r"pattern entry 'P14' is not an orbit"),
        (dict(pattern="P11,P11,P11,P11,P11"), r"has 5 balls; the cloverleaf paddle juggles at most 4"),
        (dict(pattern="P11", balls=2), r"balls=2 must equal the pattern's length 1"),
        (dict(pattern="P11", measurement_noise=-1e-3), r"measurement_noise=-0.001 is outside the valid range \[0.0, 1000000.0\]; it is a standard deviation"),
        (dict(pattern="P11", restitution_noise=-0.1), r"restitution_noise=-0.1 is outside the valid range"),
        (dict(pattern="P11", phases=[0.5]), r"phase=0.5 is not in the atlas; available values are \[0.75\]"),
        (dict(pattern="P11", method="best"), r"method='best' is not a known method"),
        (dict(pattern="P11", restitution=0.9), r"restitution=0.9 is not in the atlas"),
        (dict(pattern="P11", seed=-1), r"seed=-1 is outside the valid range \[0, inf\]"),
    ],
)
def test_plan_bad_input(small_atlas, kwargs, match):
    with pytest.raises(ValueError, match=match):
        plan(small_atlas, **kwargs)


def test_cli_plan_evaluate_patterns(store, tmp_path):
    runner = CliRunner()
    out = tmp_path / "plan.json"
    fig = tmp_path / "plan.png"
    result = runner.invoke(main, ["plan", str(store), "--pattern", "P11,P12A", "--method", "waa", "--seed", "4",
                                  "--json", str(out), "--out", str(fig)])  # fmt: skip
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["pattern"] == ["P11", "P12A"] and data["success"] is True
    assert {"x_m", "v_m_per_s"} == set(data["balls"][0]["switch_state"])
    assert fig.stat().st_size > 10_000
    result = runner.invoke(main, ["plan", str(store), "--pattern", "P11,P99"])
    assert result.exit_code != 0 and "P99" in result.output

    result = runner.invoke(main, ["evaluate", str(store), "--trials", "5", "--noise", "0", "--give-up", "30",
                                  "--out", str(tmp_path / "ev")])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (tmp_path / "ev" / "table.csv").read_text().count("\n") == 26
    assert (tmp_path / "ev" / "reliability_noise_0.png").exists()
    assert (tmp_path / "ev" / "table.md").read_text().startswith(f"# Reliability study of {store}\n")


def test_reliability_study_names_its_atlas(small_atlas, store):
    study = reliability_study(small_atlas, trials=2, methods=["waa"], orbits=["P11"], give_up=10.0)
    assert small_atlas.location == str(store) and study.source == str(store)
    assert study.markdown().startswith(f"# Reliability study of {store}\n")


def test_pattern_study_small(small_atlas):
    study = pattern_study(small_atlas, seeds=2, method="waa", give_up=30.0, patterns=[("P11",), ("P11", "P12A"), ("P21", "P21", "P21", "P21")])
    assert [r.pattern for r in study.rows] == [("P11",), ("P11", "P12A"), ("P21", "P21", "P21", "P21")]
    for row in study.rows:
        assert row.success_rate == row.successes / row.seeds
        assert math.isnan(row.median_time) == (row.successes == 0)
    assert study.rows[0].success_rate == 1.0


def test_thesis_method_uses_waa_for_p21_only(small_atlas):
    from basin_atlas.atlas.switching import method_for

    assert [method_for("thesis", o) for o in ("P11", "P12A", "P12B", "P13", "P21")] == ["ra"] * 4 + ["waa"]
    assert method_for("ca", "P21") == "ca"
    study = reliability_study(small_atlas, trials=10, seed=2, methods=["thesis", "ra", "waa"], give_up=60.0)
    same = lambda a, b: repr(dataclasses.replace(a, method=b.method)) == repr(b)  # noqa: E731  (NaN-safe)
    for orbit in ("P11", "P13"):
        assert same(study.row(orbit, "ra"), study.row(orbit, "thesis"))
    assert same(study.row("P21", "waa"), study.row("P21", "thesis"))


# ------------------------------------------------------------------------- the model of an atlas


def _without(dataset, key):
    """A copy of an atlas Dataset whose attributes lack ``key`` (the store itself is untouched)."""
    copy = dataset.copy()
    copy.attrs = {name: value for name, value in dataset.attrs.items() if name != key}
    return copy


def test_atlas_model_is_the_stored_spec_at_the_selection(small_atlas):
    from basin_atlas.atlas.model import atlas_model

    spec = parse_spec(small_atlas.dataset.attrs["spec_toml"])  # pipeline's own parser is the reference
    params, settings = atlas_model(small_atlas, small_atlas.slice(phase=0.75).selection)
    assert params == spec.parameters and settings == spec.settings
    assert atlas_model(small_atlas.dataset) == (params, settings)  # the Dataset serves as well


def test_atlas_model_of_a_swept_atlas_takes_the_slice_values(small_store):
    from basin_atlas.atlas.model import atlas_model

    swept = atlas.open(small_store)  # conftest's store sweeps the restitution over [0.75, 0.8]
    spec = parse_spec(swept.dataset.attrs["spec_toml"])
    for index, restitution in enumerate((0.75, 0.8)):
        params, settings = atlas_model(swept, swept.slice(phase=0.75, restitution=restitution).selection)
        assert params == spec.parameters_at((index, 0, 0, 0, 0)) and params.restitution == restitution
        assert settings == spec.settings


def test_a_store_without_its_spec_is_an_error_never_the_defaults(small_atlas):
    from basin_atlas.atlas.model import atlas_model

    bare = atlas.Atlas(_without(small_atlas.dataset, "spec_toml"))
    for run in (lambda: atlas_model(bare, {}), lambda: plan(bare, "P11"),
                lambda: reliability_study(bare, trials=2)):
        with pytest.raises(BasinAtlasError, match=r"no 'spec_toml' attribute .* built by `basin-atlas build`"):
            run()


def test_a_stored_spec_missing_a_key_or_a_bad_selection_is_an_error(small_atlas, small_store):
    from basin_atlas.atlas.model import atlas_model

    dataset = small_atlas.dataset.copy()
    dataset.attrs = {**dataset.attrs, "spec_toml": dataset.attrs["spec_toml"].replace("max_impacts = 100\n", "")}
    with pytest.raises(BasinAtlasError, match=r"has no \[simulation\] max_impacts"):
        atlas_model(dataset)
    dataset.attrs["spec_toml"] = "[model\n"
    with pytest.raises(BasinAtlasError, match="not valid TOML"):
        atlas_model(dataset)
    with pytest.raises(BasinAtlasError, match=r"unknown key\(s\) \['speed'\]"):
        atlas_model(small_atlas, {"speed": 1.0})
    with pytest.raises(BasinAtlasError, match=r"restitution=0.7 is not in the atlas; available values are \[0.8\]"):
        atlas_model(small_atlas, {"restitution": 0.7})
    # The one selection rule: a value within 1e-9 selects the axis value, which the model then takes.
    assert atlas_model(small_atlas, {"restitution": 0.7 + 0.1})[0].restitution == 0.8
    dataset.attrs["spec_toml"] = small_atlas.dataset.attrs["spec_toml"].replace("gravity = 9.81", "gravity = -1.0")
    with pytest.raises(BasinAtlasError, match=r"does not describe a valid model: gravity=-1.0 is outside"):
        atlas_model(dataset)
    swept = atlas.open(small_store)  # conftest's store sweeps the restitution
    with pytest.raises(BasinAtlasError, match=r"gives no restitution; the atlas sweeps it over \[0.75, 0.8\]"):
        atlas_model(swept, {"phase": 0.75})


# ------------------------------------------------------------------------------- progress bars


def test_progress_bars_change_no_result(small_atlas):
    kwargs = dict(trials=5, seed=1, noise_levels=(0.0, 1e-2), methods=["waa", "direct"], give_up=20.0)
    assert reliability_study(small_atlas, progress=True, **kwargs).to_csv() == \
        reliability_study(small_atlas, **kwargs).to_csv()
    patterns = [("P11",), ("P11", "P12A")]
    seen = []
    with_bar = pattern_study(small_atlas, seeds=2, method="waa", give_up=20.0, patterns=patterns, progress=True)
    legacy = pattern_study(small_atlas, seeds=2, method="waa", give_up=20.0, patterns=patterns, progress=seen.append)
    assert with_bar.to_csv() == legacy.to_csv()
    assert seen == legacy.rows  # a callable (the old interface) is called once per finished pattern


def test_progress_bar_uses_tqdm_auto_or_runs_without_it(monkeypatch, caplog):
    import logging
    import sys

    from basin_atlas.atlas.switching import progress_bar

    items = [1, 2, 3]
    assert progress_bar(items, progress=False) is items
    bar = progress_bar(items, progress=True, description="test")
    assert type(bar).__module__.startswith("tqdm") and list(bar) == items
    for name in ("tqdm.auto", "tqdm.std", "tqdm.notebook"):  # as if tqdm were not installed
        monkeypatch.setitem(sys.modules, name, None)
    with caplog.at_level(logging.DEBUG, logger="basin_atlas"):
        assert progress_bar(items, progress=True) is items
    assert "tqdm is not installed" in caplog.text


def test_pattern_study_bad_input(small_atlas):
    with pytest.raises(BasinAtlasError, match="seeds=0 is outside the valid range"):
        pattern_study(small_atlas, seeds=0)
    with pytest.raises(BasinAtlasError, match=r"patterns=\[\] holds no pattern"):
        pattern_study(small_atlas, patterns=[])
    with pytest.raises(BasinAtlasError, match="max_balls=5 is outside the valid range"):
        all_patterns(5)


def test_cli_plan_no_fusion_is_the_measured_state_planner(small_atlas, store, tmp_path):
    # --no-fusion is plan(fuse_impacts=False): the same run to the last field; the default fuses the impact times.
    runner = CliRunner()
    args = ["plan", str(store), "--pattern", "P11,P12A", "--seed", "4", "--give-up", "60"]
    runs = {}
    for flag in ("--no-fusion", "--fuse-impacts"):
        out = tmp_path / f"plan{flag}.json"
        result = runner.invoke(main, [*args, flag, "--json", str(out)])
        assert result.exit_code == 0, result.output
        runs[flag] = json.loads(out.read_text())
    for fuse, flag in ((False, "--no-fusion"), (True, "--fuse-impacts")):
        direct = plan(small_atlas, "P11,P12A", seed=4, give_up=60.0, fuse_impacts=fuse).to_dict()
        assert runs[flag] == json.loads(json.dumps(direct))
    assert runs["--no-fusion"] != runs["--fuse-impacts"]
