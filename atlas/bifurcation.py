"""The vibrated ball's studies (MODEL.md section 10): the bifurcation diagram and the basins of a (Gamma, e) sweep.

* :func:`bifurcation_diagram` - impact phase and post-impact velocity against Gamma (or e) from many
  initial states (the numba kernel :func:`kernels.sinusoid.bifurcation_kernel`, threads over the
  parameter values), with the catalogue's branches found by Newton and matched by continuation
  (:func:`kernels.orbit_search.sweep_branches`) and their period doublings located by bisection.
* :func:`sweep_basins` - the basins of every (Gamma, e) slice on MODEL.md section 5's grid, labelled
  with the sweep's own orbit catalogue (one code = one branch in every slice), and their metrics.
* :func:`bifurcation_figure` / :func:`basins_figure` and :func:`write_bifurcation` / :func:`write_sweep`:
  the renderers (matplotlib, imported inside the functions).

Results first, renderers after (STYLE 17).  Units: Gamma is dimensionless (A omega^2 / g), phases
are fractions of the excitation period T, velocities m/s, heights m.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import math
import time
import tomllib
from pathlib import Path

import numpy as np

from ..kernels import labels as L
from ..kernels.errors import BasinAtlasError
from ..kernels.excitation import Harmonics, PiecewiseExcitation, excitation_from_mapping
from ..kernels.orbit_search import OrbitSearchError, catalogue_rows, flip_parameter, solve_orbit, sweep_branches
from ..kernels.params import GRAVITY, SimulationSettings, check_int, check_range
from ..kernels.piecewise import piecewise_impact_sequence_kernel
from ..kernels.sinusoid import bifurcation_kernel, harmonic_tile_kernel
from .basin_metrics import box_entropy, dense_labels, uncertain_fractions, uncertainty_exponent

__all__ = [
    "BIFURCATION_AXES",
    "BifurcationDiagram",
    "SweepBasins",
    "VibratedSpec",
    "parse_vibrated_spec",
    "basins_figure",
    "bifurcation_diagram",
    "bifurcation_figure",
    "sweep_basins",
    "sweep_figure_name",
    "write_bifurcation",
    "write_sweep",
]

log = logging.getLogger(__name__)

#: The parameters a bifurcation diagram may run along.
BIFURCATION_AXES = ("gamma", "restitution")
#: Branch overlays are computed on at most this many parameter values (Newton per value).
BRANCH_VALUES = 64


@dataclasses.dataclass(frozen=True)
class BifurcationDiagram:
    """Impacts after the transient, per parameter value and initial state, with the orbit branches.

    Attributes:
        axis: ``"gamma"`` or ``"restitution"``; ``values`` its values (P,).
        phase: (P, B, M) impact phases (t mod T) / T; ``velocity``: (P, B, M) post-impact velocities [m/s];
            NaN where a ball came to rest for good.
        heights: (B,) drop heights [m] of the initial states (at rest at t = 0).
        branch_values: (Q,) parameter values of the branch overlay; ``branches``: one dict per branch
            (``name``, ``l``, ``k``, ``phase`` (Q, l), ``velocity`` (Q, l), ``stable`` (Q,)).
        flips: ``(branch name, parameter value)`` of every period doubling found on a stable branch.
        seconds: wall time of the kernel run [s].
    """

    axis: str
    values: np.ndarray
    phase: np.ndarray
    velocity: np.ndarray
    heights: np.ndarray
    branch_values: np.ndarray
    branches: tuple
    flips: tuple
    seconds: float


#: Sections and keys of a vibrated-ball spec (``[excitation]``'s keys: kernels.excitation.EXCITATION_KEYS).
VIBRATED_SECTIONS = {
    "model": ("gravity", "restitution"),
    "simulation": ("max_impacts", "rest_interval", "height_limit", "orbit_tolerance", "classification"),
    "grid": ("nx", "nv", "x", "v"),
    # "excitation.frequency" is the atlas's axis only: at a fixed Gamma and e the impact phases do not
    # depend on f (time scales as 1/f), so the diagram is drawn at the [excitation] frequency.
    "sweep": ("excitation.gamma", "model.restitution", "excitation.frequency"),
}
#: Sections of the same spec that only ``basin-atlas build`` reads (an [excitation] atlas spec, pipeline.spec).
ATLAS_ONLY_SECTIONS = ("switch", "tiles", "cluster")


@dataclasses.dataclass(frozen=True)
class VibratedSpec:
    """A vibrated-ball spec: the excitation, e, the simulation settings, the basin grid and the (Gamma, e) sweep."""

    title: str
    excitation: object
    restitution: float
    settings: SimulationSettings
    nx: int
    nv: int
    gammas: tuple
    restitutions: tuple


def parse_vibrated_spec(text, source="<spec>"):
    """A :class:`VibratedSpec` from TOML ``text``; unknown sections or keys are refused, naming the valid ones.

    The five-line classical spec (``workflows/specs/vibrated.toml``)::

        title = "The classical vibrated ball"
        [excitation]
        kind = "sinusoid"
        gamma = 1.2
        frequency = 10.0
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise BasinAtlasError(f"{source} is not valid TOML: {error}") from None
    unknown = sorted(set(data) - {"title", "excitation", *VIBRATED_SECTIONS, *ATLAS_ONLY_SECTIONS})
    if unknown:
        raise BasinAtlasError(f"{source}: unknown section(s) or key(s) {unknown}; valid are "
                              f"{['title', 'excitation', *VIBRATED_SECTIONS]}")  # fmt: skip
    if "excitation" not in data:
        raise BasinAtlasError(f"{source} has no [excitation] section; a vibrated-ball spec needs one (kind, gamma, frequency)")
    for section, keys in VIBRATED_SECTIONS.items():
        extra = sorted(set(data.get(section, {})) - set(keys))
        if extra:
            raise BasinAtlasError(f"{source} [{section}] has unknown key(s) {extra}; valid keys are {list(keys)}")
    model = data.get("model", {})
    gravity = check_range("[model] gravity", model.get("gravity", GRAVITY), 0.0)
    restitution = check_range("[model] restitution", model.get("restitution", 0.8), 0.0, 1.0)
    excitation = excitation_from_mapping(data["excitation"], gravity, source=f"{source} [excitation]")
    settings = SimulationSettings(**{"classification": "model", **data.get("simulation", {})})
    grid = data.get("grid", {})
    # The atlas spec's form (x = { n = 256 }) or the short one (nx = 256); min and max are the atlas's own.
    sizes = {axis: (grid[axis].get("n", 128) if isinstance(grid.get(axis), dict) else grid.get(f"n{axis}", 128))
             for axis in ("x", "v")}
    nx = check_int("[grid] nx", sizes["x"], 2, 8192)
    nv = check_int("[grid] nv", sizes["v"], 2, 8192)
    sweep = data.get("sweep", {})
    gamma = getattr(excitation, "gamma", math.nan)
    gammas = tuple(check_range("[sweep] excitation.gamma", g, 0.0) for g in sweep.get("excitation.gamma", [gamma]))
    restitutions = tuple(check_range("[sweep] model.restitution", e, 0.0, 1.0)
                         for e in sweep.get("model.restitution", [restitution]))  # fmt: skip
    for name, values in (("excitation.gamma", gammas), ("model.restitution", restitutions)):
        if list(values) != sorted(set(values)):
            raise BasinAtlasError(f"{source} [sweep] {name}={list(values)!r} must be increasing, without repeats")
    title = data.get("title", "Vibrated-ball atlas")
    if not isinstance(title, str):
        raise BasinAtlasError(f"{source} title={title!r} must be a string")
    return VibratedSpec(title, excitation, restitution, settings, nx, nv, gammas, restitutions)


