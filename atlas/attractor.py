"""The chaos attractor study of thesis Section 3.3, on an opened atlas.

:func:`run_attractor_study` writes into its output directory:

- one ball's states at ``samples`` chaos bottom points per parameter set of the atlas (each
  stroke A has its own attractor, simulated under that stroke), the strange attractor (Fig. 3.12)
  and the attractor over each orbit's basin (Fig. 3.13);
- the overlap of the attractor with each basin, interpolated with WAA and CA (Tables 3.2, 3.3);
- the Proposition 1 height bound next to the simulated maximum apex;
- the sensitivity to a 1e-5 m change at impact 0 (Fig. 3.10) and the impact where the runs part;
- the onset of chaos over the chaos acceleration a_c (Fig. 3.11) and the largest Lyapunov exponent
  of the impact map against a_c, which the thesis only argues by eye;
- ``attractor.md``, which lists every figure and table.

The numerics live in :mod:`kernels.chaos` and the figures in :mod:`atlas.figures` (so this module
needs matplotlib, the ``[plots]`` extra); this module chooses the runs, classifies with the atlas
and writes files.  The model of every case comes from the atlas's stored spec
(:func:`atlas.model.atlas_model`).  Every random choice (the balls' starting heights) comes from
one seeded generator, so a seed reproduces every number.  ``basin-atlas attractor`` is the command
line around it.
"""

from __future__ import annotations

import csv
import itertools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..kernels import (
    CHAOS_BOTTOM_PHASE,
    BallStates,
    ModelParameters,
    SimulationSettings,
    chaos_trajectory,
    impact_sequence,
)
from ..kernels.chaos import bottom_point_states, height_bound, lyapunov_exponents, stability_limit
from ..kernels.errors import BasinAtlasError
from ..kernels.params import check_int
from .figures import (
    attractor_over_basins_figure,
    lyapunov_figure,
    onset_figure,
    sensitivity_figure,
    strange_attractor_figure,
)
from .model import atlas_model
from .plots import THESIS_PANELS
from .query import Atlas
from .schema import PARAMETER_DIMS, select_slice, selection_index
from .switching import progress_bar

__all__ = [
    "AttractorCase",
    "AttractorStudy",
    "DEFAULT_LYAPUNOV_ACCELERATIONS",
    "DEFAULT_ONSET_ACCELERATIONS",
    "OVERLAP_METHODS",
    "lyapunov_sweep",
    "overlap_fractions",
    "reference_case",
    "run_attractor_study",
    "sensitivity_runs",
    "study_cases",
    "write_table",
]

logger = logging.getLogger(__name__)

#: Interpolation methods of the overlap tables: WAA (Table 3.2) and CA (Table 3.3), MODEL.md section 6.
OVERLAP_METHODS = ("waa", "ca")
#: Chaos accelerations a_c of the onset figure, in units of g (thesis Fig. 3.11 spans g to 2g).
DEFAULT_ONSET_ACCELERATIONS = (0.9, 1.0, 1.025, 1.05, 1.1, 1.25, 1.5, 2.0)
#: Chaos accelerations a_c of the Lyapunov sweep, in units of g.
DEFAULT_LYAPUNOV_ACCELERATIONS = tuple(np.round(np.arange(0.9, 2.0 + 1e-9, 0.025), 3).tolist())
#: Starting heights of the balls [m] are drawn uniformly from this interval (free fall from rest at t = 0).
START_HEIGHTS = (0.2, 1.0)
#: Thesis Fig. 3.10: the two runs differ by this much in position at impact 0 [m]...
SENSITIVITY_PERTURBATION = 1e-5
#: ... and are called apart once their heights differ by more than this [m].
SEPARATION_DISTANCE = 0.01
#: Time step [s] on which the sensitivity runs' heights are compared and drawn.
SENSITIVITY_TIME_STEP = 1e-3
#: Impacts drawn in the sensitivity figure.
SENSITIVITY_IMPACTS = 20
#: Bottom points per a_c in the onset figure (the thesis plots 10,000 impacts).
ONSET_SAMPLES = 10_000
#: Independent balls (starting heights) per a_c in the Lyapunov sweep ...
LYAPUNOV_RUNS = 3
#: ... each discarding this many impacts before averaging.
LYAPUNOV_TRANSIENT = 1_000


