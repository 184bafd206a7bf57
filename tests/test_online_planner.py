"""The online planner (atlas.online) and the restitution estimator (atlas.restitution), on a small real atlas."""

import json
import math

import numpy as np
import pytest

from basin_atlas import atlas, kernels
from basin_atlas.atlas.online import ObservationError, OnlinePlanner
from basin_atlas.atlas.planner import initial_balls, plan
from basin_atlas.atlas.restitution import RestitutionEstimator, restitution_sample
from basin_atlas.kernels import ModelParameters, StabilizingDesign
from basin_atlas.pipeline import build, parse_spec

SPEC = """
[grid]
x = { n = 96 }
v = { n = 96 }
[tiles]
x = 96
v = 96
[switch]
phase = [0.25, 0.75]
"""


@pytest.fixture(scope="module")
def small_atlas(tmp_path_factory):
    path = tmp_path_factory.mktemp("online") / "atlas.zarr"
    build(parse_spec(SPEC), path, workers=1, progress=False)
    return atlas.open(path)


def _p11_impacts(e, seed=0, impacts=12):
    design = StabilizingDesign(ModelParameters())
    x0, v0, _ = initial_balls(design, 1, seed, restitution_noise=0.0, start_perturbation=1e-6)
    trajectory = design.from_bottom(0.0)
    seq = kernels.impact_sequence(trajectory, x0[0], v0[0], t0=0.0, restitution=e, max_impacts=impacts)
    return trajectory, seq


def test_one_sample_recovers_e_exactly_from_exact_times():
    trajectory, seq = _p11_impacts(0.79)
    states = np.array([trajectory.state(t) for t in seq.times[:3]])
    e, gradient = restitution_sample(seq.times[:3], states[:, 0], states[:, 1], states[:, 2])
    assert e == pytest.approx(0.79, abs=1e-9)
    # The gradient is the derivative in the times: compare with a central difference.
    step = 1e-7
    for i in range(3):
        shifted = [seq.times[:3].copy() for _ in range(2)]
        shifted[0][i] += step
        shifted[1][i] -= step
        values = []
        for times in shifted:
            s = np.array([trajectory.state(t) for t in times])
            values.append(restitution_sample(times, s[:, 0], s[:, 1], s[:, 2])[0])
        assert gradient[i] == pytest.approx((values[0] - values[1]) / (2 * step), rel=1e-4)


def test_estimator_error_matches_its_reported_uncertainty():
    rng = np.random.default_rng(3)
    z = []
    for trial in range(40):
        e = 0.8 + 0.005 * rng.standard_normal()
        trajectory, seq = _p11_impacts(e, seed=trial)
        estimator = RestitutionEstimator(0.8, 0.005, 1e-4)
        for t in seq.times + 1e-4 * rng.standard_normal(seq.times.size):
            estimator.observe(t, *trajectory.state(t))
        estimate = estimator.estimate()
        assert estimate.samples == seq.times.size - 2 and estimate.std < 0.001  # far below the prior's 0.005
        z.append((estimate.mean - e) / estimate.std)
    assert 0.4 < np.sqrt(np.mean(np.square(z))) < 1.5  # the reported sd is the error's scale


def test_estimator_skips_the_flight_after_a_rest_and_restores():
    trajectory, seq = _p11_impacts(0.8)
    estimator = RestitutionEstimator(0.8, 0.005, 1e-4)
    for t in seq.times[:5]:
        estimator.observe(t, *trajectory.state(t))
    saved = json.loads(json.dumps(estimator.state()))
    before = estimator.estimate()
    t = seq.times[5]
    estimator.observe(t, *trajectory.state(t))
    estimator.observe(t + 1e-4, *trajectory.state(t + 1e-4))  # a rest: no sample from it
    assert estimator.estimate().samples == before.samples + 1
    again = RestitutionEstimator(0.8, 0.005, 1e-4)
    again.restore(saved)
    assert again.estimate() == before


def test_planner_validates_observations_and_keeps_its_state(small_atlas):
    planner = OnlinePlanner(small_atlas, "P11,P12A", seed=1)
    assert planner.command.action == "chaos" and planner.command.time >= 3.0
    planner.observe_impact(0, 0.1)
    saved = json.dumps(planner.state())
    bad = [((2, 0.2), "ball=2 is outside the valid range"), ((0, 0.05), "out of time order"),
           ((1, math.nan), "time=nan is not finite"), ((0, 0.3, 0.5), "off the paddle"),
           (("a", 0.3), "ball='a' is not an integer")]
    for arguments, match in bad:
        with pytest.raises(ObservationError, match=match):
            planner.observe_impact(*arguments)
        assert json.dumps(planner.state()) == saved
    with pytest.raises(ObservationError, match="not in chaos|times must be ascending"):
        planner.decide([0.5], [0], [0.1, 0.1], [0.0, 0.0])
    assert json.dumps(planner.state()) == saved