def _excitation_at(excitation, restitution, axis, value):
    if axis == "gamma":
        return excitation.replace(gamma=value), restitution
    return excitation, value


def _check_study(excitation, restitution, axis, values):
    if not isinstance(excitation, (Harmonics, PiecewiseExcitation)):
        raise BasinAtlasError(f"excitation={excitation!r} must be a kernels.excitation.Harmonics (a sinusoid or "
                              "harmonics) or a PiecewiseExcitation")  # fmt: skip
    if axis not in BIFURCATION_AXES:
        raise BasinAtlasError(f"axis={axis!r} is not a bifurcation axis; valid axes are {list(BIFURCATION_AXES)}")
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size < 2 or not np.all(np.isfinite(values)):
        raise BasinAtlasError(f"values must be at least two finite parameter values; got {values!r}")
    low, high = (0.0, None) if axis == "gamma" else (0.0, 1.0)
    for value in (values.min(), values.max()):
        check_range(axis, float(value), low, high)
    return values


def bifurcation_diagram(excitation, restitution, *, axis="gamma", values, states=100, transient=200, recorded=16,
                        rest_interval=1e-3, branches=True, l_max=2, k_max=4, workers=2):  # fmt: skip
    """The bifurcation diagram of ``excitation`` along ``axis`` (module docstring).

    Args:
        excitation: :class:`kernels.excitation.Harmonics`; along ``"gamma"`` every amplitude is scaled
            so that its Gamma is the value (the frequency stays).
        restitution: e in (0, 1) (the value along ``"gamma"``; ignored along ``"restitution"``).
        values: parameter values (at least two).
        states: initial states, balls at rest at t = 0 at heights spread over (A, A + g (k_max T)^2 / 2].
        transient, recorded: impacts dropped, then impacts kept per ball.
        workers: threads (the kernel releases the GIL).

    >>> from basin_atlas.kernels.excitation import sinusoid
    >>> d = bifurcation_diagram(sinusoid(gamma=1.2, frequency=10.0), 0.5, values=[1.2, 1.3], states=2, branches=False)
    >>> d.phase.shape
    (2, 2, 16)
    """
    values = _check_study(excitation, restitution, axis, values)
    states = check_int("states", states, 1, 100_000)
    transient = check_int("transient", transient, 0, 1_000_000)
    recorded = check_int("recorded", recorded, 1, 10_000)
    workers = check_int("workers", workers, 1, 256)
    if axis == "gamma":
        restitution = check_range("restitution", restitution, 0.0, 1.0)
    top = excitation.gravity * (k_max * excitation.period) ** 2 / 2
    heights = excitation.max_position + np.linspace(0.02, 1.0, states) * top
    slices = [_excitation_at(excitation, restitution, axis, float(v)) for v in values]
    if isinstance(excitation, PiecewiseExcitation):
        phase, velocity, seconds = _piecewise_diagram(slices, heights, transient, recorded, rest_interval, workers)
    else:
        phase, velocity, seconds = _harmonic_diagram(excitation, slices, heights, transient, recorded, rest_interval,
                                                     workers)  # fmt: skip
    log.info("bifurcation diagram%s: %d values x %d states x %d impacts in %.2f s",
             " (pieces)" if isinstance(excitation, PiecewiseExcitation) else "", values.size, states,
             transient + recorded, seconds)  # fmt: skip
    branch_values, branch_list, flips = np.empty(0), (), ()
    if branches:
        branch_values, branch_list, flips = _branches(excitation, restitution, axis, values, l_max, k_max)
    return BifurcationDiagram(axis, values, phase, velocity, heights, branch_values, branch_list, flips, seconds)