@dataclass(frozen=True)
class AttractorCase:
    """One parameter set of the atlas: its slice selection, model parameters and simulation settings (SI units)."""

    selection: dict[str, float]
    parameters: ModelParameters
    settings: SimulationSettings

    def tag(self, swept: Sequence[str]) -> str:
        """File-name tag from the swept parameters, e.g. ``A0.03``; ``reference`` when nothing is swept."""
        return "_".join(f"{_SYMBOLS[dim]}{self.selection[dim]:g}" for dim in swept) or "reference"

    def describe(self, swept: Sequence[str]) -> str:
        """Words for the swept parameters, e.g. ``A = 0.03 m``; the stroke when nothing is swept."""
        return ", ".join(f"{_SYMBOLS[dim]} = {self.selection[dim]:g}{_UNITS[dim]}" for dim in (swept or ["stroke"]))


@dataclass
class AttractorStudy:
    """What :func:`run_attractor_study` computed and wrote (all SI units).

    ``overlap[method]`` holds one row per case: the case's swept values, then the fraction of
    attractor samples in each basin, ``unknown`` (off the grid or next to OUTSIDE), ``none`` (known
    but in none of the five basins) and ``several`` (accepted by more than one basin).
    """

    out: Path
    cases: list[AttractorCase]
    swept: list[str]
    overlap: dict[str, list[dict[str, Any]]]
    heights: list[dict[str, Any]]
    sensitivity: dict[str, Any]
    lyapunov: list[dict[str, Any]]
    onset_accelerations: list[float]
    files: dict[str, Path] = field(default_factory=dict)
    seconds: float = 0.0

    def lyapunov_near(self, factor: float) -> dict[str, Any]:
        """The Lyapunov row whose a_c / g is nearest ``factor`` (e.g. 2.0 for the thesis's a_c = 2 g)."""
        return min(self.lyapunov, key=lambda row: abs(row["a_c / g"] - factor))


# ------------------------------------------------------------------------------------------ cases


def study_cases(atlas: Atlas) -> tuple[list[AttractorCase], list[str]]:
    """Every parameter set of ``atlas`` (its model from the stored spec) and the names of its swept axes.

    Cases come in C order over the five parameter axes (the order of the atlas's dimensions).

    Raises:
        BasinAtlasError: the atlas has no bottom-point phase, or no stored spec (it was not built by
            basin-atlas) or one that lacks a key (see :func:`atlas.model.atlas_model`).
    """
    dataset = atlas.dataset
    phases = np.asarray(dataset["phase"].values)
    try:
        selection_index("phase", phases, CHAOS_BOTTOM_PHASE)
    except BasinAtlasError:
        raise BasinAtlasError(f"the atlas holds phases {phases.tolist()}; the attractor study samples the chaos bottom "
                              f"points, so it needs phase = {CHAOS_BOTTOM_PHASE} in [switch] phase") from None
    axes = {dim: np.asarray(dataset[dim].values).tolist() for dim in PARAMETER_DIMS}
    swept = [dim for dim in PARAMETER_DIMS if len(axes[dim]) > 1]
    cases = []
    for values in itertools.product(*axes.values()):
        selection = dict(zip(PARAMETER_DIMS, values))
        parameters, settings = atlas_model(atlas, selection)
        cases.append(AttractorCase(selection, parameters, settings))
    return cases, swept


