"""Figures of the studies: reliability (thesis Fig. 3.9), planned runs (Fig. 3.14), patterns, and the
chaos attractor (Figs. 3.10-3.13 and the Lyapunov exponent against a_c).

Each function draws one figure from the numbers it is given (a study's result) and returns it; saving is
the writer's job (:func:`atlas.report.write_result`, which names these functions through
:class:`atlas.results.FigureFile`). Figures are built with :class:`matplotlib.figure.Figure`, not pyplot: no
backend is selected and no global figure registry is touched, so importing this module leaves the user's
backend alone, and headless cluster nodes can draw (``savefig`` needs no display). They are
:func:`atlas.plots.inline_figure` objects, so a notebook cell that ends in one shows its image.
"""

import math

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..kernels.chaos import stability_limit
from ..kernels.labels import LABEL_NAMES, ORBIT_FAMILIES, P13_UNION, P13_UNION_NAME
from .metrics import CORE_ORBITS, metrics_dims, swept_dims
from .planner import PATTERN_ORBITS, replay
from .plots import LABEL_COLOURS, basin_figure, inline_figure

#: Label name -> colour: each code's colour from :data:`atlas.plots.LABEL_COLOURS` (the one table of a colour per
#: label code, so a code has the same colour in every figure and basin map), and the P13 union in its first
#: phase's colour, as an orbit family takes its first orbit's (where both are drawn, the union's line is dashed).
_NAME_COLOURS = {**{LABEL_NAMES[code]: colour for code, colour in LABEL_COLOURS.items()},
                 P13_UNION_NAME: LABEL_COLOURS[P13_UNION[0]]}
#: One colour per pattern orbit (:data:`PATTERN_ORBITS`).
ORBIT_COLOURS = {name: _NAME_COLOURS[name] for name in PATTERN_ORBITS}
#: Grey, for a line that names no label (a ball that never switched).
OTHER_COLOUR = "#7f7f7f"
#: One colour per orbit family (kernels.labels.ORBIT_FAMILIES): its first orbit's.
FAMILY_COLOURS = {family: LABEL_COLOURS[codes[0]] for family, codes in ORBIT_FAMILIES.items()}


def reliability_figure(study, noise=0.0) -> Figure:
    """Reliability and mean switching time per orbit and method at measurement noise ``noise`` [m, m/s]
    (like thesis Fig. 3.9); ``study`` is a :class:`atlas.evaluation.ReliabilityStudy`."""
    orbits, methods = study.orbits, study.methods
    fig = inline_figure(figsize=(3.0 * len(orbits), 5.5))
    axes = fig.subplots(2, len(orbits), sharey="row", squeeze=False)
    positions = np.arange(len(methods))
    for col, orbit in enumerate(orbits):
        rows = [study.row(orbit, m, noise) for m in methods]
        axes[0, col].bar(positions, [r.reliability for r in rows], color="#4c72b0")
        axes[1, col].bar(positions, [r.mean_switch_time for r in rows], color="#dd8452")
        axes[0, col].set_title(orbit)
        for ax in axes[:, col]:
            ax.set_xticks(positions, [m.upper() for m in methods], rotation=45)
    axes[0, 0].set_ylabel("reliability")
    axes[0, 0].set_ylim(0, 1.05)
    axes[1, 0].set_ylabel("mean switching time [s]")
    fig.suptitle(f"Single-ball reliability, {study.trials} trials, noise sigma = {noise:g} (m, m/s)")
    fig.tight_layout()
    return fig