def _harmonic_diagram(excitation, slices, heights, transient, recorded, rest_interval, workers):
    """(phase, velocity, seconds) of the harmonic paddle's diagram: every slice's states on ``workers`` threads."""
    values_size, states = len(slices), heights.size
    scales = np.array([s[0].amplitudes[0] / excitation.amplitudes[0] for s in slices])
    restitutions = np.array([s[1] for s in slices], dtype=float)
    width = max(1, max(s[0].release_times.size for s in slices))
    releases = np.zeros((values_size, width))
    counts = np.zeros(values_size, dtype=np.int64)
    for p, (slice_excitation, _) in enumerate(slices):
        counts[p] = slice_excitation.release_times.size
        releases[p, : counts[p]] = slice_excitation.release_times
    phase = np.empty((values_size, states, recorded))
    velocity = np.empty_like(phase)
    chunks = np.array_split(np.arange(values_size), min(workers, values_size))

    def run(index):
        bifurcation_kernel(excitation.table, scales[index], restitutions[index], releases[index], counts[index],
                           excitation.period, excitation.gravity, rest_interval, heights, transient, recorded,
                           phase[index[0]:index[-1] + 1], velocity[index[0]:index[-1] + 1])  # fmt: skip

    # Compile once before the clock starts (the cache makes later runs start at once).
    bifurcation_kernel(excitation.table, scales[:1], restitutions[:1], releases[:1], counts[:1], excitation.period,
                       excitation.gravity, rest_interval, heights[:1], 0, 1, phase[:1, :1, :1].copy(),
                       velocity[:1, :1, :1].copy())  # fmt: skip
    start = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(len(chunks)) as pool:
        list(pool.map(run, chunks))
    return phase, velocity, time.perf_counter() - start


