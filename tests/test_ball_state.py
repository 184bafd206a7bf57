"""The balls' state from their impact times (atlas.ball_state), its fusion kernel, and the run's truth (atlas.truth)."""

import json
import math

import numpy as np
import pytest

from basin_atlas import atlas, kernels
from basin_atlas.atlas.ball_state import BallStateEstimator, cholesky_covariance, flight_terms, predicted_next_impact
from basin_atlas.atlas.online import OnlinePlanner
from basin_atlas.atlas.planner import initial_balls, plan, replay
from basin_atlas.atlas.restitution import RestitutionEstimate
from basin_atlas.atlas.truth import SegmentTruth
from basin_atlas.kernels import ModelParameters, StabilizingDesign
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.pipeline import build, parse_spec

SPEC = """
[grid]
x = { n = 64 }
v = { n = 64 }
[tiles]
x = 64
v = 64
[switch]
phase = [0.25, 0.75]
"""
PARAMS = ModelParameters()
G = PARAMS.gravity


@pytest.fixture(scope="module")
def small_atlas(tmp_path_factory):
    path = tmp_path_factory.mktemp("ball_state") / "atlas.zarr"
    build(parse_spec(SPEC), path, workers=1, progress=False)
    return atlas.open(path)


def _chaos_run(seed=0, seconds=8.0):
    """Four balls: P11 from t = 0, chaos from the first bottom after 3 s; the segments and their truths."""
    design = StabilizingDesign(PARAMS)
    x0, v0, e = initial_balls(design, 4, seed, restitution_noise=0.005, start_perturbation=1e-6)
    leave = math.ceil(3.0 / design.period - 1e-9) * design.period
    chaos, begin = kernels.chaos_paddle(PARAMS, leave)
    segments = [(0.0, "stabilizing", design.from_bottom(0.0)), (leave, "chaos", chaos)]
    first = SegmentTruth(segments[0][2], 0.0, x0, v0, e, gravity=G, rest_interval=1e-3, release_at_rest=False,
                         max_impacts=30)
    x1, v1 = first.states(np.array([leave]))
    second = SegmentTruth(chaos, leave, x1[:, 0], v1[:, 0], e, gravity=G, rest_interval=1e-3, release_at_rest=True,
                          max_impacts=int(100 * seconds) + 200)
    return segments, (first, second), e, begin


def _flight_state(t0, t1, e, t, trajectory):
    """The impact-time estimate written out directly: the state (x, v) at ``t`` of the flight after t1."""
    x0, x1 = trajectory.position(t0), trajectory.position(t1)
    tau = t1 - t0
    v_minus = (x1 - x0) / tau + G * tau / 2 - G * tau
    v_plus = -e * v_minus + (1 + e) * trajectory.velocity(t1)
    s = t - t1
    return np.array([x1 + v_plus * s - G * s * s / 2, v_plus - G * s])


def test_truth_states_follow_the_impact_sequence_and_ride_at_rest():
    segments, (first, second), e, _ = _chaos_run(seconds=30.0)
    for b, seq in enumerate(second.sequences):
        n = min(seq.times.size - 1, 400)
        after = seq.times[:n] + 1e-9
        x, v = second.states(after)
        rest = second.rests[b][:n]
        # Just after each impact the ball leaves the paddle at the post-impact velocity, or rides it at rest.
        assert np.allclose(x[b][~rest], seq.positions[:n][~rest], atol=1e-8)
        assert np.allclose(v[b][~rest], seq.v_post[:n][~rest], atol=1e-7)
        paddle = np.array([segments[1][2].state(t)[:2] for t in after[rest]]).reshape(-1, 2)
        assert np.allclose(x[b][rest], paddle[:, 0], atol=1e-12) and np.allclose(v[b][rest], paddle[:, 1], atol=1e-12)
        # Just before the next impact the ball arrives at its pre-impact velocity.
        x, v = second.states(seq.times[1:n + 1] - 1e-9)
        assert np.allclose(v[b], seq.v_pre[1:n + 1], atol=1e-7)
    assert any(r.any() for r in second.rests)  # the chaos run rested somewhere (the ride is tested)
    with pytest.raises(BasinAtlasError, match="past its 30 simulated impacts"):
        first.states(np.array([100.0]))


