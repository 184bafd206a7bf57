"""The orbit catalogue: fixed points, apex heights and stability of the atlas's periodic orbits.

Fixed points are found by Newton's method on the *exact* impact map of the stabilizing
trajectory, ``(t_n, v_n^-) -> (t_{n+l}, v_{n+l}^-)``, with a central-difference Jacobian.
Its eigenvalues decide stability (|lambda| < 1); for P1k they match (4.17).
"""

import functools
import math
from typing import NamedTuple

import numpy as np

from . import labels as L
from .arguments import check_instance
from .balls import impact_sequence
from .designs import StabilizingDesign
from .errors import BasinAtlasError
from .params import ModelParameters, SimulationSettings, check_finite, check_int
from .simulate import bounce
from .states import classify_states

#: The catalogue's table, one row per orbit in the order of :data:`kernels.labels.ORBIT_NAMES`:
#: (label code, impacts per cycle l, paddle periods k, phase index); names are the codes' names.
CATALOGUE_ROWS = (
    (L.P11, 1, 1, 0),
    (L.P12A, 1, 2, 0),
    (L.P12B, 1, 2, 1),
    (L.P13A, 1, 3, 0),
    (L.P13B, 1, 3, 1),
    (L.P13C, 1, 3, 2),
    (L.P21, 2, 1, 0),
)


class OrbitInfo(NamedTuple):
    """One periodic orbit on the stabilizing trajectory (phase-0 frame: nominal P11 impact at t = 0).

    ``impact_times`` [s] in [-p, xi - p), ``impact_positions`` [m], ``impact_velocities`` (pre-impact,
    [m/s]) and ``apex_heights`` [m, absolute] have one entry per impact of the cycle (l of them).
    The phase index tells P12A/B and P13A/B/C apart: they share their fixed point and differ in the
    parity (mod 2 or 3) of the stabilizing period, counted from the join, of their impacts.
    Entries are NaN (and ``stable`` False) if no such orbit was found.
    """

    name: str
    code: int
    l: int
    k: int
    phase_index: int
    impact_times: np.ndarray
    impact_positions: np.ndarray
    impact_velocities: np.ndarray
    apex_heights: np.ndarray
    eigenvalues: np.ndarray
    eigenvalue_modulus: float
    stable: bool


def impact_map(design: StabilizingDesign, t, v_pre, impacts=1):
    """Apply the exact impact map ``impacts`` times from an impact at time ``t`` [s] with pre-impact velocity ``v_pre`` [m/s].

    Args:
        design: the :class:`StabilizingDesign` whose trajectory the ball bounces on.
        t: the impact time [s]; v_pre: the ball's velocity just before it [m/s].
        impacts: how many impacts to advance, >= 1.

    Returns ``(t_next [s], v_pre_next [m/s])`` (NaN if the ball comes to rest first).
    """
    check_instance("design", design, StabilizingDesign, "a kernels.StabilizingDesign")
    t, v_pre = check_finite("t", t), check_finite("v_pre", v_pre)
    if abs(t) > 1e7:  # as chaos_paddle's start_time: beyond it the periodic shift below loses t's precision or overflows
        raise BasinAtlasError(f"t={t!r} is invalid: expected |t| <= 1e7 s")
    impacts = check_int("impacts", impacts, 1, 10**6)
    params = design.params
    trajectory = design.trajectory
    start = trajectory.start_time
    shift = math.floor((t - start) / design.period) * design.period  # the map is periodic in t
    x, v_paddle, _ = trajectory.state(t - shift)
    v_post = bounce(params.restitution, v_pre, v_paddle)
    seq = impact_sequence(
        trajectory,
        x,
        v_post,
        t0=t - shift,
        restitution=params.restitution,
        gravity=params.gravity,
        max_impacts=impacts,
        rest_interval=0.0,
    )
    if seq.times.size < impacts:
        return math.nan, math.nan
    return seq.times[-1] + shift, seq.v_pre[-1]


def map_jacobian(design, t, v_pre, impacts=1, step=1e-6):
    """Central-difference Jacobian of :func:`impact_map` in (t [s], v [m/s])."""
    jac = np.empty((2, 2))
    for col, (dt, dv) in enumerate(((step, 0.0), (0.0, step))):
        plus = impact_map(design, t + dt, v_pre + dv, impacts)
        minus = impact_map(design, t - dt, v_pre - dv, impacts)
        jac[:, col] = (np.subtract(plus, minus)) / (2 * step)
    return jac


