"""Kernels against the analytic facts of MODEL.md section 7 and a literal reference classifier (section 4)."""

import math

import numpy as np
import pytest

from basin_atlas import kernels
from basin_atlas.kernels import ModelParameters, SimulationSettings
from basin_atlas.kernels import labels as L

G = 9.81


@pytest.fixture(scope="module")
def catalogue():
    return {o.name: o for o in kernels.orbit_catalogue()}


@pytest.mark.parametrize("name, k", [("P11", 1), ("P12A", 2), ("P13A", 3)])
def test_p1k_fixed_points(catalogue, name, k):
    design = kernels.stabilizing_design()
    half = design.period / 2
    orbit = catalogue[name]
    (t,), (x,), (v_pre,), (apex,) = orbit.impact_times, orbit.impact_positions, orbit.impact_velocities, orbit.apex_heights
    x_p, v_p, a_p = design.trajectory.state(t)
    assert x == pytest.approx(x_p, abs=1e-12)
    assert v_p == pytest.approx(k * design.nominal_impact_velocity, abs=1e-9)  # paddle at k v1
    assert a_p == -G / 2
    assert v_pre == pytest.approx(-k * G * half, abs=1e-9)
    take_off = -0.8 * v_pre + 1.8 * v_p
    assert take_off == pytest.approx(k * G * half, abs=1e-9)  # k g T
    assert apex - x == pytest.approx(k * k * 0.1, abs=1e-9)  # k^2 h1 above the impact point
    seq = kernels.impact_sequence(design.trajectory, x, take_off, t0=t, max_impacts=3, rest_interval=0.0)
    np.testing.assert_allclose(np.diff(np.concatenate([[t], seq.times])), k * design.period, atol=1e-9)
    assert orbit.l == 1 and orbit.k == k and orbit.stable


def test_catalogue_phases_and_p21(catalogue):
    assert [o.name for o in catalogue.values()] == list(kernels.ORBIT_NAMES)
    assert [catalogue[n].phase_index for n in ("P12A", "P12B", "P13A", "P13B", "P13C")] == [0, 1, 0, 1, 2]
    p21 = catalogue["P21"]
    assert p21.l == 2 and p21.k == 1 and np.all(np.isfinite(p21.impact_times))
    # Two impacts per period with two different apex heights, and it closes after one period.
    assert abs(p21.apex_heights[0] - p21.apex_heights[1]) > 1e-3
    design = kernels.stabilizing_design()
    t_next, v_next = kernels.impact_map(design, p21.impact_times[0], p21.impact_velocities[0], impacts=2)
    assert t_next - p21.impact_times[0] == pytest.approx(design.period, abs=1e-10)
    assert v_next == pytest.approx(p21.impact_velocities[0], abs=1e-10)


def eigenvalues_417(a, e=0.8, g=G):
    b = g + a * (1 + e) ** 2 + g * e * e
    root = np.sqrt(complex(b * b - 4 * e * e * g * g))
    return np.array([(b + root) / (2 * g), (b - root) / (2 * g)])


def sort_eigs(values):
    return np.array(sorted(np.asarray(values, dtype=complex), key=lambda z: (round(z.real, 6), z.imag)))


STABLE_LOW = -2 * G * (1 + 0.8**2) / (1 + 0.8) ** 2  # -9.93...


@pytest.mark.parametrize("a_p", [-1.5, -3.0, -G / 2, -8.0, -9.5, -10.5, -12.0, -15.0])
def test_jacobian_eigenvalues_match_417(a_p):
    """Finite-difference Jacobian of the simulated P11 impact map vs (4.17), inside and below the stable interval."""
    params = ModelParameters(impact_acceleration=a_p, start_velocity_factor=1.5)
    design = kernels.stabilizing_design(params)
    fixed = kernels.catalogue.find_fixed_point(design, 0.0, -G * design.period / 2, 1, 1)
    assert fixed == (pytest.approx(0.0, abs=1e-12), pytest.approx(-G * design.period / 2, abs=1e-12))
    jac = kernels.catalogue.map_jacobian(design, *fixed, impacts=1, step=1e-6)
    got = sort_eigs(np.linalg.eigvals(jac))
    expect = sort_eigs(eigenvalues_417(a_p))
    np.testing.assert_allclose(got, expect, atol=1e-6, rtol=0)
    stable = STABLE_LOW < a_p < 0
    assert (np.max(np.abs(got)) < 1) == stable
    if -G <= a_p <= -G * ((1 - 0.8) / (1 + 0.8)) ** 2:
        np.testing.assert_allclose(np.abs(got), 0.8, atol=1e-6)


