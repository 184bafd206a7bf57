"""The exact impact solver against the slow reference solver (hypothesis, >= 1000 cases) and grazing cases."""


import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from basin_atlas import kernels
from basin_atlas.kernels import ModelParameters

from reference_solver import next_impact as reference_next_impact

G = 9.81
TIME_TOL = 1e-10


def kernel_impacts(traj, t0, x0, v0, e, n):
    return kernels.impact_sequence(traj, x0, v0, t0=t0, restitution=e, max_impacts=n, rest_interval=0.0)


@st.composite
def trajectories(draw):
    family = draw(st.sampled_from(["stabilizing", "chaos", "switched", "one-shot"]))
    if family == "stabilizing":
        params = ModelParameters(
            apex_height=draw(st.floats(0.05, 0.2)),
            restitution=draw(st.floats(0.5, 0.95)),
            impact_acceleration=draw(st.floats(-9.0, -1.0)),
            start_velocity_factor=draw(st.floats(2.0, 4.0)),
        )
        try:
            return kernels.stabilizing_design(params).trajectory
        except ValueError:  # no closing design for these values (tested in test_trajectories)
            return kernels.stabilizing_design().trajectory
    if family == "chaos":
        return kernels.chaos_trajectory(draw(st.floats(0.005, 0.05)), draw(st.floats(G, 2 * G)))
    if family == "switched":
        params = ModelParameters(stroke=draw(st.floats(0.01, 0.04)))
        return kernels.switched_paddle(params, draw(st.floats(0.0, 0.999))).trajectory
    n = draw(st.integers(1, 6))
    durations = draw(st.lists(st.floats(0.01, 0.4), min_size=n, max_size=n))
    accelerations = draw(st.lists(st.floats(-30.0, 30.0), min_size=n, max_size=n))
    return kernels.Trajectory(durations, accelerations, 0.0, draw(st.floats(-1.0, 1.0)), periodic=False)


@st.composite
def cases(draw):
    """(trajectory, t0, x0, v0, contact, restitution) for a ball in flight, including boundary-grazing ones."""
    traj = draw(trajectories())
    span = traj.period * 3 if traj.periodic else (traj.end_time - traj.start_time) * 0.9
    e = draw(st.floats(0.3, 0.95))
    kind = draw(st.sampled_from(["free", "contact", "boundary"]))
    if kind == "boundary":
        # A ball that meets the paddle exactly at a piece boundary, with closing speed w >= 1e-5 m/s.
        boundaries = traj.table[1:, 0] if traj.n_pieces > 1 else traj.table[:, 0] + traj.durations
        t_hit = float(draw(st.sampled_from(list(boundaries)))) + (traj.period if traj.periodic else 0.0) * draw(st.integers(0, 1))
        if not traj.periodic and t_hit >= traj.end_time:
            t_hit = float(traj.table[-1, 0])
        x_hit, v_hit, _ = traj.state(t_hit)
        w = draw(st.floats(1e-5, 2.0))
        flight = draw(st.floats(0.01, 0.5))
        t0 = t_hit - flight
        if t0 < traj.start_time:
            t0 = traj.start_time
            flight = t_hit - t0
        v0 = (v_hit - w) + G * flight
        x0 = x_hit - v0 * flight + 0.5 * G * flight * flight
        if flight <= 0 or x0 <= traj.state(t0)[0]:
            kind = "free"  # fell below the paddle; fall back to a free state
        else:
            return traj, t0, x0, v0, False, e
    t0 = traj.start_time + draw(st.floats(0.0, 1.0)) * span
    xp, vp, _ = traj.state(t0)
    if kind == "contact":
        return traj, t0, xp, vp + draw(st.floats(1e-3, 4.0)), True, e
    return traj, t0, xp + draw(st.floats(1e-6, 1.5)), draw(st.floats(-4.0, 4.0)), False, e


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_kernel_matches_reference_solver(case):
    """First impact, then two more from the kernel's own post-impact states, each against the reference."""
    check_against_reference(case)


def test_slow_departure_high_up_matches_the_closed_form():
    """Found by the 5000-case run: a ball leaving a paddle at 2.5 m with 2.5e-4 m/s relative speed.

    The sampled reference once took round-off 1e-12 s after the departure for an impact; the kernel's
    factored root is exact: the return comes 2 w / g later on a constant-velocity piece.
    """
    traj = kernels.Trajectory([0.625, 0.25, 0.25, 0.125], [6.0, 0.0, 0.0, 0.0], 0.0, 0.0, periodic=False)
    t0 = 0.984375
    x0, paddle_velocity, _ = traj.state(t0)
    seq = kernel_impacts(traj, t0, x0, paddle_velocity + 0.001, 0.5, 3)
    for j in range(1, 3):
        departure = seq.v_post[j - 1] - traj.state(seq.times[j - 1])[1]
        exact = seq.times[j - 1] + 2 * departure / G
        assert abs(seq.times[j] - exact) < 1e-15
        reference = reference_next_impact(traj, seq.times[j - 1], seq.positions[j - 1], seq.v_post[j - 1], contact=True)
        assert abs(reference - exact) < TIME_TOL