def reference_case(cases: Sequence[AttractorCase]) -> AttractorCase:
    """The case of the sensitivity, onset and Lyapunov studies: the largest stroke (the thesis's choice, A = 0.03)."""
    return max(cases, key=lambda case: case.parameters.stroke)


def _start_height(rng: np.random.Generator) -> float:
    return float(rng.uniform(*START_HEIGHTS))


# ------------------------------------------------------------------------------------- computations


def overlap_fractions(atlas_slice, position: np.ndarray, velocity: np.ndarray, method: str) -> dict[str, float]:
    """Fraction of the states (position [m], velocity [m/s]) classified into each thesis orbit's basin.

    Returns:
        ``{orbit: fraction}`` for P13 (union), P12A, P12B, P11, P21, then ``unknown``, ``none`` and
        ``several`` (see :class:`AttractorStudy`).  The orbit fractions, ``unknown`` and ``none``
        sum to 1 + ``several`` exactly.
    """
    members = []
    unknown = np.zeros(position.shape, dtype=bool)
    for orbit in THESIS_PANELS:
        member, orbit_unknown = atlas_slice.classify(position, velocity, orbit=orbit, method=method)
        members.append(member)
        unknown |= orbit_unknown
    accepted = np.sum(members, axis=0)
    fractions = {orbit: float(member.mean()) for orbit, member in zip(THESIS_PANELS, members)}
    fractions["unknown"] = float(unknown.mean())
    fractions["none"] = float(((accepted == 0) & ~unknown).mean())
    fractions["several"] = float(np.maximum(accepted - 1, 0).sum() / position.size)
    return fractions


def sensitivity_runs(parameters: ModelParameters, rng: np.random.Generator, *, rest_interval: float = 1e-3,
                     burn_in: int = 1000, impacts: int = SENSITIVITY_IMPACTS) -> dict[str, Any]:
    """Two chaos runs whose positions differ by :data:`SENSITIVITY_PERTURBATION` at impact 0 (Fig. 3.10).

    Impact 0 is an impact of a ball on the attractor (after ``burn_in`` impacts from a seeded height).
    Run A leaves the paddle from there; run B leaves from 1e-5 m higher with the same velocity.
    Their heights are compared every :data:`SENSITIVITY_TIME_STEP`; ``separation_impact`` n means
    that the heights first differ by more than :data:`SEPARATION_DISTANCE` between run A's impacts
    n and n + 1 (None if they never do within ``impacts`` impacts).

    Returns:
        dict with ``time`` [s] (from impact 0), ``height_a``, ``height_b`` [m], ``impact_times_a``,
        ``impact_times_b`` [s], ``separation_time`` [s] and ``separation_impact``.
    """
    g, e = parameters.gravity, parameters.restitution
    trajectory = chaos_trajectory(parameters.stroke, parameters.chaos_acceleration)
    warm = impact_sequence(trajectory, _start_height(rng), 0.0, restitution=e, gravity=g, max_impacts=burn_in,
                           rest_interval=rest_interval, release_at_rest=True)
    t0, x0, v0 = warm.times[-1], warm.positions[-1], warm.v_post[-1]
    runs = {}
    for name, start in (("a", x0), ("b", x0 + SENSITIVITY_PERTURBATION)):
        sequence = impact_sequence(trajectory, start, v0, t0=t0, restitution=e, gravity=g, max_impacts=impacts,
                                   rest_interval=rest_interval, release_at_rest=True)
        runs[name] = sequence.times - t0
    horizon = min(runs["a"][-1], runs["b"][-1])
    times = np.arange(0.0, horizon, SENSITIVITY_TIME_STEP)
    heights = {}
    for name, start in (("a", x0), ("b", x0 + SENSITIVITY_PERTURBATION)):
        heights[name] = BallStates(t0, [start], [v0], e).sample(trajectory, t0 + times, gravity=g,
                                                                 rest_interval=rest_interval)[0][0]
    apart = np.flatnonzero(np.abs(heights["a"] - heights["b"]) > SEPARATION_DISTANCE)
    separation_time = float(times[apart[0]]) if apart.size else None
    separation_impact = (int(np.searchsorted(runs["a"], separation_time, side="right"))
                         if separation_time is not None else None)
    logger.info("sensitivity: runs 1e-5 m apart at impact 0 differ by > %g m after impact %s (t = %s s)",
                SEPARATION_DISTANCE, separation_impact, separation_time)
    return {"time": times, "height_a": heights["a"], "height_b": heights["b"], "impact_times_a": runs["a"],
            "impact_times_b": runs["b"], "separation_time": separation_time, "separation_impact": separation_impact,
            "stroke": parameters.stroke, "chaos_acceleration": parameters.chaos_acceleration}