def find_fixed_point(design, t, v_pre, l, k, *, iterations=50, tolerance=1e-13):
    """Newton's method for F^l(t, v) = (t + k xi, v) from the guess (t, v_pre); returns (t, v) or None."""
    for _ in range(iterations):
        t_next, v_next = impact_map(design, t, v_pre, l)
        if not math.isfinite(t_next):
            return None
        residual = np.array([t_next - t - k * design.period, v_next - v_pre])
        if np.max(np.abs(residual)) < tolerance:
            return t, v_pre
        jac = map_jacobian(design, t, v_pre, l, step=1e-7) - np.eye(2)
        try:
            dt, dv = np.linalg.solve(jac, -residual)
        except np.linalg.LinAlgError:
            return None
        t, v_pre = t + dt, v_pre + dv
    t_next, v_next = impact_map(design, t, v_pre, l)
    ok = abs(t_next - t - k * design.period) < 1e-10 and abs(v_next - v_pre) < 1e-10
    return (t, v_pre) if ok else None


def _p21_guess(design, settings):
    """An impact state on a P21 orbit, from balls dropped onto the stabilizing trajectory (or None)."""
    params = design.params
    trajectory = design.trajectory
    heights = np.linspace(0.005, 0.5, 400)
    labels, steps = classify_states(
        heights,
        np.zeros_like(heights),
        trajectory=trajectory,
        join_time=trajectory.start_time,
        stabilizing_period=design.period,
        params=params,
        settings=settings,
        t0=trajectory.start_time,
    )
    hits = np.flatnonzero(labels == L.P21)
    if hits.size == 0:
        return None
    b = hits[0]
    seq = impact_sequence(
        trajectory, heights[b], 0.0, restitution=params.restitution, gravity=params.gravity, max_impacts=int(steps[b])
    )
    return seq.times[-1], seq.v_pre[-1]


def _describe(design, name, code, l, k, phase_index, fixed):
    nan = np.full(l, np.nan)
    if fixed is None:
        return OrbitInfo(name, code, l, k, phase_index, nan, nan, nan, nan, np.full(2, np.nan + 0j), math.nan, False)
    params = design.params
    t, v_pre = fixed
    start = design.trajectory.start_time
    shift = math.floor((t - start) / design.period) * design.period
    x, v_paddle, _ = design.trajectory.state(t - shift)
    v_post = bounce(params.restitution, v_pre, v_paddle)
    seq = impact_sequence(
        design.trajectory, x, v_post, t0=t - shift, restitution=params.restitution, gravity=params.gravity,
        max_impacts=l - 1, rest_interval=0.0,
    )
    times = np.concatenate([[t - shift], seq.times])
    positions = np.concatenate([[x], seq.positions])
    v_pres = np.concatenate([[v_pre], seq.v_pre])
    v_posts = np.concatenate([[v_post], seq.v_post])
    apex = positions + np.where(v_posts > 0, v_posts**2 / (2 * params.gravity), 0.0)
    times = start + np.mod(times - start, design.period)
    eigenvalues = np.linalg.eigvals(map_jacobian(design, t, v_pre, l)).astype(complex)
    modulus = float(np.max(np.abs(eigenvalues)))
    return OrbitInfo(name, code, l, k, phase_index, times, positions, v_pres, apex, eigenvalues, modulus, modulus < 1)


def orbit_catalogue(params=None, settings=None):
    """The seven orbits of the atlas's ``orbit`` dimension on the stabilizing trajectory for ``params``.

    Args:
        params: :class:`ModelParameters` (default: the reference).
        settings: :class:`SimulationSettings` (default: the reference): the rest interval and the
            orbit tolerance the fixed points are checked with.

    Returns:
        list of :class:`OrbitInfo` in the order of :data:`kernels.labels.ORBIT_NAMES`.

    >>> [o.name for o in orbit_catalogue()][:3]
    ['P11', 'P12A', 'P12B']
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
    check_instance("settings", settings, SimulationSettings, "a kernels.SimulationSettings")
    return _catalogue(params, settings)


@functools.lru_cache(maxsize=64)
def _catalogue(params, settings):
    design = StabilizingDesign(params)
    g = params.gravity
    half_period = design.period / 2
    fixed_points = {}
    for k in (1, 2, 3):
        # P1k: the paddle moves at k v1 on the impact piece; the ball arrives at -k g T.
        guess_t = (k - 1) * design.nominal_impact_velocity / params.impact_acceleration
        fixed_points[k] = find_fixed_point(design, guess_t, -k * g * half_period, 1, k)
    guess = _p21_guess(design, settings)
    p21 = find_fixed_point(design, *guess, 2, 1) if guess is not None else None
    catalogue = []
    for code, l, k, phase_index in CATALOGUE_ROWS:
        fixed = p21 if l == 2 else fixed_points[k]
        catalogue.append(_describe(design, L.LABEL_NAMES[code], code, l, k, phase_index, fixed))
    return catalogue
