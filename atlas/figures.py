"""Figures of the reliability study (thesis Fig. 3.9), planned runs (Fig. 3.14) and the pattern study.

matplotlib is imported here only, with the Agg backend, so headless cluster nodes can draw.
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .planner import PATTERN_ORBITS, replay  # noqa: E402

#: One colour per pattern orbit, and grey for anything else (REST, OTHER, ...).
ORBIT_COLOURS = {"P11": "#1f77b4", "P12A": "#2ca02c", "P12B": "#98df8a", "P13": "#d62728", "P21": "#9467bd"}
OTHER_COLOUR = "#7f7f7f"


def reliability_figure(study, path, noise=0.0):
    """Reliability and mean switching time per orbit and method (like thesis Fig. 3.9)."""
    orbits, methods = study.orbits, study.methods
    fig, axes = plt.subplots(2, len(orbits), figsize=(3.0 * len(orbits), 5.5), sharey="row", squeeze=False)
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
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def timeline_figure(result, path, *, after=4.0, window=6.0, samples_per_second=400):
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
    fig, axes = plt.subplots(3, 1, figsize=(11, 9))
    for ax, (lo, hi, title) in zip(axes, windows):
        shown = (times >= lo) & (times <= hi)
        ax.plot(times[shown], paddle[shown], color="black", lw=0.8, label="paddle")
        for b in range(heights.shape[0]):
            name = result.balls[b].verified if result.balls else "no switch"
            ax.plot(times[shown], heights[b, shown], color=ORBIT_COLOURS.get(name, OTHER_COLOUR), lw=0.9,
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def patterns_figure(study, path):
    """Heatmaps of success rate and median time to pattern for every multiset (rows grouped by ball count)."""
    rows = study.rows
    labels = [",".join(r.pattern) for r in rows]
    success = np.array([[r.success_rate] for r in rows])
    median = np.array([[r.median_time if np.isfinite(r.median_time) else np.nan] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(9, max(6, 0.16 * len(rows))), sharey=True, layout="constrained")
    im0 = axes[0].imshow(success, aspect="auto", cmap="viridis", vmin=0, vmax=1)
    im1 = axes[1].imshow(median, aspect="auto", cmap="magma_r", vmin=0, vmax=study.give_up)
    axes[0].set_yticks(np.arange(len(labels)), labels, fontsize=6)
    axes[0].set_xticks([0], ["success rate"])
    axes[1].set_xticks([0], ["median time to pattern [s]"])
    fig.colorbar(im0, ax=axes[0], location="top", shrink=0.8)
    fig.colorbar(im1, ax=axes[1], location="top", shrink=0.8)
    fig.suptitle(f"All {len(rows)} patterns of 1-4 balls, method {study.method.upper()}, {study.seeds} seeds, "
                 f"within {study.give_up:g} s (blank: never reached)")  # fmt: skip
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


__all__ = ["ORBIT_COLOURS", "PATTERN_ORBITS", "patterns_figure", "reliability_figure", "timeline_figure"]