def test_flight_terms_and_fused_kernel_match_a_direct_computation():
    segments, (_, second), e, begin = _chaos_run()
    trajectory = segments[1][2]
    seq = second.sequences[0]
    j = int(np.flatnonzero((seq.times > begin) & (np.diff(seq.times, prepend=0) > 0.05))[3])
    t0, t1 = seq.times[j - 1], seq.times[j]
    first, second_impact = ((t, *trajectory.state(t)) for t in (t0, t1))
    v_minus, d0, d1 = flight_terms(first, second_impact, G)
    assert v_minus == pytest.approx(seq.v_pre[j], abs=1e-9)
    estimator = BallStateEstimator(1, 1e-4, gravity=G)
    estimator.observe(0, *first)
    estimator.observe(0, *second_impact)
    t = np.array([t1 + 0.3 * (seq.times[j + 1] - t1)])
    est = [RestitutionEstimate(float(e[0]), 2e-4, 5)]
    mean, chol, used = estimator.fused(segments, est, t, np.zeros((1, 1)), np.zeros((1, 1)), math.inf)
    assert used[0, 0]
    assert estimator.rows(segments, est)[0, 8] == pytest.approx(seq.times[j + 1], abs=1e-9)  # the next impact
    assert np.allclose(mean[0, 0, :2], _flight_state(t0, t1, e[0], t[0], trajectory), atol=1e-12)
    # The covariance is the linearisation: J diag(sigma_t^2, sigma_t^2, sigma_e^2) J^T by central differences.
    h = 1e-6
    jac = np.empty((2, 3))
    jac[:, 0] = (_flight_state(t0 + h, t1, e[0], t[0], trajectory) - _flight_state(t0 - h, t1, e[0], t[0], trajectory)) / (2 * h)
    jac[:, 1] = (_flight_state(t0, t1 + h, e[0], t[0], trajectory) - _flight_state(t0, t1 - h, e[0], t[0], trajectory)) / (2 * h)
    jac[:, 2] = (_flight_state(t0, t1, e[0] + h, t[0], trajectory) - _flight_state(t0, t1, e[0] - h, t[0], trajectory)) / (2 * h)
    expected = jac @ np.diag([1e-8, 1e-8, 4e-8]) @ jac.T
    cov = cholesky_covariance(chol)[0, 0]
    assert np.allclose(cov[:2, :2], expected, rtol=1e-4, atol=1e-14)
    # Fused with a measurement: the Kalman update of (x, v, e), written with numpy matrices.
    z = mean[0, 0, :2] + np.array([2e-3, -1e-3])
    fused, fchol, _ = estimator.fused(segments, est, t, np.array([[z[0]]]), np.array([[z[1]]]), 1e-6)
    prior = cholesky_covariance(chol)[0, 0]
    gain = prior[:, :2] @ np.linalg.inv(prior[:2, :2] + 1e-6 * np.eye(2))
    assert np.allclose(fused[0, 0], mean[0, 0] + gain @ (z - mean[0, 0, :2]), rtol=1e-9, atol=1e-12)
    assert np.allclose(cholesky_covariance(fchol)[0, 0], prior - gain @ prior[:2, :], rtol=1e-7, atol=1e-18)


def test_impact_estimate_is_refused_after_a_rest_near_impacts_and_past_the_next_one():
    segments, (_, second), e, begin = _chaos_run()
    trajectory = segments[1][2]
    seq = second.sequences[0]
    j = int(np.flatnonzero((seq.times > begin) & (np.diff(seq.times, prepend=0) > 0.05))[3])
    impacts = [(t, *trajectory.state(t)) for t in seq.times[j - 1:j + 1]]
    est = [RestitutionEstimate(float(e[0]), 1e-4, 5)]
    t_next = seq.times[j + 1]
    times = np.array([seq.times[j] + 1e-4, seq.times[j] + 1e-2, t_next - 5e-4, t_next + 0.01])
    zeros = np.zeros((1, times.size))
    estimator = BallStateEstimator(1, 1e-4, gravity=G)
    for impact in impacts:
        estimator.observe(0, *impact)
    mean, chol, used = estimator.fused(segments, est, times, zeros, zeros, 1e-6)
    assert used[0].tolist() == [False, True, False, False]
    assert np.all(mean[0, ~used[0], :2] == 0.0)  # the measurement alone where refused
    assert np.allclose(chol[0, ~used[0]][:, [0, 2]], 1e-3)
    # A rest (two impacts 1e-4 s apart): the next flight starts from a release, so it is refused too.
    rested = BallStateEstimator(1, 1e-4, gravity=G)
    rested.observe(0, *impacts[0])
    rested.observe(0, impacts[0][0] + 1e-4, *trajectory.state(impacts[0][0] + 1e-4))
    rested.observe(0, *impacts[1])
    assert not rested.fused(segments, est, times, zeros, zeros, 1e-6)[2].any()
    rested.observe(0, t_next, *trajectory.state(t_next))  # the flight after it is free again
    assert rested.rows(segments, est)[0, 0] == 1.0
    assert predicted_next_impact(segments, impacts[1][0], impacts[1][1], seq.v_post[j], G) == pytest.approx(
        t_next, abs=1e-9)
    # Saved and restored, the estimator answers the same.
    again = BallStateEstimator(1, 1e-4, gravity=G)
    again.restore(json.loads(json.dumps(estimator.state())))
    assert np.array_equal(again.fused(segments, est, times, zeros, zeros, 1e-6)[0], mean)
    with pytest.raises(BasinAtlasError, match="not a BallStateEstimator state"):
        again.restore({"impacts": [[]] * 3, "after_rest": [False]})