@pytest.mark.slow
@settings(max_examples=5000, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_kernel_matches_reference_solver_thoroughly(case):
    """The same property over 5000 cases (``pytest -m slow``), the same ones every run (derandomized) so CI is reproducible."""
    check_against_reference(case)


def check_against_reference(case):
    traj, t0, x0, v0, contact, e = case
    seq = kernel_impacts(traj, t0, x0, v0, e, 3)
    expected = reference_next_impact(traj, t0, x0, v0, contact=contact)
    if expected is None:
        assert seq.times.size == 0, f"kernel found an impact at {seq.times[:1]} the reference did not"
        return
    assert seq.times.size >= 1, f"kernel lost the impact at {expected!r}"
    assert abs(seq.times[0] - expected) < TIME_TOL, (seq.times[0], expected)
    for j in range(1, seq.times.size):
        departure = seq.v_post[j - 1] - traj.state(seq.times[j - 1])[1]
        if departure < 1e-4:
            # The sampling reference cannot resolve a return within ~1e-12 s of the departure; those
            # (chatter) cases are checked against the factored root in test_departing_ball_uses_factored_root.
            break
        expected = reference_next_impact(traj, seq.times[j - 1], seq.positions[j - 1], seq.v_post[j - 1], contact=True)
        assert expected is not None
        assert abs(seq.times[j] - expected) < TIME_TOL, (j, seq.times[j], expected, seq, traj.table.tolist())


def test_tangent_contact_at_piece_boundary_is_not_lost():
    """A ball with zero relative velocity exactly at the end of the fall piece (a = -a_m < -g) is caught there."""
    design = kernels.stabilizing_design()
    traj = design.trajectory
    t_hit = float(traj.table[2, 0])  # fall piece -> rise piece
    x_hit, v_hit, _ = traj.state(t_hit)
    for flight in (0.001, 0.01, 0.03, 0.06):
        v0 = v_hit + G * flight
        x0 = x_hit - v0 * flight + 0.5 * G * flight * flight
        seq = kernel_impacts(traj, t_hit - flight, x0, v0, 0.8, 1)
        assert seq.times.size == 1
        # The gap closes quadratically at a tangency, so the time is only defined to ~sqrt(eps).
        assert abs(seq.times[0] - t_hit) < 1e-7


def test_departing_ball_uses_factored_root():
    """Right after an impact on a constant-acceleration piece the return time is exactly 2 dv / (g + a)."""
    traj = kernels.Trajectory([10.0], [-2.0], 0.0, 0.0, periodic=False)
    for dv in (1e-9, 1e-6, 1e-3, 1.0, 5.0):
        seq = kernel_impacts(traj, 0.0, 0.0, dv, 0.5, 1)
        assert seq.times[0] == pytest.approx(2 * dv / (G - 2.0), rel=1e-14)


def test_no_contact_when_paddle_falls_faster_than_gravity():
    traj = kernels.Trajectory([0.2], [-15.0], 0.0, 0.0, periodic=False)
    seq = kernel_impacts(traj, 0.0, 0.0, 0.0, 0.8, 1)
    assert seq.times.size == 0 and seq.end == kernels.balls.END_TRAJECTORY


def test_bounce_is_newtons_law_and_every_recorded_impact_obeys_it():
    """v+ = -e v- + (1 + e) u (MODEL.md 1), bit for bit in this operation order; relative velocity flips by -e."""
    from basin_atlas.kernels.simulate import bounce

    for e, before, paddle in ((0.8, -2.0, 0.5), (0.3, -0.123456789, -0.987654321), (0.95, 1e-9, 3.0)):
        assert bounce(e, before, paddle) == -e * before + (1.0 + e) * paddle
        assert bounce(e, before, paddle) - paddle == pytest.approx(-e * (before - paddle), rel=1e-12, abs=1e-15)
    traj = kernels.stabilizing_design().trajectory
    seq = kernel_impacts(traj, 0.0, 0.3, 0.0, 0.7, 30)
    paddle_velocity = traj.velocity(seq.times)
    assert seq.times.size == 30
    np.testing.assert_allclose(seq.v_post, [bounce(0.7, b, u) for b, u in zip(seq.v_pre, paddle_velocity)], atol=1e-12)