def test_plan_drives_the_planner_and_succeeds_verified(small_atlas):
    result = plan(small_atlas, "P11,P12A", seed=4, give_up=120.0)
    assert result.success and result.method == "predicted"
    last = result.attempts[-1]
    assert last.success and 0 < last.predicted_success <= 1 and sorted(last.observed) == ["P11", "P12A"]
    for ball in result.balls:
        assert abs(ball.estimated_restitution - ball.restitution) < 5 * ball.restitution_std + 1e-4
    # Re-simulate every ball's true state with its true e: the pattern holds.
    from basin_atlas.atlas.switching import SwitchPoint
    switch = SwitchPoint(result.params, result.settings, last.phase)
    labels, _ = switch.outcome(np.array([b.switch_position for b in result.balls]),
                               np.array([b.switch_velocity for b in result.balls]),
                               restitution=np.array([b.restitution for b in result.balls]))
    assert sorted(int(c) for c in labels) == sorted([1, 2])


def test_saved_state_restores_an_identical_planner(small_atlas):
    """Two planners fed the same observations decide alike, one restored from a JSON save midway."""
    result = plan(small_atlas, "P11,P13", seed=2, give_up=30.0)
    state = json.loads(json.dumps(result.planner_state))
    restored = OnlinePlanner.restore(small_atlas, state)
    assert json.loads(json.dumps(restored.state())) == state
    assert [s[0] for s in restored.segments] == [s[0] for s in result.segments]
    fresh = OnlinePlanner(small_atlas, "P11,P13", seed=2)
    copy = OnlinePlanner.restore(small_atlas, json.loads(json.dumps(fresh.state())))
    times, index = fresh.candidates(fresh.command.time + 2.0)
    x = np.tile(np.linspace(0.2, 0.6, times.size), (2, 1))
    v = np.tile(np.linspace(-2.0, 2.0, times.size), (2, 1))
    assert repr(fresh.decide(times, index, x, v)) == repr(copy.decide(times, index, x, v))
    assert json.dumps(fresh.state()) == json.dumps(copy.state())


def test_ideal_planner_knows_the_truth(small_atlas):
    result = plan(small_atlas, "P11,P12B", seed=3, give_up=60.0, ideal=True)
    assert result.method == "ideal"
    assert all(b.estimated_restitution == b.restitution and b.restitution_std == 0 for b in result.balls)
    assert all(a.success for a in result.attempts)  # the truth never fails it


def _run_benchmark(name, *arguments):
    import subprocess
    import sys
    from pathlib import Path

    result = subprocess.run([sys.executable, "-m", f"benchmarks.{name}", *arguments], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parent.parent, timeout=600)
    assert result.returncode == 0, result.stderr
    return result.stdout


@pytest.mark.slow
def test_decision_time_benchmark_runs(small_atlas):
    output = _run_benchmark("online_planner", "--store", small_atlas.location, "--rounds", "1", "--candidates", "200")
    row = next(line for line in output.splitlines() if line.startswith("| decide |"))
    assert float(row.split("|")[2]) > 0


@pytest.mark.slow
def test_planner_study_benchmark_runs(small_atlas, tmp_path):
    out = tmp_path / "study.json"
    _run_benchmark("planner_study", small_atlas.location, "--seeds", "1", "--processes", "1", "--give-up", "20",
                   "--patterns", "P11,P12A", "--out", str(out))
    study = json.loads(out.read_text())
    assert {row["planner"] for row in study["summary"]} == {"planner", "ideal"}
    assert all(len(row["estimate_errors"]) in (0, 2) for row in study["rows"])


def _numpy_screen(stack, grid, caps, p, x, v):
    """The planner's numpy form of one slice's screen (issue 20): (orbits, n) scores in 0..1."""
    x0, dx, v0, dv = grid
    fx, fv = (x - x0) / dx, (v - v0) / dv
    inside = (fx >= 0) & (fv >= 0) & (fx < stack.shape[2] - 1) & (fv < stack.shape[3] - 1)
    i = np.where(inside, np.floor(np.where(inside, fx, 0)), 0).astype(np.int64)
    j = np.where(inside, np.floor(np.where(inside, fv, 0)), 0).astype(np.int64)
    wx, wv = fx - i, fv - j
    m = stack[p, :, i, j] * ((1 - wx) * (1 - wv))[:, None]
    m += stack[p, :, i + 1, j] * (wx * (1 - wv))[:, None]
    m += stack[p, :, i, j + 1] * ((1 - wx) * wv)[:, None]
    m += stack[p, :, i + 1, j + 1] * (wx * wv)[:, None]
    return np.where(inside[None, :], m.T / caps[:, None], 0.0)


