"""The exact harmonic impact solver (kernels.sinusoid) and the orbit search (kernels.orbit_search), MODEL.md 10.

References: a slow solver that steps time finely and bisects (pure Python, sharing no code with the
kernel: it evaluates x_p with numpy), adversarial grazes built by hand, and MODEL.md 10's facts.
"""

import math

import numpy as np
import pytest

from basin_atlas.kernels import labels as L
from basin_atlas.kernels import sinusoid as S
from basin_atlas.kernels.excitation import Harmonics, sinusoid
from basin_atlas.kernels.orbit_search import OrbitSearchError, find_orbits, flip_parameter, phase_copies, solve_orbit

G = 9.81


def paddle_x(excitation, t):
    amplitude, harmonics, phases = excitation.amplitudes, excitation.harmonics, excitation.phases
    return sum(a * math.sin(n * excitation.omega * t + p) for a, n, p in zip(amplitude, harmonics, phases))


def reference_impact(excitation, t0, x0, v0, *, contact, step=2e-5, horizon=1.5):
    """First root after t0 of the gap: march in steps of ``step`` [s] to the first non-positive gap, then bisect."""
    def gap(t):
        return x0 + v0 * (t - t0) - 0.5 * G * (t - t0) ** 2 - paddle_x(excitation, t)

    a = t0 + (1e-9 if contact else 0.0)
    while a < t0 + horizon:
        b = min(a + step, t0 + horizon)
        if gap(b) <= 0:
            for _ in range(200):
                mid = 0.5 * (a + b)
                if gap(mid) > 0:
                    a = mid
                else:
                    b = mid
            return b
        a = b
    return math.inf


EXCITATIONS = [
    sinusoid(gamma=3.0, frequency=10.0),
    sinusoid(gamma=1.3, frequency=25.0, phase=0.4),
    Harmonics([0.004, 0.001], 10.0, [1, 3], [0.0, 0.7]),
]


@pytest.mark.parametrize("excitation", EXCITATIONS, ids=["gamma3", "gamma1.3", "harmonics"])
def test_solver_matches_fine_step_bisection_reference(excitation):
    rng = np.random.default_rng(7)
    exc = excitation.kernel_args()
    worst = 0.0
    for trial in range(24):
        t0 = rng.uniform(0, excitation.period)
        xp, vp, _ = (float(q) for q in excitation.state(t0))
        contact = trial % 2 == 0
        if contact:
            x0, v0 = xp, vp + rng.uniform(0.01, 3.0)
        else:
            x0, v0 = xp + rng.uniform(0.0, 0.5), rng.uniform(-3.0, 3.0)
        t, found = S.next_harmonic_impact(exc, G, t0, x0, v0, S.CONTACT if contact else S.FLIGHT)
        assert found
        worst = max(worst, abs(t - reference_impact(excitation, t0, x0, v0, contact=contact)))
    assert worst < 1e-13


def graze(excitation, t_touch, clearance, lead=0.04):
    """A ball whose flight passes ``clearance`` [m] above the paddle at ``t_touch`` with the paddle's velocity.

    Returns the ball's state at ``t_touch - lead``.  The gap has a minimum there when x_p'' < -g.
    """
    xp, vp, ap = (float(q) for q in excitation.state(t_touch))
    assert ap < -G, "a graze from above needs the paddle accelerating down faster than g"
    x, v = xp + clearance, vp
    t0 = t_touch - lead
    return t0, x - v * lead - 0.5 * G * lead * lead, v + G * lead


@pytest.mark.parametrize("clearance", [1e-6, 1e-9, 1e-12])
def test_a_near_miss_graze_is_not_an_impact(clearance):
    excitation = sinusoid(gamma=3.0, frequency=10.0)
    t_touch = 0.25 * excitation.period  # the paddle's top: x_p'' = -3 g
    t0, x0, v0 = graze(excitation, t_touch, clearance)
    assert x0 > paddle_x(excitation, t0)
    t, found = S.next_harmonic_impact(excitation.kernel_args(), G, t0, x0, v0, S.FLIGHT)
    assert found and t > t_touch + 1e-3  # flew past the graze
    # The later root, checked by the reference marching from just after the graze.
    later = reference_impact(excitation, t_touch + 1e-4, *_state_at(t0, x0, v0, t_touch + 1e-4), contact=False)
    assert abs(t - later) < 1e-12