def test_reference_eigenvalues(catalogue):
    np.testing.assert_allclose(sort_eigs(catalogue["P11"].eigenvalues), sort_eigs([0.01 + 0.79994j, 0.01 - 0.79994j]), atol=1e-5)


@pytest.mark.parametrize("a, e, u0", [(-3.0, 0.8, 0.5), (2.0, 0.5, 1.0), (0.0, 0.9, 0.2)])
def test_chatter_time(a, e, u0):
    """On a constant-acceleration paddle, all impacts fall within t_Z = 2 u0 / ((g + a)(1 - e))."""
    traj = kernels.Trajectory([100.0], [a], 0.0, 0.0, periodic=False)
    seq = kernels.impact_sequence(traj, 0.0, u0, t0=0.0, restitution=e, max_impacts=120, rest_interval=0.0)
    t_z = 2 * u0 / ((G + a) * (1 - e))
    assert seq.times.size == 120
    assert np.all(seq.times <= t_z * (1 + 1e-12))
    n = np.arange(1, 121)
    np.testing.assert_allclose(seq.times, t_z * (1 - e**n), rtol=1e-9, atol=1e-12)


def test_proposition_1_bound_over_1e5_chaos_impacts():
    chaos = kernels.chaos_trajectory(0.03, 2 * G)
    seq = kernels.impact_sequence(chaos, 0.1, 0.0, t0=0.0, max_impacts=100_000, release_at_rest=True)
    assert seq.times.size == 100_000
    apex = seq.positions + np.where(seq.v_post > 0, seq.v_post**2 / (2 * G), 0.0)
    bound = ((1 + 0.8) / (1 - 0.8)) ** 2 * 2 * G * 0.03 / G
    assert bound == pytest.approx(4.86)
    assert apex.max() < bound
    assert 1.7 < apex.max() < 2.4  # MODEL: simulated apexes stay near 2.06 m


def test_drops_reach_every_orbit_and_rest():
    """Balls dropped from 0-2 m at random phases of the reference trajectory reach all five orbits, and some rest."""
    rng = np.random.default_rng(1)
    design = kernels.stabilizing_design()
    traj = design.trajectory
    n = 3000
    heights = rng.uniform(0.0, 2.0, n)
    t0 = traj.start_time + rng.uniform(0, design.period, n)
    floor = traj.position(t0)
    label, steps = kernels.classify_states(
        floor + heights, np.zeros(n), trajectory=traj, join_time=traj.start_time, stabilizing_period=design.period, t0=t0
    )
    found = set(np.unique(label).tolist())
    for code in (L.P11, L.P12A, L.P12B, L.P21, L.REST):
        assert code in found, L.LABEL_NAMES[code]
    assert found & {L.P13A, L.P13B, L.P13C}
    assert np.all(steps[label == L.REST] >= 2)


def reference_label(traj, join_time, xi, x0, v0, settings, e=0.8):
    """MODEL.md section 4, literally, over the kernel's impact sequence."""
    seq = kernels.impact_sequence(traj, x0, v0, t0=0.0, restitution=e, max_impacts=settings.max_impacts, rest_interval=0.0)
    t, v = seq.times, seq.v_pre
    tol = settings.orbit_tolerance
    if x0 + max(v0, 0) ** 2 / (2 * G) > settings.height_limit:
        return L.TOO_HIGH, 0
    for n in range(1, t.size + 1):
        j = n - 1  # 0-based index of impact n
        if n >= 2 and t[j] - t[j - 1] < settings.rest_interval:
            return L.REST, n
        for lag in (1, 2):
            if n < 3 * lag:
                continue
            ks = []
            for jj in range(j - 2 * lag + 1, j + 1):
                ratio = (t[jj] - t[jj - lag]) / xi
                k = round(ratio)
                if k < 1 or abs(ratio - k) >= tol or abs(v[jj] - v[jj - lag]) / (G * xi) >= tol:
                    break
                ks.append(k)
            if len(ks) == 2 * lag and len(set(ks)) == 1:
                k = ks[0]
                m = math.floor((t[j] - join_time) / xi)
                if lag == 2:
                    return (L.P21 if k == 1 else L.OTHER), n
                return {1: L.P11, 2: (L.P12A, L.P12B)[m % 2], 3: (L.P13A, L.P13B, L.P13C)[m % 3]}.get(k, L.OTHER), n
        if seq.v_post[j] > 0 and seq.positions[j] + seq.v_post[j] ** 2 / (2 * G) > settings.height_limit:
            return L.TOO_HIGH, n
    return L.UNRESOLVED, settings.max_impacts