def test_compiled_screen_equals_the_numpy_form_bit_for_bit():
    from basin_atlas.kernels.screen import accumulate_screen, best_assignment_scores

    rng = np.random.default_rng(5)
    caps = np.array([2.0, 1.0, 2.0])
    stacks = [rng.integers(0, 3, size=(4, 3, 20, 30)).astype(np.int8) for _ in range(2)]
    grid = (-0.03, 0.01, -1.0, 0.07)
    n = 200
    x = rng.uniform(-0.1, 0.3, (3, n))
    v = rng.uniform(-1.5, 1.5, (3, n))
    x[0, :3] = [1e300, -1e300, 0.16]  # far off the grid: 0, never an index overflow
    p = rng.integers(0, 4, n)
    scores, least = np.zeros((3, 3, n)), np.full((3, 3, n), np.inf)
    # Balls 0 and 1 weigh the two slices; ball 2 takes the least of both.
    for s, stack in enumerate(stacks):
        accumulate_screen(stack, *grid, caps, p, x, v, np.array([0, 1, 2]),
                          np.array([0.3, 0.6, math.nan]) if s == 0 else np.array([0.7, 0.4, math.nan]), scores, least)
    f = [_numpy_screen(stack, grid, caps, p, x[b], v[b]) for stack in stacks for b in range(3)]
    np.testing.assert_array_equal(scores[0], 0.3 * f[0] + 0.7 * f[3])
    np.testing.assert_array_equal(scores[1], 0.6 * f[1] + 0.4 * f[4])
    np.testing.assert_array_equal(least[2], np.minimum(f[2], f[5]))
    assert np.all(scores[0, :, :2] == 0.0) and np.any(scores > 0.5)
    scores[2] = least[2]
    index = np.array([[0, 1, 2], [2, 0, 1], [1, 1, 0]])
    best = np.empty(n)
    best_assignment_scores(scores, index, best)
    expected = scores[np.arange(3)[None, :], index, :].min(axis=1).max(axis=0)
    np.testing.assert_array_equal(best, expected)


def test_planner_screen_and_one_candidate_decisions_match_the_batch(small_atlas):
    planner = OnlinePlanner(small_atlas, "P11,P12A")
    times, index = planner.candidates(planner.deadline)
    times, index = times[:60], index[:60]
    rng = np.random.default_rng(2)
    x, v = rng.uniform(-0.03, 0.4, (2, 60)), rng.uniform(-3.0, 3.0, (2, 60))
    stack, grid = planner.slices.margins(0)
    scores = planner.screen(times, index, x, v)
    for b in range(2):
        np.testing.assert_array_equal(scores[b], _numpy_screen(stack, grid, planner.slices.caps[:, 0], index, x[b], v[b]))
    # One candidate per call (the checked fast path) decides as the batch does: the same switch, or none.
    one, batch = OnlinePlanner(small_atlas, "P11,P12A"), OnlinePlanner(small_atlas, "P11,P12A")
    with pytest.raises(ObservationError, match="finite"):
        one.decide(times[0], index[0], np.array([math.nan, 0.1]), v[:, 0])
    for k in range(60):
        command = one.decide(times[k], index[k], x[:, k], v[:, k])
        if command.action != "chaos":
            break
        with pytest.raises(ObservationError, match="ascending"):
            one.decide(times[k], index[k], x[:, k], v[:, k])
    assert batch.decide(times, index, x, v) == command  # (a batch counts all its candidates as decided)
    assert one.decisions == (60 if command.action == "chaos" else k + 1)


def test_outcomes_and_truth_run_to_the_long_verification_budget(small_atlas):
    from basin_atlas.atlas.online import VERIFY_MAX_IMPACTS

    planner = OnlinePlanner(small_atlas, "P11")
    # The atlas decides at 100 impacts; the simulated outcomes and the truth re-simulation run to 1000.
    assert VERIFY_MAX_IMPACTS == 1000 and planner.settings.max_impacts == 100
    assert all(sw.settings.max_impacts == VERIFY_MAX_IMPACTS for sw in planner.slices.switches)


def test_p21_screen_counts_the_points_undecided_at_the_atlas_budget(small_atlas):
    from basin_atlas.atlas.online import P21_SCREEN_MEMBERS
    from basin_atlas.kernels.labels import P21, UNRESOLVED

    planner = OnlinePlanner(small_atlas, "P11,P21")
    stack, _ = planner.slices.margins(0)
    p21 = planner.distinct.index("P21")
    for p in range(len(planner.config.phases)):
        labels = planner.slices.slice(p, 0).labels
        union = np.minimum(kernels.basin_margin(labels, P21_SCREEN_MEMBERS, 2), 1)
        np.testing.assert_array_equal(stack[p, p21], union)
        only = np.minimum(kernels.basin_margin(labels, kernels.membership_table([P21]), 2), 1)
        assert np.all(union >= only) and np.all(union[(labels != P21) & (labels != UNRESOLVED)] == 0)
    assert P21_SCREEN_MEMBERS[UNRESOLVED + 1] and P21_SCREEN_MEMBERS[P21 + 1] and P21_SCREEN_MEMBERS.sum() == 2