def test_fused_state_is_calibrated_and_beats_a_coarse_measurement(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "estimator.json"
    done = subprocess.run([sys.executable, "-m", "benchmarks.state_estimator", "--seeds", "1", "--chaos", "20",
                           "--noise", "0.01", "--out", str(out)], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = json.loads(out.read_text())["0.01"]
    assert rows["impact_estimate_applied"] > 0.95
    fused, measured = rows["fused"], rows["meas"]
    assert fused["x_median_m"] < measured["x_median_m"] / 5 and fused["v_median_m_per_s"] < measured["v_median_m_per_s"] / 2
    assert 0.9 < fused["x_inside_2sd"] < 0.99 and 0.9 < fused["v_inside_2sd"] < 0.99
    assert 0.9 < rows["imp"]["inside_95_ellipse"] < 0.99


def _fed_planner(atlas_, until):
    """A planner of P11,P12A fed the observed impacts of its own chaos run up to ``until`` [s]."""
    planner = OnlinePlanner(atlas_, "P11,P12A", seed=3, measurement_noise=1e-2)
    x0, v0, e = initial_balls(planner.design, 2, 3, restitution_noise=0.005, start_perturbation=1e-6)
    (_, _, first), (leave, _, chaos) = planner.segments
    stabilizing = SegmentTruth(first, 0.0, x0, v0, e, gravity=G, rest_interval=1e-3, release_at_rest=False,
                               max_impacts=40)
    x1, v1 = stabilizing.states(np.array([leave]))
    chaotic = SegmentTruth(chaos, leave, x1[:, 0], v1[:, 0], e, gravity=G, rest_interval=1e-3, release_at_rest=True,
                           max_impacts=2000)
    impacts = sorted([(t, b) for b, s in enumerate(stabilizing.sequences) for t in s.times if t < leave]
                     + [(t, b) for b, s in enumerate(chaotic.sequences) for t in s.times if t < until])
    for t, b in impacts:
        planner.observe_impact(b, t)
    return planner, chaotic


def test_planner_fuses_keeps_the_estimator_in_its_saved_state_and_can_skip_fusion(small_atlas):
    planner, truth = _fed_planner(small_atlas, 9.0)
    t = np.array([9.0 + 1e-3])
    x, v = truth.states(t)
    rng = np.random.default_rng(0)
    seen_x, seen_v = x + 1e-2 * rng.standard_normal(x.shape), v + 1e-2 * rng.standard_normal(v.shape)
    mean, cov, used = planner.state_estimates(t, seen_x, seen_v)
    assert used.all() and np.all(np.abs(mean[:, 0, 0] - x[:, 0]) < 4 * np.sqrt(cov[:, 0, 0, 0]))
    assert np.all(np.sqrt(cov[:, 0, 0, 0]) < 3e-3)  # far below the 1 cm measurement
    saved = json.loads(json.dumps(planner.state()))
    restored = OnlinePlanner.restore(small_atlas, saved)
    assert restored.ball_states.state() == saved["ball_states"]
    again = restored.state_estimates(t, seen_x, seen_v)
    assert all(np.array_equal(a, b) for a, b in zip((mean, cov, used), again, strict=True))
    del saved["ball_states"]
    with pytest.raises(BasinAtlasError, match="not a saved OnlinePlanner state"):
        OnlinePlanner.restore(small_atlas, saved)
    measured_only = OnlinePlanner(small_atlas, "P11,P12A", measurement_noise=1e-2, fuse_impacts=False)
    measured_only.ball_states.restore(planner.ball_states.state())
    mean, cov, used = measured_only.state_estimates(t, seen_x, seen_v)
    assert not used.any() and np.array_equal(mean[:, 0, 0], seen_x[:, 0])
    result = plan(small_atlas, "P11,P12A", seed=3, give_up=30.0, measurement_noise=1e-2, fuse_impacts=False)
    assert result.planner_state["config"]["fuse_impacts"] is False
    with pytest.raises(BasinAtlasError, match="fuse_impacts=1 must be True or False"):
        plan(small_atlas, "P11,P12A", fuse_impacts=1)


def test_replay_is_the_planned_run(small_atlas):
    result = plan(small_atlas, "P11,P13", seed=1, give_up=60.0)
    assert result.attempts
    last = result.attempts[-1]
    heights, _ = replay(result, np.array([last.switch_time]))
    assert np.allclose(heights[:, 0], [b.switch_position for b in result.balls], atol=1e-12)


def test_the_fused_state_uses_every_measurement_of_the_flight():
    """Each instant's fused state is the Kalman update with the least-squares flight of all the flight's
    measurements up to it (numpy, in the instant's own frame); decisions keep them across calls."""
    segments, (_, second), e, begin = _chaos_run()
    trajectory = segments[1][2]
    seq = second.sequences[0]
    j = int(np.flatnonzero((seq.times > begin) & (np.diff(seq.times, prepend=0) > 0.05))[3])
    t0, t1, t_next = seq.times[j - 1], seq.times[j], seq.times[j + 1]
    est = [RestitutionEstimate(float(e[0]), 2e-4, 5)]
    times = np.linspace(t1 + 0.1 * (t_next - t1), t1 + 0.8 * (t_next - t1), 9)
    truth = np.array([_flight_state(t0, t1, e[0], t, trajectory) for t in times])
    var = 1e-6
    rng = np.random.default_rng(3)
    z = truth + 1e-3 * rng.standard_normal(truth.shape)

    def fresh():
        estimator = BallStateEstimator(1, 1e-4, gravity=G)
        for t in (t0, t1):
            estimator.observe(0, t, *trajectory.state(t))
        return estimator

    prior, pchol, _ = fresh().fused(segments, est, times, z[None, :, 0], z[None, :, 1], math.inf)
    mean, chol, used = fresh().fused(segments, est, times, z[None, :, 0], z[None, :, 1], var)
    assert used.all()
    for k, t in enumerate(times):
        ds = times[: k + 1] - t  # measurement j of the state (x, v) at t: x + v ds - g ds^2 / 2, v - g ds
        h = np.zeros((2 * (k + 1), 2))
        h[0::2, 0], h[0::2, 1], h[1::2, 1] = 1.0, ds, 1.0
        y = np.empty(2 * (k + 1))
        y[0::2], y[1::2] = z[: k + 1, 0] + 0.5 * G * ds**2, z[: k + 1, 1] + G * ds
        normal = h.T @ h
        measured = np.linalg.solve(normal, h.T @ y)
        r = var * np.linalg.inv(normal)
        p = cholesky_covariance(pchol)[0, k]
        gain = p[:, :2] @ np.linalg.inv(p[:2, :2] + r)
        assert np.allclose(mean[0, k], prior[0, k] + gain @ (measured - prior[0, k, :2]), rtol=1e-8, atol=1e-10)
        assert np.allclose(cholesky_covariance(chol)[0, k], p - gain @ p[:2, :], rtol=1e-6, atol=1e-16)
    # The error falls as the measurements accumulate: the last instant's v sd is a fraction of one measurement's.
    sd_v = np.sqrt(cholesky_covariance(chol)[0, :, 1, 1])
    assert sd_v[-1] < 0.5 * sd_v[0]
    # Decisions keep their instants' measurements: two calls equal one; a look (accumulate=False) keeps none.
    split = fresh()
    split.fused(segments, est, times[:4], z[None, :4, 0], z[None, :4, 1], var, accumulate=False)
    split.fused(segments, est, times[:4], z[None, :4, 0], z[None, :4, 1], var, accumulate=True)
    later, _, _ = split.fused(segments, est, times[4:], z[None, 4:, 0], z[None, 4:, 1], var)
    assert np.allclose(later[0], mean[0, 4:], rtol=1e-10, atol=1e-12)
    # Saved and restored with its sums, it answers the same; a new impact starts the sums afresh.
    again = BallStateEstimator(1, 1e-4, gravity=G)
    again.restore(json.loads(json.dumps(split.state())))
    assert np.allclose(again.fused(segments, est, times[4:], z[None, 4:, 0], z[None, 4:, 1], var)[0], later)
    split.observe(0, t_next, *trajectory.state(t_next))
    assert not np.any(split.state()["flight_sums"][0])
    # average=False: the instant's measurement alone (the update of one measurement).
    alone, _, _ = fresh().fused(segments, est, times, z[None, :, 0], z[None, :, 1], var, average=False)
    p = cholesky_covariance(pchol)[0, -1]
    gain = p[:, :2] @ np.linalg.inv(p[:2, :2] + var * np.eye(2))
    assert np.allclose(alone[0, -1], prior[0, -1] + gain @ (z[-1] - prior[0, -1, :2]), rtol=1e-8, atol=1e-10)