@pytest.mark.parametrize("depth", [1e-6, 1e-9, 1e-12])
def test_a_shallow_dip_into_the_paddle_is_the_first_root(depth):
    excitation = sinusoid(gamma=3.0, frequency=10.0)
    t_touch = 0.25 * excitation.period
    t0, x0, v0 = graze(excitation, t_touch, -depth)
    t, found = S.next_harmonic_impact(excitation.kernel_args(), G, t0, x0, v0, S.FLIGHT)
    # The gap is x_p'' + g = 2 g curved at its minimum: its first root is about sqrt(depth / g) before it.
    width = math.sqrt(2 * depth / (2 * G))
    assert found and t_touch - 1.5 * width < t < t_touch
    gap = x0 + v0 * (t - t0) - 0.5 * G * (t - t0) ** 2 - paddle_x(excitation, t)
    assert abs(gap) < 1e-15
    # No earlier root: the reference marches to just before it with steps much finer than the dip.
    assert reference_impact(excitation, t0, x0, v0, contact=False, step=1e-5, horizon=t - t0 - 2 * width) == math.inf



def test_a_root_closer_than_the_resolution_of_t_ends_the_flight():
    # Found on the P11 orbit at Gamma 1.1, e 0.5 (impact 226 of a dropped ball): the solver reaches a gap of
    # 1.06e-15 m, just above CONTACT_GAP, closing at 0.65 m/s, so the Taylor root lies below the spacing of the
    # floats near t = 22.8 s; it must end there, not evaluate the same instant forever (found = False).
    excitation = sinusoid(gamma=1.1, frequency=10.0)
    t0, v0 = 22.70495129236661, 0.4904999999999995
    x0 = float(excitation.state(t0)[0])
    t, found = S.next_harmonic_impact(excitation.kernel_args(), G, t0, x0, v0, S.CONTACT)
    assert found and abs(t - (t0 + excitation.period)) < 1e-12
    gap = x0 + v0 * (t - t0) - 0.5 * G * (t - t0) ** 2 - paddle_x(excitation, t)
    assert abs(gap) < 1e-14


@pytest.mark.parametrize("gamma, start", [
    (1.2, (0.09127042194133189, 0.0019932922327728685, 0.15502005301309665)),
    (3.0, (0.018872359346025415, 0.0073603057961254045, 0.04460077620930522)),
])  # fmt: skip
def test_a_probe_beyond_the_paddles_top_does_not_pass_the_first_root(gamma, start):
    # Found by random flights starting near the paddle's top: the Taylor probe at b proved [s, b] root-free
    # and kept its paddle state, the ball was above the paddle's highest point at b and jumped; the stale
    # state of b was then used at the landing point and the solver stepped over the first root (0.6 ms on
    # the first case, 0.14 ms on the second).
    excitation = sinusoid(gamma=gamma, frequency=10.0)
    t0, x0, v0 = start
    t, found = S.next_harmonic_impact(excitation.kernel_args(), G, t0, x0, v0, S.FLIGHT)
    assert found
    assert abs(t - reference_impact(excitation, t0, x0, v0, contact=False, step=1e-5, horizon=0.1)) < 1e-13


def test_the_state_variant_hands_on_the_paddle_state_at_the_impact():
    # The simulation kernels pass each impact's paddle state to the next flight instead of evaluating it twice.
    excitation = sinusoid(gamma=3.0, frequency=10.0)
    exc = excitation.kernel_args()
    rng = np.random.default_rng(11)
    for _ in range(50):
        t0 = rng.uniform(0, excitation.period)
        xp, vp, ap = S.harmonic_state(exc[0], t0)
        v0 = vp + rng.uniform(0.1, 3.0)
        t, found = S.next_harmonic_impact(exc, G, t0, xp, v0, S.CONTACT)
        t2, found2, x_hit, v_hit, a_hit = S.next_harmonic_impact_state(exc, G, t0, xp, v0, S.CONTACT, xp, vp, ap)
        assert found and found2 and t2 == t
        assert (x_hit, v_hit, a_hit) == S.harmonic_state(exc[0], t)


def _state_at(t0, x0, v0, t):
    return x0 + v0 * (t - t0) - 0.5 * G * (t - t0) ** 2, v0 - G * (t - t0)