def _piecewise_diagram(slices, heights, transient, recorded, rest_interval, workers):
    """Phases and v+ [m/s] of impacts ``transient + 1 ...`` per (slice, height) over explicit pieces.

    Each ball runs ``kernels.piecewise.piecewise_impact_sequence_kernel`` (exact piece roots, MODEL.md 3's
    ride and release); a ball that rests for good has NaN after its last impact. Returns (phase, velocity, s).
    """
    total = transient + recorded
    phase = np.full((len(slices), heights.size, recorded), np.nan)
    velocity = np.full_like(phase, np.nan)

    def run(p):
        pieces, e = slices[p]
        paddle, period, g = pieces.kernel_args(), pieces.period, pieces.gravity
        times, v_pre, v_post = np.empty(total), np.empty(total), np.empty(total)
        for b, height in enumerate(heights):
            count = piecewise_impact_sequence_kernel(paddle, g, e, 0.0, float(height), 0.0, rest_interval, times, v_pre,
                                                     v_post)  # fmt: skip
            kept = slice(transient, count)
            if count > transient:
                recorded_phase = times[kept] / period
                phase[p, b, : count - transient] = recorded_phase - np.floor(recorded_phase)
                velocity[p, b, : count - transient] = v_post[kept]

    run(0)  # compile before the clock starts
    start = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(min(workers, len(slices))) as pool:
        list(pool.map(run, range(len(slices))))
    return phase, velocity, time.perf_counter() - start


def _branches(excitation, restitution, axis, values, l_max, k_max):
    """Branch overlay on up to :data:`BRANCH_VALUES` values, and every flip of a stable branch located exactly."""
    branch_values = np.linspace(values.min(), values.max(), min(BRANCH_VALUES, values.size))
    slices = [_excitation_at(excitation, restitution, axis, float(v)) for v in branch_values]
    found = sweep_branches(slices, l_max=l_max, k_max=k_max)
    overlay, flips = [], []
    for number, branch in enumerate(found):
        l = branch.l
        phase = np.full((branch_values.size, l), np.nan)
        velocity = np.full((branch_values.size, l), np.nan)
        stable = np.zeros(branch_values.size, dtype=bool)
        for q, orbit in enumerate(branch.orbits):
            if orbit is None:
                continue
            period = slices[q][0].period
            phase[q] = np.mod(orbit.impact_times / period, 1.0)
            velocity[q] = orbit.v_post
            stable[q] = orbit.stable
        name = branch.names[0].rstrip("ABCDEFGHIJKLMNOP") if branch.names else f"P{l}{branch.k} (unstable #{number})"
        overlay.append(dict(name=name, l=l, k=branch.k, phase=phase, velocity=velocity, stable=stable))
        for q in range(branch_values.size - 1):
            a, b = branch.orbits[q], branch.orbits[q + 1]
            if a is None or b is None or not a.stable or a.flip <= 0 or b.flip > 0:
                continue
            try:
                value = flip_parameter(lambda v: _excitation_at(excitation, restitution, axis, v)[0], restitution, a,
                                       float(branch_values[q]), float(branch_values[q + 1])) if axis == "gamma" else \
                    _flip_in_restitution(excitation, a, float(branch_values[q]), float(branch_values[q + 1]))  # fmt: skip
            except OrbitSearchError as error:
                log.info("flip of %s between %r and %r not located: %s", name, branch_values[q], branch_values[q + 1], error)
                continue
            flips.append((name, value))
    return branch_values, tuple(overlay), tuple(flips)


def _flip_in_restitution(excitation, orbit, low, high):
    """The restitution in [low, high] where ``orbit``'s branch flips, by bisection on p(-1) with Newton."""
    def flip(value, guess):
        return solve_orbit(excitation, value, guess.l, guess.k, guess.impact_times[0], guess.v_post[0])

    a, b, guess = low, high, orbit
    while b - a > 1e-12:
        mid = 0.5 * (a + b)
        trial = flip(mid, guess)
        if trial.flip > 0:
            a, guess = mid, trial
        else:
            b = mid
    return 0.5 * (a + b)


