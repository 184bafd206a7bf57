"""The N-ball sampling kernel against the single-ball impact sequence, and its exact continuation."""

import numpy as np
import pytest

from basin_atlas import kernels

G = 9.81


def test_samples_match_impact_sequence_under_chaos():
    chaos = kernels.chaos_trajectory()
    seq = kernels.impact_sequence(chaos, 0.4, 0.3, t0=0.0, max_impacts=400, release_at_rest=True)
    times = np.sort(np.random.default_rng(0).uniform(0.01, seq.times[-1] - 1e-6, 300))
    balls = kernels.BallStates(0.0, [0.4], [0.3], 0.8)
    x, v, resting = balls.sample(chaos, times)
    for t, xs, vs in zip(times, x[0], v[0]):
        n = np.searchsorted(seq.times, t) - 1
        t0, x0, v0 = (0.0, 0.4, 0.3) if n < 0 else (seq.times[n], seq.positions[n], seq.v_post[n])
        assert xs == pytest.approx(x0 + v0 * (t - t0) - 0.5 * G * (t - t0) ** 2, abs=1e-9)
        assert vs == pytest.approx(v0 - G * (t - t0), abs=1e-9)
    assert balls.impacts[0] == np.searchsorted(seq.times, times[-1])
    assert not resting.any()
    assert np.all(x >= chaos.position(times) - 1e-12)  # never below the paddle


def test_sampling_in_batches_continues_exactly():
    chaos = kernels.chaos_trajectory()
    times = np.linspace(0.05, 200.0, 4001)
    whole = kernels.BallStates(0.0, [0.3, 0.9], [0.0, -1.0], [0.8, 0.78])
    x_all, v_all, _ = whole.sample(chaos, times)
    parts = kernels.BallStates(0.0, [0.3, 0.9], [0.0, -1.0], [0.8, 0.78])
    pieces = [parts.sample(chaos, chunk) for chunk in np.array_split(times, 7)]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in pieces], axis=1), x_all)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in pieces], axis=1), v_all)


def test_rest_then_release_under_chaos():
    """A ball that comes to rest rides the paddle and is released where the paddle accelerates below -g."""
    chaos = kernels.chaos_trajectory(0.01, 0.5 * G)  # too weak to throw the ball: it rests for good
    balls = kernels.BallStates(0.0, [0.05], [0.0], 0.5)
    times = np.linspace(1.0, 3.0, 50)
    x, v, resting = balls.sample(chaos, times)
    assert resting.all()
    np.testing.assert_allclose(x[0], chaos.position(times), atol=1e-12)
    np.testing.assert_allclose(v[0], chaos.velocity(times), atol=1e-12)
    strong = kernels.chaos_trajectory(0.03, 2 * G)  # -2g pieces release it again
    seq = kernels.impact_sequence(strong, 0.001, 0.0, t0=0.0, restitution=0.3, max_impacts=500, release_at_rest=True)
    assert seq.times.size == 500 and seq.end == kernels.balls.END_BUDGET


def test_ball_states_bad_input():
    with pytest.raises(ValueError, match="restitution"):
        kernels.BallStates(0.0, [0.1], [0.0], 1.2)
    with pytest.raises(ValueError, match="x contains non-finite"):
        kernels.BallStates(0.0, [np.nan], [0.0], 0.8)
    balls = kernels.BallStates(0.0, [0.1], [0.0], 0.8)
    with pytest.raises(ValueError, match="ascending"):
        balls.sample(kernels.chaos_trajectory(), [0.5, 0.2])