def test_tangent_departure_at_zero_relative_speed_leaves_only_when_the_paddle_pulls_away():
    excitation = sinusoid(gamma=2.0, frequency=10.0)
    exc = excitation.kernel_args()
    # Below the release phase x_p'' > -g: the paddle pushes, so the "flight" ends at once.
    t_push = 0.0
    xp, vp, _ = (float(q) for q in excitation.state(t_push))
    t, found = S.next_harmonic_impact(exc, G, t_push, xp, vp, S.CONTACT)
    assert found and t == t_push
    # Released at the exact crossing sin = 1/Gamma the ball flies, and comes back later.
    t_release = float(excitation.release_times[0])
    assert math.isclose(math.sin(excitation.omega * t_release), 1 / 2.0, rel_tol=1e-14)
    xp, vp, _ = (float(q) for q in excitation.state(t_release))
    t, found = S.next_harmonic_impact(exc, G, t_release, xp, vp, S.RELEASE)
    reference = reference_impact(excitation, t_release, xp, vp, contact=True)
    assert found and t > t_release + 1e-3 and abs(t - reference) < 1e-12


def test_release_after_a_rest_is_the_next_crossing_of_minus_g():
    excitation = sinusoid(gamma=2.0, frequency=10.0)
    exc = excitation.kernel_args()
    crossing = excitation.period / 12  # asin(1/2) = pi/6
    assert math.isclose(S.release_after(exc, G, 0.0), crossing, rel_tol=1e-14)
    assert math.isclose(S.release_after(exc, G, 0.5 * excitation.period), excitation.period + crossing, rel_tol=1e-14)
    inside = 0.25 * excitation.period  # x_p'' = -2 g < -g: released at once
    assert S.release_after(exc, G, inside) == inside
    assert S.release_after(sinusoid(gamma=0.9, frequency=10.0).kernel_args(), G, 0.0) == math.inf


def test_a_resting_ball_below_gamma_one_is_rest_and_chatter_accumulates_within_t_z():
    excitation = sinusoid(gamma=0.8, frequency=10.0)
    rules = (100, 1e-3, 2.0, 1e-5)
    code, steps = S.classify_harmonic_ball(excitation.kernel_args(), rules, G, 0.5, np.empty((0, 5)), 0.0, 0.05, 0.0)
    assert code == L.REST and steps > 2
    # Without the rest rule the chatter accumulates at a finite time within MODEL.md 7's t_Z, taken for
    # the weakest relative curvature g + x_p'' >= g (1 - Gamma), after which the paddle holds the ball.
    times, v_pre, v_post = np.empty(80), np.empty(80), np.empty(80)
    count, _ = S.harmonic_impact_sequence_kernel(excitation.kernel_args(), G, 0.5, 0.0, 0.01, 0.0, 0.0, times, v_pre, v_post)
    intervals = np.diff(times[:count])
    assert count == 80 and np.all(intervals >= 0) and intervals[-1] == 0.0
    u0 = v_post[0] - float(excitation.state(times[0])[1])
    t_z = 2 * u0 / (G * (1 - 0.8) * (1 - 0.5))
    assert 0 < times[count - 1] - times[0] <= t_z