@dataclasses.dataclass(frozen=True)
class SweepBasins:
    """Labels and steps of every (Gamma, e) slice with the sweep's own catalogue, and per-slice metrics.

    Attributes:
        gamma, restitution: the sweep's values; ``x`` [m], ``v`` [m/s] the grid.
        label: (G, E, nx, nv) int8 codes (MODEL.md 4 for -1, 0, 8, 9, 10; the catalogue's otherwise);
            ``steps``: the same shape, int16.
        orbits: ``{code: name}`` of the catalogue; ``branches``: the :class:`kernels.orbit_search.Branch` list.
        fractions: ``{(gamma index, e index): {name: fraction of R}}``; ``entropy``: (G, E, 2) S_b, S_bb;
            ``uncertainty_exponent``: (G, E) alpha.
    """

    gamma: np.ndarray
    restitution: np.ndarray
    x: np.ndarray
    v: np.ndarray
    label: np.ndarray
    steps: np.ndarray
    orbits: dict
    branches: list
    fractions: dict
    entropy: np.ndarray
    uncertainty_exponent: np.ndarray


def _path(n_gamma, n_e):
    """A path through the (Gamma, e) grid in which consecutive slices are neighbours (boustrophedon)."""
    path = []
    for j in range(n_e):
        order = range(n_gamma) if j % 2 == 0 else range(n_gamma - 1, -1, -1)
        path.extend((i, j) for i in order)
    return path


def outcome_names(orbits):
    """Name of every code an atlas of the sweep may hold: the catalogue's and MODEL.md 4's non-orbit codes."""
    names = {code: L.LABEL_NAMES[code] for code in (L.OUTSIDE, L.UNRESOLVED, L.OTHER, L.REST, L.TOO_HIGH)}
    names.update(orbits)
    return names


def sweep_basins(excitation, gammas, restitutions, *, nx=128, nv=128, settings=None, l_max=2, k_max=4, workers=2):
    """Basins of every (Gamma, e) slice, labelled with the sweep's continued catalogue (module docstring).

    The grid is MODEL.md section 5's, with the paddle's position x_p(0) as its floor: x in
    [x_p(0), h_max], |v| <= sqrt(2 g (h_max - x_p(0))); states at t = 0.
    """
    if not isinstance(excitation, Harmonics):
        raise BasinAtlasError(f"excitation={excitation!r}: the eager basin study takes a sinusoid or harmonics; "
                              "build the atlas of explicit pieces with basin-atlas build")  # fmt: skip
    settings = settings if settings is not None else SimulationSettings()
    gammas = np.asarray(gammas, dtype=float)
    restitutions = np.asarray(restitutions, dtype=float)
    for value in gammas:
        check_range("gamma", float(value), 0.0)
    for value in restitutions:
        check_range("restitution", float(value), 0.0, 1.0)
    nx = check_int("nx", nx, 2, 8192)
    nv = check_int("nv", nv, 2, 8192)
    path = _path(gammas.size, restitutions.size)
    slices = [(excitation.replace(gamma=float(gammas[i])), float(restitutions[j])) for i, j in path]
    branches = sweep_branches(slices, l_max=l_max, k_max=k_max)
    orbits = {code: name for branch in branches for code, name in zip(branch.codes, branch.names)}
    g = excitation.gravity
    floor = min(float(e.state(0.0)[0]) for e, _ in slices)  # the lowest paddle position at t = 0
    h_max = settings.height_limit
    label = np.empty((gammas.size, restitutions.size, nx, nv), dtype=np.int8)
    steps = np.empty(label.shape, dtype=np.int16)
    v_max = math.sqrt(2 * g * (h_max - floor))
    x = np.linspace(floor, h_max, nx)
    v = np.linspace(-v_max, v_max, nv)

    def run(position):
        (i, j), (slice_excitation, e) = path[position], slices[position]
        harmonic_tile_kernel(x, v, slice_excitation.kernel_args(), settings.kernel_args(), g, e,
                             catalogue_rows(branches, position), label[i, j], steps[i, j])  # fmt: skip

    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        list(pool.map(run, range(len(path))))
    names = outcome_names(orbits)
    fractions, entropy = {}, np.full((gammas.size, restitutions.size, 2), np.nan)
    exponent = np.full((gammas.size, restitutions.size), np.nan)
    for i, j in path:
        labels = label[i, j]
        inside = labels != L.OUTSIDE
        total = int(inside.sum())
        codes, counts = np.unique(labels[inside], return_counts=True)
        fractions[(i, j)] = {names.get(int(c), str(int(c))): n / total for c, n in zip(codes, counts)} if total else {}
        _, _, s_b, s_bb = box_entropy(dense_labels(labels))
        entropy[i, j] = (s_b, s_bb)
        exponent[i, j] = uncertainty_exponent(uncertain_fractions(labels)[1])
    return SweepBasins(gammas, restitutions, x, v, label, steps, orbits, branches, fractions, entropy, exponent)