def timeline_figure(result, *, after=4.0, window=6.0, samples_per_second=400) -> Figure:
    """Ball heights and the paddle over time, each ball coloured by the orbit it reached (like Fig. 3.14).

    Three panels: the whole run, the separation after chaos starts, and the final switch.
    """
    last = result.attempts[-1].switch_time if result.attempts else result.chaos_start + result.give_up
    end = last + after
    times = np.linspace(0.0, end, int(end * samples_per_second) + 2)
    heights, paddle = replay(result, times)
    windows = [(0.0, end, "whole run"),
               (max(0.0, result.chaos_start - 1.0), result.chaos_start + window, "chaos starts: the balls separate"),
               (max(0.0, last - window), end, "the switch")]  # fmt: skip
    fig = inline_figure(figsize=(11, 9))
    axes = fig.subplots(3, 1)
    for ax, (lo, hi, title) in zip(axes, windows):
        shown = (times >= lo) & (times <= hi)
        ax.plot(times[shown], paddle[shown], color="black", lw=0.8, label="paddle")
        for b in range(heights.shape[0]):
            name = result.balls[b].verified if result.balls else "no switch"
            ax.plot(times[shown], heights[b, shown], color=_NAME_COLOURS.get(name, OTHER_COLOUR), lw=0.9,
                    label=f"ball {b + 1}: {name}")  # fmt: skip
        ax.axvline(result.chaos_start, color="grey", ls=":", lw=1)
        for attempt in result.attempts:
            ax.axvline(attempt.switch_time, color="green" if attempt.success else "red", ls="--", lw=1)
        ax.set_xlim(lo, hi)
        ax.set_ylabel("height [m]")
        ax.set_title(title, fontsize=9)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper left", fontsize=8, ncol=5)
    outcome = "reached" if result.success else "not reached"
    fig.suptitle(f"Pattern {','.join(result.pattern)} with {result.method.upper()}: {outcome} "
                 f"(chaos from {result.chaos_start:.2f} s; {len(result.attempts)} switch(es), dashed: green ok, red failed)")  # fmt: skip
    fig.tight_layout()
    return fig