def _observed(case, hold=None):
    """Feed one ball's real observed impacts (tests/data) to the planner's observed-orbit test."""
    from pathlib import Path

    from basin_atlas.atlas.online import OBSERVED_HOLD_IMPACTS, ObservedOrbitTest

    data = json.loads((Path(__file__).parent / "data" / "observed_impacts_seed63.json").read_text())[case]
    test = ObservedOrbitTest(data["orbit"], data["join"], data["period"], kernels.SimulationSettings(), 9.81,
                             data["tol_t"], data["tol_v"], hold=OBSERVED_HOLD_IMPACTS if hold is None else hold)
    decided_at = None
    for k, (t, x) in enumerate(zip(data["times"], data["positions"], strict=True)):
        test.add(t, x)
        if test.verdict is not None and decided_at is None:
            decided_at = k + 1
    return test, decided_at, len(data["times"])


def test_a_passing_transient_is_not_held_as_the_orbit():
    from basin_atlas.kernels.labels import P11, P13A

    # P11,P12A,P12B,P13 seed 63: ball 3, assigned P13, leaves at P13's take-off for a few impacts, then settles
    # on P11.  One match of the section 4 test (the old rule) held it as P13; the truth says P11.
    old, old_at, n = _observed("transient", hold=1)
    assert old.ok is True and P13A <= old.verdict <= P13A + 2 and old_at < 10
    new, new_at, _ = _observed("transient")
    assert new.ok is False and new.verdict == P11 and new_at == n  # rejected, the planner's early failure
    # The ball that did settle on its P11 (the second switch, a true success) is still accepted.
    settled, settled_at, n = _observed("settled")
    assert settled.ok is True and settled.verdict == P11 and settled_at == n


def test_the_observed_orbit_test_fails_a_rest_or_a_flight_too_high_at_once():
    from basin_atlas.atlas.online import ObservedOrbitTest
    from basin_atlas.kernels.labels import REST, TOO_HIGH

    settings = kernels.SimulationSettings()
    rest = ObservedOrbitTest("P11", 0.0, 0.3, settings, 9.81, 0.01, 0.01)
    rest.add(1.0, 0.0)
    rest.add(1.0 + 0.5 * settings.rest_interval, 0.0)
    assert rest.verdict == REST and rest.ok is False
    high = ObservedOrbitTest("P11", 0.0, 0.3, settings, 9.81, 0.01, 0.01)
    high.add(1.0, 0.0)
    high.add(3.0, 0.0)  # a 2 s flight: apex 4.9 m over the 2 m height limit
    assert high.verdict == TOO_HIGH and high.ok is False


class _SyntheticPool:
    """Stands in for the study's process pool: each job's success is a fixed rate per (pattern, planner)."""

    def __init__(self, rates):
        self.rates, self.jobs = rates, []

    def imap_unordered(self, _function, jobs):
        for pattern, seed, ideal, noise, *_ in jobs:
            self.jobs.append((pattern, seed, ideal))
            planner = "ideal" if ideal else "planner"
            success = (seed % 20) < round(20 * self.rates[(pattern, planner)])
            yield {"pattern": pattern, "seed": seed, "planner": planner, "noise": noise, "success": success,
                   "time_to_pattern": 1.0 + seed if success else None, "retries": 0, "attempts": []}


def test_refined_pattern_study_runs_the_ideal_only_where_the_planner_falls_short(monkeypatch):
    import collections
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent))
    from benchmarks.planner_study import markdown, refined

    rates = {("A", "planner"): 1.0, ("B", "planner"): 0.8, ("B", "ideal"): 1.0, ("C", "planner"): 0.5,
             ("C", "ideal"): 0.6}
    pool = _SyntheticPool(rates)
    rows = refined(pool, ["A", "B", "C"], 20, 40, lambda p, s, ideal: (p, s, ideal, 1e-3))
    runs = collections.Counter((p, ideal) for p, _, ideal in pool.jobs)
    # A passes at 20 seeds: no ideal; C's ideal is below 95 %: not extended; B is extended to 40 seeds.
    assert runs == {("A", False): 20, ("B", False): 40, ("B", True): 40, ("C", False): 20, ("C", True): 20}
    table = markdown(rows, ["A", "B", "C"])
    assert "| A | 100% (20) |" in table and "not run (planner >= 90 %)" in table
    assert "| B | 80% (40) |" in table and table.count("**yes**") == 1
    assert table.endswith("ideal >= 95 % and planner < 90 %: 1 (B)\n")