# ---------------------------------------------------------------------------------------------- renderers
def bifurcation_figure(diagram, variable="phase"):
    """A pyplot-free matplotlib Figure of ``diagram``: the impacts as points, branches stable solid, unstable dashed,
    period doublings marked."""
    from matplotlib.figure import Figure

    if variable not in ("phase", "velocity"):
        raise BasinAtlasError(f"variable={variable!r} is not valid; give 'phase' or 'velocity'")
    figure = Figure(figsize=(10, 6), dpi=120)
    ax = figure.add_subplot()
    data = diagram.phase if variable == "phase" else diagram.velocity
    xs = np.broadcast_to(diagram.values[:, None, None], data.shape)
    ax.plot(xs.ravel(), data.ravel(), ",", color="0.25", alpha=0.35, rasterized=True)
    colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]
    for number, branch in enumerate(diagram.branches):
        colour = colours[number % len(colours)]
        values = branch[variable]
        for j in range(branch["l"]):
            series = values[:, j].copy()
            if variable == "phase":  # no line across the wrap from phase 1 to 0
                wraps = np.abs(np.diff(series)) > 0.5
                series[1:][wraps] = np.nan
            for stable, style in ((True, "-"), (False, "--")):
                y = np.where(branch["stable"] == stable, series, np.nan)
                ax.plot(diagram.branch_values, y, style, color=colour, lw=1.4,
                        label=branch["name"] if (j == 0 and stable and branch["stable"].any()) else None)  # fmt: skip
    for number, (name, value) in enumerate(sorted(diagram.flips, key=lambda flip: flip[1])):
        ax.axvline(value, color="k", lw=0.8, ls=":")
        ax.plot([value], [1.0 - 0.06 * (number % 5)], "kv", ms=4, transform=ax.get_xaxis_transform())
        ax.annotate(f"PD {name} {value:.9f}", (value, 1.0 - 0.06 * (number % 5)), xycoords=("data", "axes fraction"),
                    fontsize=7, ha="left", va="top", xytext=(3, 0), textcoords="offset points")  # fmt: skip
    ax.set_xlabel("Γ = A ω² / g" if diagram.axis == "gamma" else "restitution e")
    ax.set_ylabel("impact phase (t mod T) / T" if variable == "phase" else "post-impact velocity v⁺ [m/s]")
    ax.set_title("Bifurcation diagram (points: impacts after the transient; solid: stable, dashed: unstable)")
    if any(b["stable"].any() for b in diagram.branches):
        ax.legend(loc="lower right", fontsize=8)
    return figure