def lyapunov_sweep(parameters: ModelParameters, accelerations_in_g: Sequence[float], rng: np.random.Generator, *,
                   impacts: int = 20_000, transient: int = LYAPUNOV_TRANSIENT, runs: int = LYAPUNOV_RUNS,
                   rest_interval: float = 1e-3, progress: bool = False) -> list[dict[str, Any]]:
    """Lyapunov exponents of the chaos impact map for each a_c (in units of g), ``runs`` balls each.

    Each row gives a_c [m/s^2], a_c / g, the largest exponent per impact (mean, min and max over the
    balls that were not absorbed), the other exponent (mean), the largest per second [1/s], the
    mean number of impacts between rests, and how many balls were absorbed: at rest for good (a_c < g:
    no paddle piece falls faster than the ball, so it is never released) or in a sticking cycle
    (a periodic motion that ends in a rest each time).  :mod:`kernels.chaos` explains both.

    ``progress`` draws a ``tqdm.auto`` bar over the accelerations (if tqdm is installed).
    """
    g = parameters.gravity
    rows = []
    for factor in progress_bar(accelerations_in_g, progress=progress, total=len(accelerations_in_g),
                               description="Lyapunov sweep", unit="a_c"):
        trajectory = chaos_trajectory(parameters.stroke, factor * g)
        estimates = [lyapunov_exponents(trajectory, _start_height(rng), 0.0, restitution=parameters.restitution,
                                        gravity=g, impacts=impacts, transient=transient, rest_interval=rest_interval)
                     for _ in range(runs)]
        free = [estimate for estimate in estimates if math.isfinite(estimate.largest)]
        largest = [estimate.largest for estimate in free]
        rests = sum(estimate.rests for estimate in free)

        rows.append({
            "a_c [m/s^2]": factor * g,
            "a_c / g": factor,
            "largest [1/impact]": _mean(largest),
            "largest min": float(np.min(largest)) if free else -math.inf,
            "largest max": float(np.max(largest)) if free else -math.inf,
            "smallest [1/impact]": _mean([estimate.smallest for estimate in free]),
            "largest [1/s]": _mean([estimate.largest_per_second for estimate in free]),
            "impacts between rests": round(sum(estimate.impacts for estimate in free) / rests, 1) if rests else None,
            "absorbed: at rest / sticking cycle": (f"{sum(e.came_to_rest for e in estimates)} / "
                                                   f"{sum(bool(e.sticking_cycle) for e in estimates)} "
                                                   f"of {len(estimates)}"),
        })  # fmt: skip
        logger.debug("a_c = %.3f g: largest Lyapunov exponent %s", factor, rows[-1]["largest [1/impact]"])
    return rows


def _mean(values: Sequence[float]) -> float:
    """The mean of the estimates of balls not absorbed; -inf when every ball was absorbed (none left)."""
    return float(np.mean(values)) if len(values) else -math.inf


# -------------------------------------------------------------------------------------------- output