def test_exact_jacobian_matches_finite_differences():
    excitation = sinusoid(gamma=2.5, frequency=10.0)
    exc = excitation.kernel_args()
    out, plus, minus = np.empty(6), np.empty(6), np.empty(6)
    t, v = 0.013, 1.1
    assert S.harmonic_impact_step(exc, G, 0.7, t, v, out)
    h = 1e-7
    numeric = np.empty((2, 2))
    for col, (dt, dv) in enumerate(((h, 0.0), (0.0, h))):
        S.harmonic_impact_step(exc, G, 0.7, t + dt, v + dv, plus)
        S.harmonic_impact_step(exc, G, 0.7, t - dt, v - dv, minus)
        numeric[:, col] = (plus[:2] - minus[:2]) / (2 * h)
    np.testing.assert_allclose(out[2:].reshape(2, 2), numeric, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("restitution", [0.5, 0.8])
@pytest.mark.parametrize("k", [1, 2])
def test_model_10_facts_existence_take_off_phase_and_period_doubling(restitution, k):
    e = restitution
    gamma_k = k * math.pi * (1 - e) / (1 + e)
    gamma_pd = math.hypot(gamma_k, 2 * (1 + e * e) / (1 + e) ** 2)
    frequency = 10.0

    def excitation(gamma):
        return sinusoid(gamma=gamma, frequency=frequency)

    # Existence at Gamma_k: found just above it (to 1e-9), none just below.
    def p1k(gamma):
        return [o for o in find_orbits(excitation(gamma), e, l_max=1, k_max=k) if o.k == k]

    assert p1k(gamma_k * (1 + 1e-9))
    assert not p1k(gamma_k * (1 - 1e-9))
    # The stable branch: take-off k g T / 2, cos phi* = Gamma_k / Gamma, eigenvalue modulus e (MODEL.md 7).
    gamma = 0.5 * (gamma_k + gamma_pd)
    period = 1 / frequency
    stable = [o for o in p1k(gamma) if o.stable]
    assert len(stable) == 1
    orbit = stable[0]
    assert abs(orbit.v_post[0] - k * G * period / 2) < 1e-12
    phase = 2 * math.pi * frequency * orbit.impact_times[0]
    assert abs(math.cos(phase) - gamma_k / gamma) < 1e-10 and math.sin(phase) > 0
    # MODEL.md 7 with the paddle's acceleration at impact, a = -Gamma g sin(phi*).
    a = -gamma * G * math.sin(phase)
    b = G + a * (1 + e) ** 2 + G * e * e
    expected = np.sort_complex(np.roots([G, -b, e * e * G]).astype(complex))
    np.testing.assert_allclose(np.sort_complex(orbit.eigenvalues), expected, atol=1e-6)
    # Period doubling at Gamma_PD(k), to 1e-9, by bisection on the Newton-followed branch.
    start = gamma_k * 1.001 + 1e-3
    branch = [o for o in p1k(start) if o.stable][0]
    found = flip_parameter(excitation, e, branch, start, gamma_pd * 1.1 + 0.05)
    assert abs(found - gamma_pd) < 1e-9


def test_gamma_one_and_its_flip_at_e_half_are_the_quoted_values():
    assert math.isclose(math.pi * 0.5 / 1.5, math.pi / 3, rel_tol=1e-15)
    orbit = [o for o in find_orbits(sinusoid(gamma=1.2, frequency=10.0), 0.5, l_max=1, k_max=1) if o.stable][0]
    found = flip_parameter(lambda g: sinusoid(gamma=g, frequency=10.0), 0.5, orbit, 1.2, 2.0)
    assert abs(found - math.sqrt(math.pi**2 / 9 + 100 / 81)) < 1e-9


def test_period_doubled_orbit_is_found_past_the_flip_and_has_two_phases():
    orbits = find_orbits(sinusoid(gamma=1.6, frequency=10.0), 0.5)
    doubled = [o for o in orbits if (o.l, o.k) == (2, 2)]
    assert len(doubled) == 1 and doubled[0].stable
    assert len(phase_copies(doubled[0], 0.1)) == 2
    p11 = [o for o in orbits if (o.l, o.k) == (1, 1)]
    assert p11 and not any(o.stable for o in p11)  # past Gamma_PD(1) = 1.5268


def test_newton_refuses_a_guess_with_no_orbit():
    with pytest.raises(OrbitSearchError, match="P1\\^1"):
        solve_orbit(sinusoid(gamma=0.5, frequency=10.0), 0.5, 1, 1, 0.01, 0.49)


def test_a_ball_started_on_the_stable_orbit_is_classified_to_its_catalogue_code():
    excitation = sinusoid(gamma=1.2, frequency=10.0)
    orbit = [o for o in find_orbits(excitation, 0.5, l_max=1, k_max=1) if o.stable][0]
    t = orbit.impact_times[0]
    catalogue = np.array([[11.0, 1, 1, t, orbit.v_pre[0]]])
    x, _, _ = (float(q) for q in excitation.state(t))
    rules = (100, 1e-3, 2.0, 1e-5)
    # Start half a flight after the impact, on the orbit.
    half = excitation.period / 2
    x0, v0 = x + orbit.v_post[0] * half - 0.5 * G * half * half, orbit.v_post[0] - G * half
    code, steps = S.classify_harmonic_ball(excitation.kernel_args(), rules, G, 0.5, catalogue, t + half, x0, v0)
    assert (code, steps) == (11, 3)
    code, _ = S.classify_harmonic_ball(excitation.kernel_args(), rules, G, 0.5, np.empty((0, 5)), t + half, x0, v0)
    assert code == L.OTHER


# ------------------------------------------------------------------ the studies: bifurcation diagram, sweep basins, CLI
def test_bifurcation_diagram_puts_balls_on_the_p11_branch_and_marks_its_flip():
    from basin_atlas.atlas.bifurcation import bifurcation_diagram

    e = 0.5
    values = np.linspace(1.1, 1.6, 21)
    diagram = bifurcation_diagram(sinusoid(gamma=1.2, frequency=10.0), e, values=values, states=12, transient=300,
                                  recorded=4, k_max=2)  # fmt: skip
    gamma_1 = math.pi / 3
    expected = np.arccos(gamma_1 / values) / (2 * math.pi)  # the stable branch's impact phase
    p11 = [b for b in diagram.branches if b["name"] == "P11"][0]
    on_grid = np.interp(diagram.branch_values, values, expected)
    inside = p11["stable"]
    assert inside.any() and np.nanmax(np.abs(p11["phase"][inside, 0] - on_grid[inside])) < 1e-10
    # Below the flip some balls settle on the orbit: their impact phase is the branch's.
    below = values < 1.5
    hits = np.abs(diagram.phase[below] - expected[below, None, None]) < 1e-6
    assert hits.any(axis=(1, 2)).all()
    flips = dict(diagram.flips)
    assert abs(flips["P11"] - math.sqrt(math.pi**2 / 9 + 100 / 81)) < 1e-9


def test_sweep_basins_one_code_per_branch_across_slices():
    from basin_atlas.atlas.bifurcation import sweep_basins
    from basin_atlas.kernels import SimulationSettings

    settings = SimulationSettings(height_limit=0.5, max_impacts=300)
    basins = sweep_basins(sinusoid(gamma=1.2, frequency=10.0), [1.2, 1.3], [0.5], nx=24, nv=24, settings=settings)
    codes = {name: code for code, name in basins.orbits.items()}
    assert "P11" in codes
    for i in range(2):
        labels = basins.label[i, 0]
        assert np.count_nonzero(labels == codes["P11"]) > 0
        assert set(np.unique(labels)) <= {*basins.orbits, L.OUTSIDE, L.UNRESOLVED, L.OTHER, L.REST, L.TOO_HIGH}
        assert math.isclose(sum(basins.fractions[(i, 0)].values()), 1.0, rel_tol=1e-12)
    # Chunked equals eager: one slice computed alone gives the same labels.
    alone = sweep_basins(sinusoid(gamma=1.2, frequency=10.0), [1.2], [0.5], nx=24, nv=24, settings=settings)
    remap = {alone.orbits[c]: c for c in alone.orbits}
    same = np.vectorize(lambda c: codes.get(alone.orbits.get(c, ""), c))(alone.label[0, 0])
    assert remap and np.array_equal(same, basins.label[0, 0])


def test_cli_bifurcation_writes_the_diagram_and_refuses_bad_input(tmp_path):
    from click.testing import CliRunner

    from basin_atlas.workflows.cli import main

    runner = CliRunner()
    out = tmp_path / "out"
    result = runner.invoke(main, ["bifurcation", "vibrated", "--range", "1:1.3", "--values", "12", "--states", "4",
                                  "--transient", "50", "--out", str(out)])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "period doubling of P11 at gamma = 1.0708364682" in result.output  # e = 0.8: MODEL.md 10's Gamma_PD(1)
    assert {p.name for p in out.iterdir()} >= {"bifurcation.png", "bifurcation.npz", "branches.md"}
    bad = tmp_path / "bad.toml"
    bad.write_text('[excitation]\nkind = "sinusoid"\namplitude = -0.01\nfrequency = 10.0\n')
    result = runner.invoke(main, ["bifurcation", str(bad), "--out", str(tmp_path / "o2")])
    assert result.exit_code == 1 and result.output.count("\n") == 1 and "amplitude=-0.01" in result.output
    result = runner.invoke(main, ["bifurcation", "vibrated", "--range", "5:1", "--out", str(tmp_path / "o3")])
    assert result.exit_code == 1 and "--range='5:1'" in result.output


def test_a_period_doubled_branch_ends_at_its_flip_and_is_never_its_parent_run_twice():
    from basin_atlas.kernels.orbit_search import sweep_branches

    slices = [(sinusoid(gamma=g, frequency=10.0), 0.5) for g in (1.6, 1.55, 1.5, 1.45)]  # flip at 1.5268
    branches = sweep_branches(slices, k_max=2)
    doubled = [b for b in branches if (b.l, b.k) == (2, 2) and b.orbits[0] is not None]
    assert doubled and all(b.orbits[2] is None and b.orbits[3] is None for b in doubled)
    p11 = [b for b in branches if (b.l, b.k) == (1, 1) and b.codes]
    assert len(p11) == 1 and p11[0].orbits[3].stable and not p11[0].orbits[0].stable