def basins_figure(basins, gamma_index, restitution_index):
    """A pyplot-free Figure of one slice of :class:`SweepBasins`, a colour per outcome, named in the legend."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    labels = basins.label[gamma_index, restitution_index]
    names = outcome_names(basins.orbits)
    codes = sorted(int(c) for c in np.unique(labels))
    palette = ["#ffffff", "#7f7f7f", "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
               "#bcbd22", "#17becf", "#000000"]  # fmt: skip
    colour = {code: palette[0] if code == L.OUTSIDE else palette[1 + n % (len(palette) - 1)] for n, code in enumerate(codes)}
    index = np.searchsorted(codes, labels)
    figure = Figure(figsize=(7, 6), dpi=110)
    ax = figure.add_subplot()
    ax.imshow(index.T, origin="lower", aspect="auto", interpolation="nearest",
              extent=(basins.x[0], basins.x[-1], basins.v[0], basins.v[-1]),
              cmap=ListedColormap([colour[c] for c in codes]), vmin=-0.5, vmax=len(codes) - 0.5)  # fmt: skip
    ax.legend(handles=[Patch(color=colour[c], label=names.get(c, str(c))) for c in codes if c != L.OUTSIDE],
              fontsize=8, loc="upper right")  # fmt: skip
    ax.set_xlabel("x [m] at t = 0")
    ax.set_ylabel("v [m/s] at t = 0")
    ax.set_title(f"Γ = {basins.gamma[gamma_index]:.4g}, e = {basins.restitution[restitution_index]:.4g}")
    return figure


def write_bifurcation(diagram, out, variable="phase"):
    """Write ``bifurcation.png``, ``bifurcation.npz`` (every array) and ``branches.md`` (flips) into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bifurcation_figure(diagram, variable).savefig(out / "bifurcation.png")
    np.savez_compressed(out / "bifurcation.npz", values=diagram.values, phase=diagram.phase, velocity=diagram.velocity,
                        heights=diagram.heights, branch_values=diagram.branch_values)  # fmt: skip
    lines = [f"# Bifurcation diagram along {diagram.axis}", "",
             f"{diagram.values.size} values x {diagram.heights.size} initial states, "
             f"{diagram.phase.shape[2]} impacts kept per ball; kernel time {diagram.seconds:.2f} s.", "",
             "| branch | l | k | stable at | period doubling at |", "|---|---|---|---|---|"]  # fmt: skip
    for branch in diagram.branches:
        stable = diagram.branch_values[branch["stable"]]
        where = f"{stable.min():.6g} .. {stable.max():.6g}" if stable.size else "nowhere"
        flips = ", ".join(f"{v:.12f}" for n, v in diagram.flips if n == branch["name"]) or "-"
        lines.append(f"| {branch['name']} | {branch['l']} | {branch['k']} | {where} | {flips} |")
    (out / "branches.md").write_text("\n".join(lines) + "\n")
    return out


def sweep_figure_name(basins, gamma_index, restitution_index) -> str:
    """The file name :func:`write_sweep` gives the figure of one (Gamma, e) slice, e.g. ``basins_gamma2.5_e0.8.png``."""
    return f"basins_gamma{basins.gamma[gamma_index]:.4g}_e{basins.restitution[restitution_index]:.4g}.png"


def write_sweep(basins, out):
    """Write ``basins.npz``, ``metrics.csv`` (a row per slice and outcome) and a figure per slice into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "basins.npz", gamma=basins.gamma, restitution=basins.restitution, x=basins.x, v=basins.v,
                        label=basins.label, steps=basins.steps)  # fmt: skip
    rows = ["gamma,restitution,outcome,fraction,basin_entropy,boundary_basin_entropy,uncertainty_exponent"]
    for (i, j), fractions in sorted(basins.fractions.items()):
        s_b, s_bb = basins.entropy[i, j]
        for name, fraction in fractions.items():
            numbers = (basins.gamma[i], basins.restitution[j], fraction, s_b, s_bb, basins.uncertainty_exponent[i, j])
            gamma, e, fraction, s_b, s_bb, alpha = (repr(float(n)) for n in numbers)
            rows.append(f"{gamma},{e},{name},{fraction},{s_b},{s_bb},{alpha}")
        basins_figure(basins, i, j).savefig(out / sweep_figure_name(basins, i, j))
    (out / "metrics.csv").write_text("\n".join(rows) + "\n")
    lines = ["# Orbits of the sweep (one code = one branch, matched by continuation)", "",
             "| code | name | l | k | stable in slices (Gamma, e) |", "|---|---|---|---|---|"]  # fmt: skip
    path = _path(basins.gamma.size, basins.restitution.size)
    for branch in basins.branches:
        where = [f"({basins.gamma[path[q][0]]:.4g}, {basins.restitution[path[q][1]]:.4g})"
                 for q, o in enumerate(branch.orbits) if o is not None and o.stable]  # fmt: skip
        for code, name in zip(branch.codes, branch.names):
            lines.append(f"| {code} | {name} | {branch.l} | {branch.k} | {' '.join(where)} |")
    (out / "orbits.md").write_text("\n".join(lines) + "\n")
    return out
