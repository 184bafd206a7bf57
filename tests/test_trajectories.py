"""Trajectories against the reference values of MODEL.md sections 2.1-2.3 (to 1e-9), and their validation."""

import math

import numpy as np
import pytest

from basin_atlas import kernels
from basin_atlas.kernels import ModelParameters, Trajectory

TOL = 1e-9


@pytest.fixture(scope="module")
def design():
    return kernels.stabilizing_design()


def test_stabilizing_reference_values(design):
    traj = design.trajectory
    assert design.period == pytest.approx(0.2855686245854129, abs=TOL)
    assert design.nominal_impact_velocity == pytest.approx(0.15563490039905, abs=TOL)
    np.testing.assert_allclose(traj.durations, [0.11105446511654943, 0.062705927164838, 0.11180823230402548], atol=TOL, rtol=0)
    np.testing.assert_allclose(traj.accelerations, [-4.905, -11.093616681591273, 11.093616681591273], atol=TOL, rtol=0)
    assert traj.start_time == pytest.approx(-design.impact_piece_start * -1, abs=TOL)
    x, v, _ = traj.state(traj.start_time)
    assert x == pytest.approx(-0.027777777777777762, abs=TOL)
    assert v == pytest.approx(0.544722151396675, abs=TOL)
    x_top, v_top, _ = traj.state(design.top_time)
    assert x_top == pytest.approx(0.0024691358024691353, abs=TOL)
    assert v_top == pytest.approx(0.0, abs=TOL)
    assert design.bottom_time == pytest.approx(0.15714170150583298, abs=TOL)
    assert design.bottom_position == pytest.approx(-0.04115133442475487, abs=TOL)
    assert traj.state(design.bottom_time)[1] == pytest.approx(0.0, abs=TOL)
    # Phase 0 is the nominal P11 impact at x = 0 with paddle velocity v1 and acceleration a_p.
    x0, v0, a0 = traj.state(0.0)
    assert (x0, v0, a0) == (pytest.approx(0.0, abs=TOL), pytest.approx(design.nominal_impact_velocity, abs=TOL), -4.905)


def test_stabilizing_is_continuous_and_periodic(design):
    traj = design.trajectory
    for t in traj.table[1:, 0]:
        before = traj.state(t - 1e-12)
        after = traj.state(t + 1e-12)
        assert before[0] == pytest.approx(after[0], abs=1e-10)
        assert before[1] == pytest.approx(after[1], abs=1e-10)
    t = np.linspace(-0.1, 0.2, 17)
    np.testing.assert_allclose(traj.position(t + 3 * design.period), traj.position(t), atol=1e-12)
    np.testing.assert_allclose(traj.velocity(t + design.period), traj.velocity(t), atol=1e-12)


def test_chaos_reference_values():
    chaos = kernels.chaos_trajectory()
    assert chaos.start_velocity == pytest.approx(1.0849884792015074, abs=TOL)
    assert chaos.period == pytest.approx(0.2212005054437324, abs=TOL)
    top = chaos.state(0.25 * chaos.period)
    bottom = chaos.state(0.75 * chaos.period)
    assert top[:2] == (pytest.approx(0.03, abs=TOL), pytest.approx(0.0, abs=TOL))
    assert bottom[:2] == (pytest.approx(-0.03, abs=TOL), pytest.approx(0.0, abs=TOL))
    assert chaos.max_position == pytest.approx(0.03, abs=TOL)


def test_transfer_reference_values(design):
    paddle = kernels.switched_paddle(phase=0.75)
    np.testing.assert_allclose(paddle.transfer.durations, [0.02384042090542345] * 2, atol=TOL, rtol=0)
    np.testing.assert_array_equal(paddle.transfer.accelerations, [-19.62, 19.62])
    assert paddle.join_time == pytest.approx(2 * 0.02384042090542345, abs=TOL)
    # After the join the paddle is the stabilizing trajectory started at its bottom.
    x, v, _ = paddle.trajectory.state(paddle.join_time)
    assert (x, v) == (pytest.approx(design.bottom_position, abs=TOL), pytest.approx(0.0, abs=TOL))
    for t in np.linspace(0.0, 0.6, 13):
        expect = design.trajectory.state(design.bottom_time + t)
        got = paddle.trajectory.state(paddle.join_time + t)
        assert got[0] == pytest.approx(expect[0], abs=1e-12) and got[1] == pytest.approx(expect[1], abs=1e-12)