def write_table(rows: Sequence[dict[str, Any]], path_stem: Path, *, title: str, note: str = "",
                digits: int = 4) -> tuple[Path, Path]:
    """Write ``rows`` (dicts with the same keys) as ``<stem>.md`` (a titled Markdown table) and ``<stem>.csv``.

    Floats appear with ``digits`` decimals in Markdown and in full precision in CSV.
    """
    columns = list(rows[0])
    markdown, comma = path_stem.with_suffix(".md"), path_stem.with_suffix(".csv")

    def shown(value: Any) -> str:
        if isinstance(value, float):
            return "−inf" if value == -math.inf else f"{value:.{digits}f}"
        return "–" if value is None else str(value)

    lines = [f"# {title}", "", *( [note, ""] if note else []),
             "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(shown(row[column]) for column in columns) + " |" for row in rows]
    markdown.write_text("\n".join(lines) + "\n")
    with comma.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows({column: ("" if row[column] is None else row[column]) for column in columns} for row in rows)
    return markdown, comma


def _save(figure, path: Path) -> Path:
    figure.savefig(path, dpi=150)
    logger.info("wrote %s", path)
    return path


# ------------------------------------------------------------------------------------------- the study


def _attractor_part(atlas, cases, swept, out, rng, files, *, samples, burn_in, progress):
    """Attractors (one per case: each stroke has its own), their figures, overlap and height tables."""
    rest_interval = cases[0].settings.rest_interval
    attractors = []
    overlap = {method: [] for method in OVERLAP_METHODS}
    heights = []
    for case in progress_bar(cases, progress=progress, total=len(cases), description="attractors", unit="case"):
        p = case.parameters
        start = _start_height(rng)
        states = bottom_point_states(p.stroke, p.chaos_acceleration, start, samples=samples, burn_in=burn_in,
                                     restitution=p.restitution, gravity=p.gravity, rest_interval=rest_interval)
        attractors.append(states)
        logger.info("attractor %s: %d bottom points from a drop at %.3f m, %.2f%% at rest, max apex %.3f m",
                    case.tag(swept), samples, start, 100 * states.resting.mean(), states.max_apex)
        atlas_slice = atlas.slice(phase=CHAOS_BOTTOM_PHASE, **case.selection)
        for method in OVERLAP_METHODS:
            row = _case_columns(case, swept)
            row.update(overlap_fractions(atlas_slice, states.position, states.velocity, method))
            overlap[method].append(row)
        bound = height_bound(p.stroke, p.chaos_acceleration, p.restitution, p.gravity)
        heights.append({**_case_columns(case, swept),
                        "a_c [m/s^2]": p.chaos_acceleration, "Proposition 1 bound [m]": bound,
                        "max simulated apex [m]": states.max_apex, "bound / apex": bound / states.max_apex,
                        "bound holds": bool(states.max_apex <= bound)})

    files["samples"] = out / "attractor_samples.npz"
    np.savez_compressed(
        files["samples"],
        **{dim: np.array([case.selection[dim] for case in cases]) for dim in PARAMETER_DIMS},
        time=np.stack([s.time for s in attractors]), position=np.stack([s.position for s in attractors]),
        velocity=np.stack([s.velocity for s in attractors]), resting=np.stack([s.resting for s in attractors]),
    )  # fmt: skip
    files["attractor_figure"] = _save(strange_attractor_figure([case.tag(swept) for case in cases], attractors),
                                      out / "strange_attractor.png")
    for case, states in zip(cases, attractors):
        basin = select_slice(atlas.dataset["label"], {"phase": CHAOS_BOTTOM_PHASE, **case.selection}).load()
        figure = attractor_over_basins_figure(basin, states, stroke=case.parameters.stroke,
                                              chaos_acceleration=case.parameters.chaos_acceleration)
        files[f"over_basins_{case.tag(swept)}"] = _save(figure, out / f"attractor_over_basins_{case.tag(swept)}.png")
    overlap_note = ("Fraction of the attractor's bottom-point samples classified into each basin "
                    f"({samples:,} samples per row; each row's attractor is simulated under its own parameters). "
                    "unknown: off the grid or next to OUTSIDE; none: known but in no listed basin; several: "
                    "accepted by more than one basin (the orbit columns, unknown and none sum to 1 + several).")
    for method, table in zip(OVERLAP_METHODS, ("3.2", "3.3")):
        files[f"overlap_{method}"], _ = write_table(
            overlap[method], out / f"overlap_{method}",
            title=f"Overlap of the strange attractor with the basins, {method.upper()} (thesis Table {table})",
            note=overlap_note)
    files["heights"], _ = write_table(
        heights, out / "height_bound",
        title="Proposition 1 height bound against the simulated maximum apex",
        note="Bound ((1+e)/(1-e))^2 a_c A / g; apex x + v^2/(2g) of every flight in the air at a sampled bottom "
             "point (flights between two bottom points peak below A + g T_c^2 / 2, far lower).")
    return overlap, heights


def _reference_part(reference, out, rng, files, *, samples, burn_in, lyapunov_impacts, onset_accelerations,
                    lyapunov_accelerations, progress):
    """Sensitivity, onset and Lyapunov studies at the reference case, with their figures and table."""
    p = reference.parameters
    rest_interval = reference.settings.rest_interval
    sensitivity = sensitivity_runs(p, rng, rest_interval=rest_interval, burn_in=max(1, burn_in))
    files["sensitivity"] = _save(sensitivity_figure(sensitivity, separation_distance=SEPARATION_DISTANCE),
                                 out / "sensitivity.png")
    onset_samples = min(samples, ONSET_SAMPLES)
    onset = [bottom_point_states(p.stroke, factor * p.gravity, _start_height(rng), samples=onset_samples,
                                 burn_in=burn_in, restitution=p.restitution, gravity=p.gravity,
                                 rest_interval=rest_interval)
             for factor in progress_bar(onset_accelerations, progress=progress, total=len(onset_accelerations),
                                        description="onset of chaos", unit="a_c")]
    files["onset"] = _save(onset_figure(list(onset_accelerations), onset, p.stroke), out / "onset_of_chaos.png")
    lyapunov = lyapunov_sweep(p, lyapunov_accelerations, rng, impacts=lyapunov_impacts, rest_interval=rest_interval,
                              progress=progress)
    files["lyapunov_figure"] = _save(lyapunov_figure(lyapunov, p.restitution), out / "lyapunov.png")
    files["lyapunov"], _ = write_table(
        lyapunov, out / "lyapunov",
        title=f"Lyapunov exponents of the chaos impact map, A = {p.stroke:g} m, e = {p.restitution:g}",
        note=f"State (impact time mod T_c, post-impact velocity); QR on the exact Jacobians, {lyapunov_impacts:,} "
             f"impacts after {LYAPUNOV_TRANSIENT:,} discarded, {LYAPUNOV_RUNS} balls per row. A rest resets the tangent basis "
             "(its tangent map is zero), so the exponents are those between resets; −inf: every ball was "
             "absorbed, at rest for good (never released) or in a sticking cycle (a periodic motion that ends "
             "in a rest each time, superstable). Exponents are means over the balls not absorbed.")
    return sensitivity, lyapunov, onset_samples


def run_attractor_study(atlas: Atlas, out: str | Path, *, samples: int = 100_000, seed: int = 0,
                        burn_in: int = 1_000, lyapunov_impacts: int = 20_000,
                        onset_accelerations: Sequence[float] = DEFAULT_ONSET_ACCELERATIONS,
                        lyapunov_accelerations: Sequence[float] = DEFAULT_LYAPUNOV_ACCELERATIONS,
                        progress: bool = False) -> AttractorStudy:
    """Run the whole study on ``atlas`` and write its figures and tables into ``out`` (created if needed).

    Args:
        atlas: an opened :class:`atlas.Atlas` built by basin-atlas (its stored spec gives the model)
            holding the chaos bottom phase 0.75.
        out: output directory; the files are listed in its ``attractor.md``.
        samples: bottom points recorded per attractor, >= 1 (the thesis plots 100,000).
        seed: seeds the balls' starting heights; the same seed reproduces every number.
        burn_in: bottom points (or impacts, for the sensitivity runs) skipped before recording, >= 0.
        lyapunov_impacts: impacts averaged per Lyapunov estimate, >= 1.
        onset_accelerations, lyapunov_accelerations: chaos accelerations a_c in units of g, each > 0.
        progress: draw ``tqdm.auto`` progress bars over the long loops (the attractors, the onset
            accelerations, the Lyapunov sweep); needs the optional tqdm (without it, no bars).

    Returns:
        :class:`AttractorStudy`, with every file written in ``files``.

    Raises:
        BasinAtlasError: an argument is out of range, or the atlas cannot serve the study.
    """
    started = time.perf_counter()
    samples = check_int("samples", samples, 1)
    seed = check_int("seed", seed, 0)
    burn_in = check_int("burn_in", burn_in, 0)
    lyapunov_impacts = check_int("lyapunov_impacts", lyapunov_impacts, 1)
    for name, factors in (("onset_accelerations", onset_accelerations),
                          ("lyapunov_accelerations", lyapunov_accelerations)):
        if not _positive_numbers(factors):
            shown = list(factors) if isinstance(factors, Sequence) else factors
            raise BasinAtlasError(f"{name}={shown!r} must be a non-empty list of accelerations > 0 in units of g")
    cases, swept = study_cases(atlas)  # before anything is written: a bad atlas leaves no output behind
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    files: dict[str, Path] = {}
    overlap, heights = _attractor_part(atlas, cases, swept, out, rng, files, samples=samples, burn_in=burn_in,
                                       progress=progress)
    reference = reference_case(cases)
    sensitivity, lyapunov, onset_samples = _reference_part(
        reference, out, rng, files, samples=samples, burn_in=burn_in, lyapunov_impacts=lyapunov_impacts,
        onset_accelerations=onset_accelerations, lyapunov_accelerations=lyapunov_accelerations, progress=progress)
    study = AttractorStudy(out, cases, swept, overlap, heights, sensitivity, lyapunov, list(onset_accelerations), files)
    files["summary"] = out / "attractor.md"
    study.seconds = time.perf_counter() - started
    files["summary"].write_text(_summary(study, reference, samples=samples, seed=seed, burn_in=burn_in,
                                         onset_samples=onset_samples))
    logger.info("attractor study written to %s in %.1f s", out, study.seconds)
    return study


def _positive_numbers(values) -> bool:
    """Whether ``values`` is a non-empty sequence of finite real numbers > 0."""
    try:
        return len(values) > 0 and all(not isinstance(f, bool) and math.isfinite(f) and f > 0 for f in values)
    except TypeError:
        return False


#: Thesis symbols and units of the parameter axes, for table columns and captions.
_SYMBOLS = {"restitution": "e", "apex_height": "h1", "impact_acceleration": "a_p", "stroke": "A",
            "chaos_acceleration": "a_c"}  # fmt: skip
_UNITS = {"restitution": "", "apex_height": " m", "impact_acceleration": " m/s^2", "stroke": " m",
          "chaos_acceleration": " m/s^2"}  # fmt: skip


def _case_columns(case: AttractorCase, swept: Sequence[str]) -> dict[str, float]:
    """The leading table columns of a case: its swept parameters (the stroke when nothing is swept)."""
    return {_column(dim): case.selection[dim] for dim in (swept or ["stroke"])}


def _column(dim: str) -> str:
    """Table column of a parameter axis, e.g. ``A [m]``."""
    return _SYMBOLS[dim] + (f" [{_UNITS[dim].strip()}]" if _UNITS[dim] else "")


def _summary(study: AttractorStudy, reference: AttractorCase, *, samples, seed, burn_in, onset_samples) -> str:
    p = reference.parameters
    two_g = study.lyapunov_near(2.0)
    relative = {name: path.relative_to(study.out) for name, path in study.files.items()}
    sensitivity = study.sensitivity
    absorbing = ", ".join(f"{row['a_c / g']:g} g" for row in study.lyapunov if row["largest [1/impact]"] == -math.inf)
    lines = [
        "# Chaos attractor study (thesis Section 3.3)",
        "",
        f"Seed {seed}; {samples:,} bottom points per attractor after {burn_in:,} skipped; run time "
        f"{study.seconds:.1f} s. Sensitivity, onset and Lyapunov runs use A = {p.stroke:g} m, e = {p.restitution:g}.",
        "",
        "## Figures",
        f"- `{relative['attractor_figure']}`: the strange attractor at the chaos bottom points (Fig. 3.12).",
        *[f"- `{relative[f'over_basins_{case.tag(study.swept)}']}`: the attractor over each orbit's basin, "
          f"{case.tag(study.swept)} (Fig. 3.13)." for case in study.cases],
        f"- `{relative['sensitivity']}`: two runs 1e-5 m apart at impact 0 (Fig. 3.10); their heights differ by "
        f"more than {SEPARATION_DISTANCE * 100:g} cm after impact {sensitivity['separation_impact']} "
        f"(t = {_seconds(sensitivity['separation_time'])} after impact 0).",
        f"- `{relative['onset']}`: bottom-point states and height histograms for a_c = "
        f"{', '.join(f'{f:g}' for f in study.onset_accelerations)} g, {onset_samples:,} points each (Fig. 3.11).",
        f"- `{relative['lyapunov_figure']}`: the largest Lyapunov exponent against a_c.",
        "",
        "## Tables (Markdown and CSV)",
        f"- `{relative['overlap_waa']}` / `.csv`: overlap with the basins, WAA (Table 3.2).",
        f"- `{relative['overlap_ca']}` / `.csv`: overlap with the basins, CA (Table 3.3).",
        f"- `{relative['heights']}` / `.csv`: Proposition 1 bound and the simulated maximum apex.",
        f"- `{relative['lyapunov']}` / `.csv`: Lyapunov exponents against a_c.",
        "",
        "## Data",
        f"- `{relative['samples']}`: the bottom-point samples, arrays `time` [s], `position` [m], `velocity` [m/s], "
        "`resting` (case x sample) and the parameters of each case.",
        "",
        "## Headline numbers",
        f"- Largest Lyapunov exponent at a_c = {two_g['a_c / g']:g} g: {two_g['largest [1/impact]']:.3f} per impact "
        f"({two_g['largest [1/s]']:.2f} per second); ln e = {math.log(p.restitution):.4f} where the ball is on a "
        "stable P1 orbit.",
        f"- Onset of chaos: the largest exponent is first positive at a_c = {_onset(study.lyapunov)}; the P1 orbit "
        f"loses stability at a_c = {stability_limit(p.restitution, gravity=1.0):.3f} g (4.17). Rows with "
        "−inf are absorbing (at rest for good, or a sticking cycle): "
        f"{absorbing or 'none'}.",
        *[f"- {case.describe(study.swept)}: Proposition 1 bound {row['Proposition 1 bound [m]']:.3f} m, max apex "
          f"{row['max simulated apex [m]']:.3f} m." for case, row in zip(study.cases, study.heights)],
        "",
    ]
    return "\n".join(lines)


def _onset(rows: Sequence[dict[str, Any]]) -> str:
    """The smallest a_c of the sweep with a positive largest exponent, in words."""
    chaotic = [row["a_c / g"] for row in rows if row["largest [1/impact]"] > 0]
    return f"{min(chaotic):g} g" if chaotic else "no a_c of the sweep"


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.3f} s"
