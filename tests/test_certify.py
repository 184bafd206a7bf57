"""Certified early decisions (MODEL.md 9): the prover, its certificates, and certified vs model labels."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from basin_atlas import kernels
from basin_atlas.atlas.schema import stored_certificates
from basin_atlas.kernels import ModelParameters, SimulationSettings, certify, interval_map, simulate_tile
from basin_atlas.kernels import interval as iv
from basin_atlas.kernels.certificate import FAILED, PROVEN
from basin_atlas.kernels.certify import KERNEL_SHRINK, check_certificate, orbit_certificates
from basin_atlas.pipeline import build, parse_spec
from basin_atlas.pipeline.spec import SpecError

CERTIFIED = SimulationSettings(classification="certified")
ORBIT_LABELS = {kernels.LABEL_CODES[name] for name in kernels.ORBIT_NAMES}


def test_interval_operations_enclose_the_exact_result():
    # 0.1 + 0.2 is not 0.3 in floats; the enclosure must contain both neighbours' exact sum.
    a = iv.add(iv.point(0.1), iv.point(0.2))
    assert a[0] < 0.1 + 0.2 < a[1]
    assert iv.sqrt((2.0, 2.0))[0] < math.sqrt(2.0) < iv.sqrt((2.0, 2.0))[1]
    assert iv.mul((-1.0, 2.0), (-3.0, 1.0))[0] <= -6.0 and iv.mul((-1.0, 2.0), (-3.0, 1.0))[1] >= 3.0
    assert iv.div((1.0, 1.0), (-1.0, 1.0)) == (-math.inf, math.inf)
    assert math.isnan(iv.sqrt((-1.0, 1.0))[0])
    lo, hi = iv.mul((np.array([0.1, -2.0]), np.array([0.3, 1.0])), (np.array([3.0, 1.0]), np.array([3.0, 2.0])))
    assert lo[0] < 0.1 * 3.0 and hi[0] > 0.3 * 3.0 and lo[1] <= -4.0 and hi[1] >= 2.0  # batches of intervals
    # A scaled rotation: both singular values 0.8.
    rotation = iv.points(((0.0, 0.8), (-0.8, 0.0)))
    assert 0.8 <= iv.spectral_norm_bound(rotation) < 0.8 + 1e-7  # sqrt(rounding) at the double root


def test_stable_orbits_are_certified_and_recheck():
    certificates = orbit_certificates()
    by_orbit = {(c.orbit, c.impact): c for c in certificates}
    assert set(by_orbit) == {("P11", 0), ("P12", 0), ("P13", 0), ("P21", 0), ("P21", 1)}
    for name in ("P11", "P12", "P13"):
        cert = by_orbit[name, 0]
        assert cert.status == PROVEN and cert.radius >= 0.01 and cert.rho < 1.0, cert
        # The center is the catalogue's fixed point (post-impact velocity k g T, MODEL.md 7).
        assert cert.center_velocity == pytest.approx(cert.k * 9.81 * math.sqrt(0.2 / 9.81), rel=1e-9)
        assert check_certificate(cert)
    for cert in certificates:
        assert cert.status in (PROVEN, FAILED)


def test_a_region_ten_times_too_large_is_rejected_by_the_prover():
    for cert in orbit_certificates():
        if cert.status == PROVEN:
            assert check_certificate(cert)
            assert not check_certificate(cert._replace(radius=10 * cert.radius)), cert.orbit
    # A region around a point that is not the fixed point (1 ms off) is rejected too.
    p11 = orbit_certificates()[0]
    assert not check_certificate(p11._replace(center_time=p11.center_time + 1e-3))


@pytest.mark.parametrize("restitution", [0.8, 0.9])
def test_p21_is_certified_at_both_impacts(restitution):
    # Its two-impact map is strongly non-normal: proven flight by flight through a chain of ellipses.
    params = ModelParameters(restitution=restitution)
    p21 = [c for c in orbit_certificates(params, SimulationSettings()) if c.orbit == "P21"]
    assert [c.impact for c in p21] == [0, 1]
    for cert in p21:
        assert cert.status == PROVEN and cert.radius >= 1e-3 and cert.rho < 1.0, cert
        assert 0.0 <= cert.defect < 1e-9 * cert.radius
        assert check_certificate(cert, params)
        assert not check_certificate(cert._replace(radius=10 * cert.radius), params)
        assert not check_certificate(cert._replace(radius=2 * cert.radius), params)


def test_the_chain_of_ellipses_maps_each_flight_into_the_next():
    params, settings = ModelParameters(), SimulationSettings()
    model = interval_map.ProofModel(params, settings)
    name, l, _, _, s, w = [p for p in certify.fixed_points(kernels.orbit_catalogue(params, settings), model)
                           if p[0] == "P21"][0]
    flights = interval_map.itinerary(model, s, w, l)
    shape = certify.proof_shape(model, flights, (s, w))
    links = certify.chain(model, flights, (s, w), shape)
    assert len(links) == 2 and links[0].shape == shape and np.array_equal(
        np.array(links[1].target_shape)[:, :, 0], np.array(shape))
    # In the pair of norms the first flight's linear part is the identity; the second carries the contraction.
    _, jac, _ = interval_map.flight_enclosure(model, (iv.point(np.array([s])), iv.point(np.array([w]))), flights[0])
    j1 = np.array([[iv.midpoint(jac[r][c])[0] for c in range(2)] for r in range(2)])
    c1 = np.array(links[1].shape)
    np.testing.assert_allclose(c1 @ j1 @ np.linalg.inv(np.array(shape)), np.eye(2), atol=1e-9)
    assert links[0].threshold * links[1].threshold == pytest.approx(1.0 - certify.RHO_MARGIN)
    assert np.linalg.cond(np.array(shape)) > 100  # the thin, tilted ellipse the z-box covers are for
    # The proof of one radius: each flight's bound, the chained radii close, the product below 1.
    cert = [c for c in orbit_certificates(params, settings) if c.orbit == "P21" and c.impact == 0][0]
    proven, rho, _, q = certify.prove(model, links, np.array([cert.radius, 10 * cert.radius]), cert.k)
    assert proven.tolist() == [True, False] and rho[0] == cert.rho <= 1.0 - certify.RHO_MARGIN and q[0] == 0.0


@pytest.mark.parametrize("shape", [((1.0, 0.0), (0.0, 1.0)), ((3.0, -40.0), (0.5, 7.0)),
                                   ((-2.68448176, 0.22921182), (-152.84766934, -18.60134135))])
def test_the_z_box_cover_covers_the_ellipse_with_small_boxes(shape):
    lo0, hi0, lo1, hi1 = certify.unit_cover(shape)
    matrix = np.array(shape)
    rng = np.random.default_rng(7)
    angle = rng.uniform(0.0, 2.0 * math.pi, 1500)
    radius = np.concatenate([np.ones(500), np.sqrt(rng.uniform(0.0, 1.0, 1000))])  # boundary and inside
    dz = np.linalg.solve(matrix, np.stack([radius * np.cos(angle), radius * np.sin(angle)]))
    for ds, dw in dz.T:
        assert np.any((lo0 <= ds) & (ds <= hi0) & (lo1 <= dw) & (dw <= hi1)), (ds, dw)
    # Each box spans at most 2 / COVER_SQUARES in each coordinate of y = C dz.
    spans = np.abs(matrix) @ np.stack([hi0 - lo0, hi1 - lo1])
    assert np.all(spans <= 2.0 / certify.COVER_SQUARES * (1 + 1e-12))


def _converges(cert, params, n_states, impacts, seed):
    """Sample states the kernel's test accepts; every one must converge to the certified fixed point."""
    rng = np.random.default_rng(seed)
    shape = np.array(cert.shape)
    inverse = np.linalg.inv(shape)
    angle = rng.uniform(0.0, 2.0 * math.pi, n_states)
    radius = cert.radius * np.sqrt(rng.uniform(0.0, 1.0, n_states))
    y = np.stack([radius * np.cos(angle), radius * np.sin(angle)])
    z = np.array([[cert.center_time], [cert.center_velocity]]) + inverse @ y
    design = kernels.stabilizing_design(params)
    paddle = design.trajectory.kernel_args()
    from basin_atlas.kernels.simulate import impact_sequence_kernel, locate_piece, paddle_state

    times, positions, v_pre, v_post = (np.empty(impacts) for _ in range(4))
    accepted = exceptions = 0
    xi = design.period
    for s, w in z.T:
        d = shape @ np.array([s - cert.center_time, w - cert.center_velocity])
        if d @ d > cert.radius**2 * (1 - KERNEL_SHRINK):
            continue
        accepted += 1
        i, offset = locate_piece(paddle, s)
        x, _ = paddle_state(paddle, i, offset, s)
        count, _ = impact_sequence_kernel(paddle, params.gravity, params.restitution, s, x, w, 0.0, False,
                                          times, positions, v_pre, v_post)
        last = (count // cert.l) * cert.l - 1  # after a whole number of cycles
        phase_error = (times[last] - cert.center_time) / xi
        if (count < impacts or abs(phase_error - round(phase_error)) > 1e-9
                or abs(v_post[last] - cert.center_velocity) > 1e-8):
            exceptions += 1
    return accepted, exceptions


@pytest.mark.parametrize("n_states,impacts", [pytest.param(40, 1000, id="small"),
                                              pytest.param(100_000, 1000, id="1e5", marks=pytest.mark.slow)])
def test_states_the_certificate_accepts_converge(n_states, impacts):
    params = ModelParameters()
    for cert in orbit_certificates(params, SimulationSettings()):
        if cert.status != PROVEN:
            continue
        accepted, exceptions = _converges(cert, params, n_states, impacts, seed=cert.k + 10 * cert.impact)
        assert accepted >= 0.95 * n_states
        assert exceptions == 0, cert


def _compare(params, n, phase=0.75):
    x, v = kernels.default_grid(params, nx=n, nv=n)
    model_label, model_steps = simulate_tile(x, v, params, phase)
    cert_label, cert_steps = simulate_tile(x, v, params, phase, CERTIFIED)
    decided = model_label != kernels.LABEL_CODES["UNRESOLVED"]
    np.testing.assert_array_equal(cert_label[decided], model_label[decided])
    assert np.all(cert_steps[decided] <= model_steps[decided])
    changed = ~decided & (cert_label != model_label)
    assert np.all(np.isin(cert_label[changed], list(ORBIT_LABELS)))
    inside = model_label != kernels.LABEL_CODES["OUTSIDE"]
    return model_steps[inside].mean(), cert_steps[inside].mean()


@pytest.mark.parametrize("n", [pytest.param(32, id="32"), pytest.param(512, id="512", marks=pytest.mark.slow)])
def test_certified_equals_model_on_the_reference(n):
    model_steps, cert_steps = _compare(ModelParameters(), n)
    assert cert_steps < 0.6 * model_steps  # it decides earlier: the point of the mode


@pytest.mark.parametrize("n,restitution", [
    pytest.param(24, 0.6, id="24-0.6"),
    *(pytest.param(512, e, id=f"512-{e}", marks=pytest.mark.slow) for e in (0.6, 0.7, 0.8, 0.9)),
])
def test_certified_equals_model_on_the_restitution_sweep(n, restitution):
    _compare(ModelParameters(restitution=restitution), n)


def test_model_mode_has_no_regions_and_is_the_default():
    assert SimulationSettings().classification == "model"
    with pytest.raises(ValueError, match=r"classification='fast' is not valid; valid modes are \['model', 'certified'\]"):
        SimulationSettings(classification="fast")


def test_spec_classification_is_validated_hashed_and_recorded(tmp_path):
    base = parse_spec('[simulation]\nclassification = "model"')
    certified = parse_spec('[simulation]\nclassification = "certified"')
    assert base.settings.classification == "model"
    assert certified.settings.classification == "certified"
    assert certified.spec_hash != base.spec_hash
    assert parse_spec("") == certified  # the default for new specs (the kernels' SimulationSettings() stays model)
    assert parse_spec(certified.to_toml()) == certified
    with pytest.raises(SpecError, match=r"\[simulation\] classification = 'fast' is (not valid|invalid)"):
        parse_spec('[simulation]\nclassification = "fast"')
    with pytest.raises(SpecError, match=r"\[simulation\] classification = 1 is invalid"):
        parse_spec("[simulation]\nclassification = 1")
    spec = parse_spec('[simulation]\nclassification = "certified"\n[grid]\nx = { n = 24 }\nv = { n = 24 }\n'
                      "[tiles]\nx = 12\nv = 24\n")
    store = tmp_path / "certified.zarr"
    build(spec, store, workers=1, progress=False)
    dataset = xr.open_zarr(store, consolidated=False)
    assert dataset.attrs["classification"] == "certified"
    expected, _ = simulate_tile(spec.x(), spec.v(), spec.parameters, 0.75, spec.settings)
    np.testing.assert_array_equal(dataset["label"].values[0, 0, 0, 0, 0, 0], expected)
    certificates = stored_certificates(dataset, (0, 0, 0, 0, 0))
    assert {c.orbit for c in certificates} >= {"P11", "P12", "P13"}
    assert all(check_certificate(c, spec.parameters, spec.settings) for c in certificates)
    assert dataset["orbit_certificate_status"].values[0, 0, 0, 0, 0, 0, 0] == PROVEN
    from basin_atlas.atlas.info import store_summary

    summary = store_summary(str(store), tiles_total=2, tiles_present=2, finalized=True)
    assert summary.classification == "certified" and summary.to_json()["classification"] == "certified"
    assert any(line.startswith("classification: certified (MODEL.md section 4, plus certified") for line in summary.lines())


def test_atlas_model_reads_the_mode_and_takes_model_for_specs_stored_before_it():
    from basin_atlas.atlas.model import atlas_model

    certified = parse_spec('[simulation]\nclassification = "certified"')
    _, settings = atlas_model(xr.Dataset(attrs={"spec_toml": certified.to_toml()}))
    assert settings.classification == "certified"
    legacy = "\n".join(line for line in parse_spec("").to_toml().splitlines() if not line.startswith("classification"))
    _, settings = atlas_model(xr.Dataset(attrs={"spec_toml": legacy}))
    assert settings.classification == "model"


def test_the_proofs_jacobian_is_the_impact_maps():
    # The interval Jacobian (implicit-function formulas) at each fixed point has the eigenvalues of
    # the catalogue's finite-difference Jacobian of the simulated map, and of (4.17) for P1k.
    params, settings = ModelParameters(), SimulationSettings()
    model = interval_map.ProofModel(params, settings)
    catalogue = {info.name[:3]: info for info in kernels.orbit_catalogue(params, settings)}
    for name, l, _, _, s, w in certify.fixed_points(kernels.orbit_catalogue(params, settings), model):
        flights = interval_map.itinerary(model, s, w, l)
        _, jac, ok = interval_map.return_map(model, (iv.point(np.array([s])), iv.point(np.array([w]))), flights)
        assert ok[0]
        matrix = np.array([[iv.midpoint(jac[r][c])[0] for c in range(2)] for r in range(2)])
        width = max(float(jac[r][c][1][0] - jac[r][c][0][0]) for r in range(2) for c in range(2))
        assert width < 1e-9
        # The map in (t, v+) is conjugate to the catalogue's map in (t, v-): same eigenvalues.
        got = np.sort_complex(np.linalg.eigvals(matrix).astype(complex))
        expected = np.sort_complex(catalogue[name].eigenvalues)
        np.testing.assert_allclose(got, expected, atol=1e-5, err_msg=name)


def test_certificates_are_paid_once_user_cache_then_store(tmp_path, monkeypatch):
    from basin_atlas.kernels.certify import forget_certificates, prove_certificates
    from basin_atlas.pipeline import certificates as cache

    monkeypatch.setenv(cache.CACHE_ENVIRONMENT, str(tmp_path / "cache"))
    params = ModelParameters(restitution=0.77)
    forget_certificates(params, CERTIFIED)
    first = cache.cached_certificates(params, CERTIFIED)
    files = list((tmp_path / "cache" / "certificates").glob("*.json"))
    assert [f.stem for f in files] == [cache.certificate_key(params, CERTIFIED)]
    assert first == prove_certificates(params, CERTIFIED)  # deterministic: the same bits
    # A fresh process (the in-process table emptied) reads the file and proves nothing.
    assert forget_certificates(params, CERTIFIED) == first
    monkeypatch.setattr(certify, "prove_certificates", lambda *a: pytest.fail("proved again"))
    assert cache.cached_certificates(params, CERTIFIED) == first
    # The key changes with the parameters, the proof's settings and the kernels fingerprint, not the mode.
    assert cache.certificate_key(params, SimulationSettings()) == cache.certificate_key(params, CERTIFIED)
    assert cache.certificate_key(params, SimulationSettings(orbit_tolerance=2e-5)) != cache.certificate_key(params, CERTIFIED)
    monkeypatch.setattr(cache, "kernels_fingerprint", lambda: "other")
    assert cache.certificate_key(params, CERTIFIED) != files[0].stem
    # A damaged file is ignored (and proven again), never trusted.
    monkeypatch.undo()
    monkeypatch.setenv(cache.CACHE_ENVIRONMENT, str(tmp_path / "cache"))
    files[0].write_text("{not json")
    assert forget_certificates(params, CERTIFIED) == first
    assert cache.cached_certificates(params, CERTIFIED) == first


def test_a_worker_without_certificates_reads_them_from_the_store(tmp_path, monkeypatch):
    from basin_atlas.kernels.certify import forget_certificates, known_certificates
    from basin_atlas.pipeline import certificates as cache

    monkeypatch.setenv(cache.CACHE_ENVIRONMENT, str(tmp_path / "cache"))
    spec = parse_spec('[simulation]\nclassification = "certified"\n[model]\nrestitution = 0.78\n'
                      '[grid]\nx = { n = 16 }\nv = { n = 16 }\n')
    store = tmp_path / "a.zarr"
    build(spec, store, workers=1, progress=False)
    proven = forget_certificates(spec.parameters, spec.settings)
    for path in (tmp_path / "cache" / "certificates").glob("*.json"):
        path.unlink()  # another machine: no user cache either
    opened = []

    def opener():
        opened.append(True)
        return xr.open_zarr(store, consolidated=False)

    cache.tile_certificates(opener, (0, 0, 0, 0, 0), spec.parameters.as_dict(), spec.settings.as_dict())
    assert opened == [True]
    assert [c[:9] for c in known_certificates(spec.parameters, spec.settings)] == [  # the store keeps no defect
        c[:9] for c in proven if c.status == PROVEN]
    cache.tile_certificates(opener, (0, 0, 0, 0, 0), spec.parameters.as_dict(), spec.settings.as_dict())
    assert opened == [True]  # known in this process now


# --- Next to a period doubling: MODEL.md 4 keeps precedence, checked by an independent long-run simulator ---

#: P11's flip bifurcation: |lambda| = 1 at a = -2 g (1 + e^2) / (1 + e)^2 = -9.93 m/s^2 (e = 0.8, MODEL.md 7).
FLIP_ACCELERATION = -2 * 9.81 * (1 + 0.8**2) / 1.8**2


def _trapping_only_regions(params):
    """The kernel rows of regions proven trapping but *without* the agreement proof (what the prover used to give)."""
    original = certify.agreement_bounds

    def accept(*arguments):
        proven, q = original(*arguments)
        return np.ones_like(proven), q

    try:
        certify.agreement_bounds = accept
        certificates = certify.prove_certificates(params, SimulationSettings())
    finally:
        certify.agreement_bounds = original
    return certify.kernel_regions(certificates, kernels.stabilizing_design(params))


@pytest.mark.parametrize("acceleration", [-9.0, -9.7])
def test_next_to_the_flip_model_keeps_precedence(acceleration, monkeypatch):
    # Near the flip (eigenvalues -> -1) section 4's lag-2 test sees P_2^2 (OTHER) before lag 1 passes for
    # balls that are already in P11's trapping region: a region deciding there would be wrong.
    params = ModelParameters(impact_acceleration=acceleration)
    assert FLIP_ACCELERATION < acceleration
    x, v = kernels.default_grid(params, nx=48, nv=48)
    model_label, _ = simulate_tile(x, v, params, 0.75)
    other = model_label == kernels.LABEL_CODES["OTHER"]
    assert other.sum() > 50
    trapping = _trapping_only_regions(params)
    assert trapping.shape[0] >= 1  # the trapping proof alone holds ...
    from basin_atlas.kernels import tile

    monkeypatch.setattr(tile, "certified_regions", lambda *arguments: trapping)
    wrong, _ = simulate_tile(x, v, params, 0.75, CERTIFIED)
    monkeypatch.undo()
    # ... and would call them P11 (a few P12 or P13: P_2^2k beside those regions), where section 4 says OTHER.
    assert np.all(np.isin(wrong[other], list(ORBIT_LABELS - {kernels.LABEL_CODES["P21"]})))
    assert np.mean(wrong[other] == kernels.LABEL_CODES["P11"]) > 0.5
    # The agreement proof refuses P11's region here, so certified labels are section 4's.
    p11 = [c for c in orbit_certificates(params, SimulationSettings()) if c.orbit == "P11"][0]
    assert p11.status == FAILED
    cert_label, _ = simulate_tile(x, v, params, 0.75, CERTIFIED)
    decided = model_label != kernels.LABEL_CODES["UNRESOLVED"]
    np.testing.assert_array_equal(cert_label[decided], model_label[decided])


def _reference_label(design, join_time, restitution, t_start, w_start, impacts, tolerance=1e-5):
    """MODEL.md 4 on a run of the independent reference solver (tests/reference_solver.py) from a post-impact state.

    ``t_start`` [s] is the impact's time since the switch; after the join the paddle is the periodic
    stabilizing trajectory (its phase-0 frame shifted by join - bottom), integrated here by the
    reference solver itself, with times kept modulo its period so that its piece walk stays short.
    Returns the label and the impact count of section 4's first decision on this run, or (None, impacts).
    """
    from reference_solver import G, next_impact, paddle_pieces

    trajectory, xi, e = design.trajectory, design.period, restitution
    frame = join_time - design.bottom_time  # absolute time = phase-frame time + frame
    t_start = t_start - frame

    def paddle(t):
        for start, end, x0, v0, a in paddle_pieces(trajectory, t + 1.0):
            if start <= t < end:
                return x0 + v0 * (t - start) + 0.5 * a * (t - start) ** 2, v0 + a * (t - start)
        raise AssertionError(t)

    base = t_start - math.floor((t_start - trajectory.start_time) / xi) * xi  # the same instant, reduced
    shift = t_start - base + frame
    t, x, w = base, paddle(base)[0], w_start
    history = []
    for count in range(1, impacts + 1):
        hit = next_impact(trajectory, t, x, w, contact=True)
        assert hit is not None and hit - t > 1e-3, (hit, t)  # no rest: the region forbids it
        v_before = w - G * (hit - t)
        history.append((hit + shift, v_before))
        x, u = paddle(hit)
        w = -e * v_before + (1 + e) * u
        reduced = hit - math.floor((hit - trajectory.start_time) / xi) * xi
        shift += hit - reduced
        t = reduced
        for lag in (1, 2):
            if len(history) < 2 * lag + 1:
                continue
            ks = set()
            for j in range(len(history) - 2 * lag, len(history)):
                ratio = (history[j][0] - history[j - lag][0]) / xi
                k = round(ratio)
                if k < 1 or abs(ratio - k) >= tolerance or abs(history[j][1] - history[j - lag][1]) / (G * xi) >= tolerance:
                    ks.add(None)
                ks.add(k)
            if None in ks or len(ks) != 1:
                continue
            k = ks.pop()
            m = math.floor((history[-1][0] - join_time) / xi)
            names = {(1, 1): "P11", (1, 2): "P12B" if m % 2 else "P12A", (1, 3): ("P13A", "P13B", "P13C")[m % 3],
                     (2, 1): "P21"}
            return names.get((lag, k), "OTHER"), count
    return None, impacts


def _check_against_reference(params, n, per_label, impacts, seed):
    from basin_atlas.kernels.simulate import impact_sequence_kernel

    x, v = kernels.default_grid(params, nx=n, nv=n)
    model_label, model_steps = simulate_tile(x, v, params, 0.75)
    cert_label, cert_steps = simulate_tile(x, v, params, 0.75, CERTIFIED)
    early = (cert_label > 0) & ((cert_steps < model_steps) | (model_label == kernels.LABEL_CODES["UNRESOLVED"]))
    paddle = kernels.switched_paddle(params, 0.75)
    kernel_paddle = paddle.trajectory.kernel_args()
    rng = np.random.default_rng(seed)
    checked = 0
    buffers = [np.empty(200) for _ in range(4)]
    for code in np.unique(cert_label[early]):
        where = np.argwhere(early & (cert_label == code))
        for i, j in where[rng.permutation(len(where))[:per_label]]:
            count, _ = impact_sequence_kernel(kernel_paddle, params.gravity, params.restitution, 0.0, x[i], v[j],
                                              1e-3, False, *buffers)
            n_decided = int(cert_steps[i, j])
            assert count >= n_decided
            times, _, _, v_post = buffers
            label, _ = _reference_label(paddle.design, paddle.join_time, params.restitution, times[n_decided - 1],
                                        v_post[n_decided - 1], impacts)
            assert label == kernels.LABEL_NAMES[code], (x[i], v[j], label, kernels.LABEL_NAMES[code])
            checked += 1
    return checked


@pytest.mark.parametrize("acceleration", [-4.905, -7.4])
def test_certified_labels_agree_with_a_long_reference_run(acceleration):
    # -7.4 m/s^2: the last P11 region the agreement proof accepts on the way to the flip (q = 0.99).
    params = ModelParameters(impact_acceleration=acceleration)
    assert _check_against_reference(params, 40, per_label=1, impacts=150, seed=3) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("acceleration,restitution", [(-4.905, 0.8), (-4.905, 0.9), (-7.4, 0.8), (-7.0, 0.8)])
def test_certified_labels_agree_with_a_long_reference_run_thoroughly(acceleration, restitution):
    params = ModelParameters(impact_acceleration=acceleration, restitution=restitution)
    assert _check_against_reference(params, 96, per_label=6, impacts=600, seed=5) >= 12


@pytest.mark.slow
def test_end_to_end_benchmark_runs_and_reports_every_comparison():
    import subprocess
    import sys
    from pathlib import Path

    result = subprocess.run([sys.executable, "-m", "benchmarks.end_to_end", "--small-n", "16", "--large-n", "24",
                             "--sweep-n", "16", "--repeats", "1"], cwd=Path(__file__).resolve().parents[1],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    for row in ("| 16^2: model / certified |", "| 24^2: model / certified |", "| sweep 16 x 16^2: model / certified |",
                "| sweep 16 x 16^2: model / certified (cold certificate cache) |", "| 16^2 model build - bare import |"):
        assert row in result.stdout, result.stdout


def _flat(value):
    if isinstance(value, (tuple, list)):
        return [leaf for item in value for leaf in _flat(item)]
    return [np.asarray(value)]


@pytest.mark.parametrize("restitution", [0.8, 0.9])
def test_the_compiled_flight_is_the_numpy_reference_bit_for_bit(restitution):
    # The prover's compiled kernel (interval_map.flight_kernel) and its readable numpy form give the same
    # bits, on boxes from a point to far beyond the proven region (ok and not ok, NaN and inf included).
    params, settings = ModelParameters(restitution=restitution), SimulationSettings()
    model = interval_map.ProofModel(params, settings)
    rng = np.random.default_rng(11)
    for _, l, _, _, s, w in certify.fixed_points(kernels.orbit_catalogue(params, settings), model):
        for flight in interval_map.itinerary(model, s, w, l):
            for width in (0.0, 1e-6, 1e-3, 3e-2, 0.3):
                d0, d1 = rng.uniform(-width, width, (2, 500))
                box = ((s + np.minimum(d0, 0.0), s + np.maximum(d0, 0.0) + 0.1 * width),
                       (w + np.minimum(d1, 0.0) - 0.1 * width, w + np.maximum(d1, 0.0)))
                fast = interval_map.flight_observables(model, box, flight)
                slow = interval_map.flight_observables_reference(model, box, flight)
                np.testing.assert_array_equal(fast[2], slow[2])
                for a, b in zip(_flat(fast[:2] + tuple(fast[3][:4])), _flat(slow[:2] + tuple(slow[3][:4])), strict=True):
                    np.testing.assert_array_equal(a, b)  # equal_nan by default
    # The compiled norm bound is the numpy one (kernels.interval.spectral_norm_bound of C' J C^-1).
    name, l, _, _, s, w = certify.fixed_points(kernels.orbit_catalogue(params, settings), model)[-1]
    flights = interval_map.itinerary(model, s, w, l)
    link = certify.chain(model, flights, (s, w), certify.proof_shape(model, flights, (s, w)))[0]
    d0, d1 = rng.uniform(-1e-3, 1e-3, (2, 300))
    box = ((s + np.minimum(d0, 0.0), s + np.maximum(d0, 0.0)), (w + np.minimum(d1, 0.0), w + np.maximum(d1, 0.0)))
    norm, _, jac, ok, _ = interval_map.flight_norms(model, box, link.flight, link.target, link.inverse)
    with np.errstate(all="ignore"):
        reference = iv.spectral_norm_bound(iv.matmul(iv.matmul(link.target_shape, jac), link.inverse))
    np.testing.assert_array_equal(norm, np.where(ok & np.isfinite(reference), reference, np.inf))
    assert ok.mean() > 0.5