def patterns_figure(study) -> Figure:
    """Heatmaps of success rate and median time to pattern for every multiset (rows grouped by ball count);
    ``study`` is a :class:`atlas.patterns.PatternStudy`."""
    rows = study.rows
    labels = [",".join(r.pattern) for r in rows]
    success = np.array([[r.success_rate] for r in rows])
    median = np.array([[r.median_time if np.isfinite(r.median_time) else np.nan] for r in rows])
    fig = inline_figure(figsize=(9, max(6, 0.16 * len(rows))), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    im0 = axes[0].imshow(success, aspect="auto", cmap="viridis", vmin=0, vmax=1)
    im1 = axes[1].imshow(median, aspect="auto", cmap="magma_r", vmin=0, vmax=study.give_up)
    axes[0].set_yticks(np.arange(len(labels)), labels, fontsize=6)
    axes[0].set_xticks([0], ["success rate"])
    axes[1].set_xticks([0], ["median time to pattern [s]"])
    fig.colorbar(im0, ax=axes[0], location="top", shrink=0.8)
    fig.colorbar(im1, ax=axes[1], location="top", shrink=0.8)
    fig.suptitle(f"All {len(rows)} patterns of 1-4 balls, method {study.method.upper()}, {study.seeds} seeds, "
                 f"within {study.give_up:g} s (blank: never reached)")  # fmt: skip
    return fig


# ------------------------------------------------------------------------------ the chaos attractor


def _scatter(axes, position, velocity, **options) -> None:
    """Bottom-point states (x [m], v [m/s]) as tiny rasterized dots (100,000 points stay light)."""
    axes.scatter(position, velocity, s=0.2, linewidths=0, rasterized=True, **options)
    axes.set_xlabel("ball position x [m]")
    axes.set_ylabel("ball velocity v [m/s]")


def strange_attractor_figure(tags, samples) -> Figure:
    """The strange attractor at the chaos bottom points, one panel per parameter set (thesis Fig. 3.12).

    Args:
        tags: a short name per panel, e.g. ``"A0.03"``.
        samples: a :class:`kernels.BottomPointStates` per panel.
    """
    figure = inline_figure(figsize=(5 * len(tags), 4.5), layout="constrained")
    axes_row = figure.subplots(1, len(tags), squeeze=False, sharey=True)
    for axes, tag, states in zip(axes_row[0], tags, samples):
        _scatter(axes, states.position, states.velocity, color="black")
        axes.set_title(f"{tag}: {states.position.size:,} bottom points")
    figure.suptitle("Strange attractor of the chaos stroke at its bottom points (thesis Fig. 3.12)")
    return figure


def attractor_over_basins_figure(basin, states, *, stroke, chaos_acceleration) -> Figure:
    """The attractor's bottom points over each orbit's basin (thesis Fig. 3.13).

    Args:
        basin: the 2-D (x, v) label slice at the chaos bottom phase (see :func:`atlas.plots.plot_basins`).
        states: the attractor's :class:`kernels.BottomPointStates`.
        stroke, chaos_acceleration: A [m] and a_c [m/s^2], for the title.
    """
    figure = basin_figure(basin, layout="panels",
                         title=f"Attractor over the basins, A = {stroke:g} m, "
                               f"a_c = {chaos_acceleration:g} m/s² (thesis Fig. 3.13)")
    for axes in figure.axes:
        _scatter(axes, states.position, states.velocity, color="black", alpha=0.5)
        axes.set_xlim(float(basin.x[0]), float(basin.x[-1]))
        axes.set_ylim(float(basin.v[0]), float(basin.v[-1]))
    return figure


def sensitivity_figure(result, *, separation_distance) -> Figure:
    """Heights of two runs 1e-5 m apart at impact 0 (thesis Fig. 3.10).

    Args:
        result: the dict of :func:`atlas.attractor.sensitivity_runs`.
        separation_distance: the height difference [m] at which the runs count as apart.
    """
    figure = inline_figure(figsize=(10, 4.5), layout="constrained")
    axes = figure.subplots()
    axes.plot(result["time"], result["height_a"], label="run A", color="tab:blue")
    axes.plot(result["time"], result["height_b"], label="run B: 1e-5 m higher at impact 0", color="tab:red",
              linestyle="--")
    if result["separation_time"] is not None:
        axes.axvline(result["separation_time"], color="grey", linewidth=0.8)
        axes.annotate(f"> {separation_distance * 100:g} cm apart after impact {result['separation_impact']}",
                      (result["separation_time"], axes.get_ylim()[1]), ha="left", va="top", fontsize=9)
    axes.set_xlabel("time since impact 0 [s]")
    axes.set_ylabel("ball height x [m]")
    axes.set_title(f"Sensitive dependence on initial conditions, A = {result['stroke']:g} m, "
                   f"a_c = {result['chaos_acceleration']:g} m/s² (thesis Fig. 3.10)")
    axes.legend(loc="upper right")
    return figure


def onset_figure(factors, samples, stroke) -> Figure:
    """Bottom-point states and their height histograms for each a_c (thesis Fig. 3.11).

    Args:
        factors: chaos accelerations a_c in units of g, one per column.
        samples: a :class:`kernels.BottomPointStates` per column.
        stroke: A [m].
    """
    figure = inline_figure(figsize=(3.2 * len(factors), 6.5), layout="constrained")
    axes_grid = figure.subplots(2, len(factors), squeeze=False)
    top = max(float(states.position.max()) for states in samples)
    slowest = min(float(states.velocity.min()) for states in samples)
    fastest = max(float(states.velocity.max()) for states in samples)
    for column, (factor, states) in enumerate(zip(factors, samples)):
        _scatter(axes_grid[0, column], states.position, states.velocity, color="black")
        distinct = np.unique(np.round(np.stack([states.position, states.velocity]), 6), axis=1)
        if distinct.shape[1] <= 100:  # a periodic motion: a few points, drawn large enough to see
            axes_grid[0, column].scatter(*distinct, s=12, color="black")
        axes_grid[0, column].set_xlim(-stroke - 0.01, top + 0.05)
        axes_grid[0, column].set_ylim(slowest - 0.2, fastest + 0.2)
        axes_grid[0, column].set_title(f"a_c = {factor:g} g" + (" (at rest)" if states.resting.all() else ""))
        axes_grid[1, column].hist(states.position, bins=60, range=(-stroke, top), color="tab:blue")
        axes_grid[1, column].set_xlabel("ball position x [m]")
        axes_grid[1, column].set_ylabel("bottom points")
    figure.suptitle(f"Onset of chaos: bottom-point states and their height histograms, A = {stroke:g} m "
                    "(thesis Fig. 3.11)")
    return figure


def lyapunov_figure(rows, restitution) -> Figure:
    """The largest Lyapunov exponent of the chaos impact map against a_c / g.

    Args:
        rows: the rows of :func:`atlas.attractor.lyapunov_sweep`.
        restitution: e, for the ln e line and the P1 stability limit (4.17).
    """
    factors = np.array([row["a_c / g"] for row in rows])
    largest = np.array([row["largest [1/impact]"] for row in rows])
    low = np.array([row["largest min"] for row in rows])
    high = np.array([row["largest max"] for row in rows])
    finite = np.isfinite(largest)
    figure = inline_figure(figsize=(8, 4.5), layout="constrained")
    axes = figure.subplots()
    axes.errorbar(factors[finite], largest[finite], yerr=[largest[finite] - low[finite], high[finite] - largest[finite]],
                  fmt="o-", markersize=3, capsize=2, label="largest exponent (mean, min-max over balls)")
    absorbed = ~finite
    if absorbed.any():
        axes.plot(factors[absorbed], np.full(absorbed.sum(), math.log(restitution) - 0.1), "kv",
                  label="every ball absorbed: at rest or in a sticking cycle (−inf)")
    axes.axhline(0.0, color="grey", linewidth=0.8)
    axes.axhline(math.log(restitution), color="tab:green", linestyle=":", label=f"ln e = {math.log(restitution):.3f}")
    flip = stability_limit(restitution, gravity=1.0)  # in units of g
    axes.axvline(flip, color="tab:red", linestyle=":", label=f"P1 orbit loses stability, a_c = {flip:.3f} g (4.17)")
    axes.set_xlabel("chaos paddle acceleration a_c / g [1]")
    axes.set_ylabel("largest Lyapunov exponent [1/impact]")
    axes.set_title("Largest Lyapunov exponent of the chaos impact map")
    axes.legend(loc="lower right", fontsize=8)
    return figure




# ------------------------------------------------------------------------------ basin metrics over a sweep

#: Colours of the metrics' orbits (:data:`atlas.metrics.CORE_ORBITS`): each label code's, the P13 union its first
#: phase's.
METRIC_ORBIT_COLOURS = {orbit: _NAME_COLOURS[orbit] for orbit in CORE_ORBITS}


def basin_continuation_figure(metrics, *, radius=2) -> Figure:
    """Continuation of basins over a sweep: one column per swept axis (parameters and phase).

    Rows: each orbit's basin fraction, its robust-core fraction at ``radius``, and the boundary basin entropy
    S_bb (with Daza's ln 2 threshold) against the axis; lines per orbit (the P13 union dashed). Where the atlas
    sweeps several axes, each column holds the others at their first value (named in the column's title).

    Args:
        metrics: the Dataset of :func:`atlas.metrics.atlas_metrics`.
        radius: the robust-core radius r shown, one of :data:`atlas.metrics.RADII`.
    """
    selection = metrics_dims(metrics)  # the thesis's, or an [excitation] atlas's (MODEL.md 10)
    dims = swept_dims(metrics) or [selection[-1]]
    figure = inline_figure(figsize=(4.5 * len(dims), 9.5), layout="constrained")
    axes_grid = figure.subplots(3, len(dims), squeeze=False, sharey="row")
    for column, dim in enumerate(dims):
        held = {other: 0 for other in selection if other != dim}
        line = metrics.isel(held)
        values = line[dim].values
        for orbit in (str(name) for name in metrics["orbit"].values):
            style = dict(color=METRIC_ORBIT_COLOURS.get(orbit, OTHER_COLOUR), marker="o", markersize=3,
                         linestyle="--" if orbit == P13_UNION_NAME else "-", label=orbit)
            axes_grid[0, column].plot(values, line.fraction.sel(outcome=orbit).values, **style)
            axes_grid[1, column].plot(values, line.robust_core_fraction.sel(orbit=orbit, radius=radius).values, **style)
        for partition, style in (("outcomes", "-"), ("p13_union", "--")):
            if partition not in metrics["partition"].values:
                continue
            axes_grid[2, column].plot(values, line.boundary_basin_entropy.sel(partition=partition).values, color="black",
                                      linestyle=style, marker="o", markersize=3,
                                      label="S_bb" + (" (P13 merged)" if partition == "p13_union" else ""))
        axes_grid[2, column].axhline(math.log(2.0), color="tab:red", linestyle=":", label="ln 2 (fractal if above)")
        others = [f"{other}={float(metrics[other].values[0]):g}" for other in swept_dims(metrics) if other != dim]
        axes_grid[0, column].set_title(dim + (f" ({', '.join(others)})" if others else ""), fontsize=9)
        units = metrics[dim].attrs.get("units", "")
        axes_grid[2, column].set_xlabel(f"{metrics[dim].attrs.get('long_name', dim)} [{units}]", fontsize=8)
    axes_grid[0, 0].set_ylabel("basin fraction")
    axes_grid[1, 0].set_ylabel(f"robust-core fraction, margin ≥ {radius}")
    axes_grid[2, 0].set_ylabel("boundary basin entropy S_bb")
    axes_grid[0, -1].legend(loc="upper right", fontsize=7, ncol=2)
    axes_grid[2, -1].legend(loc="best", fontsize=7)
    figure.suptitle(f"Continuation of basins over the sweep (box b = {metrics.attrs.get('box_size')})")
    return figure


# ------------------------------------------------------------------ feasibility and stability (Ch. 2, 4)

#: The branches of the feasibility diagram (thesis Fig. 2.6): name -> the dataset's orbits it merges, colour.
#: The orbit families (kernels.labels.ORBIT_FAMILIES), then anything else (OTHER).
FEASIBILITY_BRANCHES = {**{family: (tuple(LABEL_NAMES[code] for code in codes), FAMILY_COLOURS[family])
                           for family, codes in ORBIT_FAMILIES.items()},
                        "OTHER": (("OTHER",), _NAME_COLOURS["OTHER"])}


def feasibility_figure(dataset) -> Figure:
    """Apex heights of the orbits dropped balls reach against the paddle frequency (thesis Fig. 2.6).

    Args:
        dataset: the :func:`atlas.feasibility.feasibility_study` dataset.  Filled markers: orbits some
            drop reached (P12 and P13 merge their phases, as the thesis does; both apexes of P21); open
            markers: catalogue orbits that are stable but that no drop reached.  The lower panel shows
            the share of drops per outcome, phases apart.
    """
    frequency = dataset["frequency"].values
    figure = inline_figure(figsize=(10, 8), layout="constrained")
    top, bottom = figure.subplots(2, 1, sharex=True, height_ratios=[3, 1.4])
    drops = float(dataset.attrs["drops"])
    for name, (members, colour) in FEASIBILITY_BRANCHES.items():
        count = dataset["count"].sel(orbit=list(members)).values.sum(axis=1)
        first = members[0]
        for impact in (0, 1):
            apex = np.nanmax(dataset["apex"].sel(orbit=list(members), impact=impact).values, axis=1, initial=-np.inf)
            shown = (count > 0) & np.isfinite(apex)
            if shown.any():
                top.scatter(frequency[shown], apex[shown], s=6, color=colour, label=name if impact == 0 else None)
            if name == "OTHER":
                continue
            stable = dataset["catalogue_stable"].sel(orbit=first).values
            catalogue = dataset["catalogue_apex"].sel(orbit=first, impact=impact).values
            never = stable & (count == 0) & np.isfinite(catalogue)
            if never.any():
                top.scatter(frequency[never], catalogue[never], s=12, facecolors="none", edgecolors=colour,
                            linewidths=0.7, label=f"{name}: stable, never reached" if impact == 0 else None)
    top.axhline(0.0, color="grey", lw=0.6, ls=":")
    top.set_ylabel("apex position x [m] (0: the nominal impact point)")
    top.set_title("Orbits reached by balls dropped from U(0, 2] m, over the paddle frequency (thesis Fig. 2.6)")
    # An apex is an absolute position, not a height above the paddle: P21's low apex can lie below x = 0.
    top.annotate("apexes are absolute positions x, not heights above the paddle:\nP21's lower apex can lie below 0",
                 (0.01, 0.02), xycoords="axes fraction", fontsize=8, va="bottom", ha="left", color="dimgrey")
    top.legend(loc="upper right", fontsize=8, ncol=2, markerscale=2)
    shares = dataset["outcome_count"].values / drops
    for j, name in enumerate(dataset["outcome"].values.tolist()):
        if shares[:, j].any():
            bottom.plot(frequency, shares[:, j], lw=1, label=name, color=_NAME_COLOURS.get(name, OTHER_COLOUR))
    bottom.set_xlabel("paddle frequency 1/xi [Hz]")
    bottom.set_ylabel("share of drops")
    bottom.legend(loc="upper right", fontsize=7, ncol=5)
    return figure


#: Symbols and units of the continuation parameters.
_BRANCH_LABELS = {"impact_acceleration": "a_p [m/s²]", "restitution": "e [1]", "apex_height": "h1 [m]",
                  "start_velocity_factor": "c [1]"}


def branch_figure(branches) -> Figure:
    """Largest |lambda| along every continuation branch, one panel per parameter, a line per orbit."""
    parameters = list(dict.fromkeys(b.parameter for b in branches))
    figure = inline_figure(figsize=(4.2 * len(parameters), 4), layout="constrained")
    axes_row = figure.subplots(1, len(parameters), squeeze=False, sharey=True)[0]
    colours = FAMILY_COLOURS
    for axes, parameter in zip(axes_row, parameters):
        seen = set()
        for b in (b for b in branches if b.parameter == parameter):
            axes.plot(b.values, b.modulus, color=colours.get(b.name, OTHER_COLOUR), lw=1.2,
                      label=b.name if b.name not in seen else None)
            seen.add(b.name)
            for event in b.events:
                axes.plot(event.value, 1.0, "kx" if event.kind == "fold" else "k^", ms=6)
            if b.end_reason:
                axes.plot(b.end_value, b.modulus[-1], "o", mfc="none", color=colours.get(b.name, OTHER_COLOUR))
        axes.axhline(1.0, color="grey", lw=0.8, ls=":")
        axes.set_xlabel(_BRANCH_LABELS.get(parameter, parameter))
        axes.legend(fontsize=8)
    axes_row[0].set_ylabel("largest |λ|")
    figure.suptitle("Continuation by Newton on the exact impact map (^: period doubling, x: fold, o: branch end)")
    return figure


def local_stability_figure(params, fd_accelerations, fd_moduli, branches, analytic) -> Figure:
    """Largest |lambda| against a_p: (4.17), finite-difference eigenvalues and the P11 branch (thesis Fig. 4.2)."""
    g, e = params.gravity, params.restitution
    limit = stability_limit(e, g)
    a = np.linspace(-1.5 * limit, -1e-3, 2000)
    figure = inline_figure(figsize=(8, 4.5), layout="constrained")
    axes = figure.subplots()
    axes.axvspan(-limit, 0.0, color="tab:green", alpha=0.12, label=f"stable: {-limit:.3f} < a_p < 0")
    axes.plot(a, analytic(a, e, g), color="black", lw=1.5, label="(4.17)")
    for i, b in enumerate(branches):
        axes.plot(b.values, b.modulus, color="tab:orange", lw=3, alpha=0.6,
                  label="continuation (P11, exact map)" if i == 0 else None)
    shown = np.isfinite(fd_moduli)
    axes.plot(fd_accelerations[shown], fd_moduli[shown], "o", ms=4, mfc="none", color="tab:blue",
              label="finite differences of the simulated map")
    axes.axhline(1.0, color="grey", lw=0.8, ls=":")
    axes.axvline(params.impact_acceleration, color="tab:red", lw=0.8, ls="--", label=f"a_p = {params.impact_acceleration:g}")
    axes.set_xlabel("paddle acceleration at impact a_p [m/s²]")
    axes.set_ylabel("max |λ1,2|")
    axes.set_title(f"Local stability of the P11 orbit, e = {e:g} (thesis Fig. 4.2)")
    axes.legend(fontsize=8, loc="upper left")
    return figure


#: The three shades of Fig. 4.3: (value drawn, meaning); NaN is drawn blank.
_IMPACT_BASIN_SHADES = ((math.nan, "not an impact (the ball does not approach the paddle)"),
                        (0.0, "not converged within the iterations"), (1.0, "converged"))
_IMPACT_BASIN_TOP = 1.2  # the Greens colour map's upper limit: converged points are mid-green, not black-green


def impact_basins_figure(basins, iterations) -> Figure:
    """Each orbit's basin on its impact piece in (tau, w), converged within each iteration count (thesis Fig. 4.3).

    tau [s] is the impact time minus the orbit's, w = (v^- - v̄^-) / g [s] the incoming ball velocity's offset
    from the orbit's over g (thesis 4.19, 4.20; :mod:`kernels.impact_basin`).
    """
    cmap = colormaps["Greens"]
    figure = inline_figure(figsize=(3.2 * len(iterations), 2.9 * len(basins) + 0.6), layout="constrained")
    grid = figure.subplots(len(basins), len(iterations), squeeze=False)
    for row, basin in zip(grid, basins):
        for axes, n in zip(row, iterations):
            shown = np.where(basin.iterations == -3, np.nan, basin.converged(n).astype(float))
            axes.imshow(shown.T, origin="lower", aspect="auto", cmap=cmap, vmin=0, vmax=_IMPACT_BASIN_TOP,
                        extent=(basin.taus[0], basin.taus[-1], basin.ws[0], basin.ws[-1]))
            axes.plot(0, 0, "r+", ms=8)
            axes.set_title(f"{basin.orbit}, ≤ {n} iterations: {basin.converged(n).mean():.3f}", fontsize=9)
            axes.set_xlabel("τ = t − t̄ [s]")
            axes.set_ylabel("w = Δv⁻ / g [s]")
    handles = [Patch(facecolor="white" if math.isnan(value) else cmap(value / _IMPACT_BASIN_TOP), edgecolor="black",
                     label=meaning) for value, meaning in _IMPACT_BASIN_SHADES]
    handles.append(Line2D([], [], color="red", marker="+", linestyle="none", markersize=8, label="the orbit's impact"))
    figure.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8)
    figure.suptitle(f"Non-local basins on the impact piece, |τ| + |w| < {basins[0].epsilon:g} s, "
                    "w = Δv⁻/g with Δv⁻ the incoming velocity minus the orbit's (thesis Fig. 4.3)")
    return figure


__all__ = [
    "FAMILY_COLOURS",
    "FEASIBILITY_BRANCHES",
    "METRIC_ORBIT_COLOURS",
    "ORBIT_COLOURS",
    "PATTERN_ORBITS",
    "attractor_over_basins_figure",
    "basin_continuation_figure",
    "branch_figure",
    "impact_basins_figure",
    "local_stability_figure",
    "feasibility_figure",
    "lyapunov_figure",
    "onset_figure",
    "patterns_figure",
    "reliability_figure",
    "sensitivity_figure",
    "strange_attractor_figure",
    "timeline_figure",
]