@pytest.mark.parametrize("phase", [0.0, 0.1, 0.25, 0.5, 0.6, 0.75, 0.9, 0.999])
def test_transfer_is_time_optimal_and_bounded(phase):
    """Every transfer reaches (x_bot, 0) with |a| <= a_t in bang-bang form."""
    paddle = kernels.switched_paddle(phase=phase)
    traj = paddle.trajectory
    assert np.all(np.abs(paddle.transfer.accelerations) <= 19.62 + 1e-12)
    assert paddle.transfer.end_position == pytest.approx(paddle.design.bottom_position, abs=1e-12)
    assert paddle.transfer.end_velocity == pytest.approx(0.0, abs=1e-12)
    # The minimum time of a double integrator: check against the closed form of MODEL 2.3.
    chaos = kernels.chaos_trajectory()
    x_c, v_c, _ = chaos.state(phase * chaos.period)
    e0 = x_c - paddle.design.bottom_position
    a_t = 19.62
    if e0 + v_c * abs(v_c) / (2 * a_t) > 0:
        r = math.sqrt(v_c**2 / 2 + a_t * e0)
        expect = (v_c + r) / a_t + r / a_t
    else:
        r = math.sqrt(v_c**2 / 2 - a_t * e0)
        expect = (-v_c + r) / a_t + r / a_t
    assert paddle.join_time == pytest.approx(expect, abs=1e-12)
    assert traj.n_prefix == paddle.transfer.n_pieces


def test_transfer_back_to_chaos():
    params = ModelParameters()
    traj, chaos_start = kernels.chaos_paddle(params, 3.0)
    x, v, _ = traj.state(chaos_start)
    assert (x, v) == (pytest.approx(-0.03, abs=TOL), pytest.approx(0.0, abs=TOL))
    chaos = kernels.chaos_trajectory()
    for t in np.linspace(0, 0.5, 11):
        got = traj.state(chaos_start + t)
        expect = chaos.state(0.75 * chaos.period + t)
        assert got[0] == pytest.approx(expect[0], abs=1e-12)
        assert got[1] == pytest.approx(expect[1], abs=1e-12)


def test_one_shot_then_periodic_rules():
    one = Trajectory([0.1, 0.2], [1.0, -1.0], 0.0, 0.0, periodic=False)
    assert one.end_time == pytest.approx(0.3)
    with pytest.raises(ValueError, match="after the one-shot trajectory ends"):
        one.state(0.5)
    with pytest.raises(ValueError, match="before the trajectory starts"):
        one.state(-1.0)
    with pytest.raises(ValueError, match="does not continue"):
        one.then(kernels.chaos_trajectory())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(durations=[0.1, -0.2], accelerations=[1.0, -1.0]), r"piece 1 has duration=-0.2"),
        (dict(durations=[0.1, 0.0], accelerations=[1.0, -1.0]), r"piece 1 has duration=0.0"),
        (dict(durations=[0.1, 0.1], accelerations=[1.0, float("nan")]), r"piece 1 has acceleration=nan"),
        (dict(durations=[0.1, 0.1], accelerations=[1.0, 2.0]), r"does not close"),
        (dict(durations=[0.5, 0.5], accelerations=[-30.0, 30.0], start_velocity=15.0, acceleration_limit=19.62), r"piece 0 has acceleration=-30.0"),
        (dict(durations=[float("inf")], accelerations=[0.0]), r"piece 0 has duration=inf"),
    ],
)
def test_bad_trajectories_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Trajectory(**kwargs)


def test_closing_trajectory_accepted():
    traj = Trajectory([0.5, 0.5], [-2.0, 2.0], 0.0, 0.5)
    assert traj.period == 1.0
    assert traj.state(1.0)[0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("restitution", 1.0, r"restitution=1.0 is outside the valid range \(0.0, 1.0\)"),
        ("restitution", 0.0, r"restitution=0.0 is outside"),
        ("restitution", float("nan"), r"restitution=nan is not finite"),
        ("apex_height", 0.0, r"apex_height=0.0 is outside the valid range \(0.0, inf\)"),
        ("apex_height", -0.1, r"apex_height=-0.1"),
        ("impact_acceleration", 0.0, r"impact_acceleration=0.0 .*needs a negative paddle acceleration"),
        ("impact_acceleration", 2.0, r"impact_acceleration=2.0"),
        ("transition_acceleration", 0.0, r"transition_acceleration=0.0"),
        ("transition_acceleration", -1.0, r"transition_acceleration=-1.0"),
        ("stroke", float("inf"), r"stroke=inf is not finite"),
        ("gravity", "abc", r"gravity='abc' is not a real number"),
    ],
)
def test_bad_parameters_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        ModelParameters(**{field: value})


@pytest.mark.parametrize("phase", [-0.1, 1.0, 1.5, float("nan"), float("inf")])
def test_bad_phase_is_refused(phase):
    with pytest.raises(ValueError, match="phase="):
        kernels.switched_paddle(phase=phase)
    with pytest.raises(ValueError, match="phase="):
        kernels.simulate_tile([0.1], [0.0], phase=phase)


def test_parameter_bundles_pickle():
    """Dask and multiprocessing ship parameters to workers by pickling."""
    import pickle

    params = ModelParameters(restitution=0.7, stroke=0.02)
    settings = kernels.SimulationSettings(max_impacts=50)
    assert pickle.loads(pickle.dumps(params)) == params
    assert pickle.loads(pickle.dumps(settings)) == settings