@pytest.mark.parametrize("phase", [0.75, 0.3])
def test_tile_matches_literal_reference_classifier(phase):
    settings = SimulationSettings()
    paddle = kernels.switched_paddle(phase=phase)
    x, v = kernels.default_grid(nx=64, nv=64)
    label, steps = kernels.simulate_tile(x, v, phase=phase)
    rng = np.random.default_rng(7)
    inside = np.argwhere(label != L.OUTSIDE)
    for i, j in inside[rng.choice(len(inside), 250, replace=False)]:
        expect = reference_label(paddle.trajectory, paddle.join_time, paddle.design.period, x[i], v[j], settings)
        assert (label[i, j], steps[i, j]) == expect, (x[i], v[j])
    # OUTSIDE exactly where the state leaves R.
    h = settings.height_limit
    X, V = np.meshgrid(x, v, indexing="ij")
    in_r = (X >= paddle.switch_position) & (X <= h) & (np.abs(V) < np.sqrt(np.maximum(2 * G * (h - X), 0)))
    np.testing.assert_array_equal(label == L.OUTSIDE, ~in_r)
    assert np.all(steps[~in_r] == 0)


def test_tile_is_deterministic_and_tiling_independent():
    x, v = kernels.default_grid(nx=48, nv=40)
    a = kernels.simulate_tile(x, v)
    b = kernels.simulate_tile(x, v)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    parts = kernels.simulate_tile(x[:20], v[13:]), kernels.simulate_tile(x[20:], v[:13])
    np.testing.assert_array_equal(parts[0][0], a[0][:20, 13:])
    np.testing.assert_array_equal(parts[1][1], a[1][20:, :13])


def test_reference_grid_label_fractions():
    """A coarse check of the reference basin map: every orbit of the thesis is present at phase 0.75."""
    x, v = kernels.default_grid(nx=128, nv=128)
    label, steps = kernels.simulate_tile(x, v)
    fractions = {L.LABEL_NAMES[c]: np.mean(label == c) for c in L.LABEL_NAMES}
    for name in ("P11", "P12A", "P12B", "P13A", "P13B", "P13C", "P21", "REST"):
        assert fractions[name] > 0.001, name
    assert fractions["P11"] > 0.2
    assert sum(fractions.values()) == pytest.approx(1.0)
    assert label.dtype == np.int8 and steps.dtype == np.int16
    assert steps.max() <= 100


@pytest.mark.parametrize(
    "x, v, match",
    [
        ([0.1, np.nan], [0.0], "x contains a non-finite value nan"),
        ([0.1], [np.inf], "v contains a non-finite value inf"),
        ([[0.1]], [0.0], "x must be a 1-D array"),
    ],
)
def test_tile_bad_states(x, v, match):
    with pytest.raises(ValueError, match=match):
        kernels.simulate_tile(x, v)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("max_impacts", 0, r"max_impacts=0 is outside the valid range \[1, 32767\]"),
        ("max_impacts", 1.5, r"max_impacts=1.5 is not an integer"),
        ("rest_interval", -1e-3, r"rest_interval=-0.001"),
        ("height_limit", 0.0, r"height_limit=0.0"),
        ("orbit_tolerance", float("nan"), r"orbit_tolerance=nan is not finite"),
    ],
)
def test_bad_settings(field, value, match):
    with pytest.raises(ValueError, match=match):
        SimulationSettings(**{field: value})


@pytest.mark.parametrize("restitution", [0.5, 0.8, 0.95])
def test_stability_limit_is_where_the_analytic_eigenvalue_crosses_minus_one(restitution):
    """MODEL.md section 7: stable for -2g(1+e^2)/(1+e)^2 < a < 0; (4.17) gives lambda = -1 at the limit."""
    from basin_atlas.kernels import stability_limit

    g, e = 9.81, restitution
    a = -stability_limit(e, gravity=g)
    b = g + a * (1 + e) ** 2 + g * e**2
    smaller = (b - math.sqrt(b * b - 4 * e * e * g * g)) / (2 * g)
    assert smaller == pytest.approx(-1.0, abs=1e-12)
    assert stability_limit(e, gravity=1.0) == pytest.approx(stability_limit(e) / 9.81)
