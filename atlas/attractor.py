"""The chaos attractor study of thesis Section 3.3, on an opened atlas.

:func:`attractor_study` computes, and its result (:class:`AttractorStudy`) renders as
(:func:`atlas.report.write_result`; :func:`atlas.studies.run_attractor_study` does both):

- one ball's states at ``samples`` chaos bottom points per parameter set of the atlas (each
  stroke A has its own attractor, simulated under that stroke), the strange attractor (Fig. 3.12)
  and the attractor over each orbit's basin (Fig. 3.13);
- the overlap of the attractor with each basin, interpolated with WAA and CA (Tables 3.2, 3.3);
- the Proposition 1 height bound next to the simulated maximum apex;
- the sensitivity to a 1e-5 m change at impact 0 (Fig. 3.10) and the impact where the runs part;
- the onset of chaos over the chaos acceleration a_c (Fig. 3.11) and the largest Lyapunov exponent
  of the impact map against a_c, which the thesis only argues by eye;
- ``attractor.md``, which lists every figure and table.

The numerics live in :mod:`kernels.chaos`, the seeded runs in :mod:`atlas.chaos_runs` and the
figures in :mod:`atlas.figures`; this module chooses the cases, classifies with the atlas and
tabulates.  The model of every case comes from the atlas's stored spec
(:func:`atlas.model.atlas_model`).  Every random choice (the balls' starting heights) comes from
one seeded generator, so a seed reproduces every number.  ``basin-atlas attractor`` is the command
line around it.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..kernels import (
    CHAOS_BOTTOM_PHASE,
    ModelParameters,
    SimulationSettings,
)
from ..kernels.chaos import bottom_point_states, height_bound, stability_limit
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import THESIS_ORBITS
from ..kernels.params import check_int
from .chaos_runs import (
    LYAPUNOV_RUNS,
    LYAPUNOV_TRANSIENT,
    SEPARATION_DISTANCE,
    lyapunov_sweep,
    sensitivity_runs,
    start_height,
)
from .model import atlas_model
from .query import Atlas
from .results import DataFile, FigureFile, Table, file_names
from .schema import PARAMETER_DIMS, select_slice, selection_index
from .switching import CLASSIFIER_METHODS, progress_bar

__all__ = [
    "AttractorCase",
    "AttractorStudy",
    "DEFAULT_LYAPUNOV_ACCELERATIONS",
    "DEFAULT_ONSET_ACCELERATIONS",
    "OVERLAP_METHODS",
    "attractor_study",
    "lyapunov_sweep",
    "overlap_fractions",
    "reference_case",
    "sensitivity_runs",
    "study_cases",
]

logger = logging.getLogger(__name__)

#: Interpolation methods of the overlap tables: WAA (Table 3.2) and CA (Table 3.3), MODEL.md section 6.
OVERLAP_METHODS = tuple(method for method in CLASSIFIER_METHODS if method in ("waa", "ca"))
#: Resolution [dots per inch] of the study's figures.
FIGURE_DPI = 150
#: Chaos accelerations a_c of the onset figure, in units of g (thesis Fig. 3.11 spans g to 2g).
DEFAULT_ONSET_ACCELERATIONS = (0.9, 1.0, 1.025, 1.05, 1.1, 1.25, 1.5, 2.0)
#: Chaos accelerations a_c of the Lyapunov sweep, in units of g.
DEFAULT_LYAPUNOV_ACCELERATIONS = tuple(np.round(np.arange(0.9, 2.0 + 1e-9, 0.025), 3).tolist())
#: Bottom points per a_c in the onset figure (the thesis plots 10,000 impacts).
ONSET_SAMPLES = 10_000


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


@dataclass(frozen=True)
class AttractorStudy:
    """What :func:`attractor_study` computed (all SI units; ``seconds`` its run time).

    ``overlap[method]`` holds one row per case: the case's swept values, then the fraction of
    attractor samples in each basin, ``unknown`` (off the grid or next to OUTSIDE), ``none`` (known
    but in none of the five basins) and ``several`` (accepted by more than one basin). ``attractors``
    and ``basins`` hold each case's bottom-point states and its label slice at the chaos bottom phase,
    ``onset`` the states per onset acceleration at the ``reference`` case. ``out`` and ``files`` name
    where :func:`atlas.studies.run_attractor_study` wrote it (None and empty until then).

    Renders (:func:`atlas.report.write_result`) as the files listed in its ``attractor.md``.
    """

    cases: list[AttractorCase]
    swept: list[str]
    overlap: dict[str, list[dict[str, Any]]]
    heights: list[dict[str, Any]]
    sensitivity: dict[str, Any]
    lyapunov: list[dict[str, Any]]
    onset_accelerations: list[float]
    reference: AttractorCase
    attractors: list[Any]
    basins: list[Any]
    onset: list[Any]
    samples: int
    seed: int
    burn_in: int
    lyapunov_impacts: int
    seconds: float = 0.0
    out: Path | None = None
    files: Mapping[str, Path] = field(default_factory=dict)
    report_name: str = "attractor.md"

    def lyapunov_near(self, factor: float) -> dict[str, Any]:
        """The Lyapunov row whose a_c / g is nearest ``factor`` (e.g. 2.0 for the thesis's a_c = 2 g)."""
        return min(self.lyapunov, key=lambda row: abs(row["a_c / g"] - factor))

    def outputs(self) -> list:
        cases, swept, p = self.cases, self.swept, self.reference.parameters
        samples = DataFile("samples", "attractor_samples", arrays={
            **{dim: np.array([case.selection[dim] for case in cases]) for dim in PARAMETER_DIMS},
            "time": np.stack([s.time for s in self.attractors]), "position": np.stack([s.position for s in self.attractors]),
            "velocity": np.stack([s.velocity for s in self.attractors]),
            "resting": np.stack([s.resting for s in self.attractors])})  # fmt: skip
        figures = [FigureFile("attractor_figure", "strange_attractor.png", "strange_attractor_figure",
                              ([case.tag(swept) for case in cases], self.attractors), dpi=FIGURE_DPI)]
        figures += [FigureFile(f"over_basins_{case.tag(swept)}", f"attractor_over_basins_{case.tag(swept)}.png",
                               "attractor_over_basins_figure", (basin, states),
                               {"stroke": case.parameters.stroke,
                                "chaos_acceleration": case.parameters.chaos_acceleration}, dpi=FIGURE_DPI)
                    for case, basin, states in zip(cases, self.basins, self.attractors)]
        overlap_note = ("Fraction of the attractor's bottom-point samples classified into each basin "
                        f"({self.samples:,} samples per row; each row's attractor is simulated under its own "
                        "parameters). unknown: off the grid or next to OUTSIDE; none: known but in no listed basin; "
                        "several: accepted by more than one basin (the orbit columns, unknown and none sum to "
                        "1 + several).")
        tables = [Table(f"overlap_{method}", f"overlap_{method}", self.overlap[method],
                        title=f"Overlap of the strange attractor with the basins, {method.upper()} "
                              f"(thesis Table {table})", note=overlap_note)
                  for method, table in zip(OVERLAP_METHODS, ("3.2", "3.3"))]
        tables.append(Table(
            "heights", "height_bound", self.heights,
            title="Proposition 1 height bound against the simulated maximum apex",
            note="Bound ((1+e)/(1-e))^2 a_c A / g; apex x + v^2/(2g) of every flight in the air at a sampled bottom "
                 "point (flights between two bottom points peak below A + g T_c^2 / 2, far lower)."))
        reference = [
            FigureFile("sensitivity", "sensitivity.png", "sensitivity_figure", (self.sensitivity,),
                       {"separation_distance": SEPARATION_DISTANCE}, dpi=FIGURE_DPI),
            FigureFile("onset", "onset_of_chaos.png", "onset_figure", (list(self.onset_accelerations), self.onset,
                                                                      p.stroke), dpi=FIGURE_DPI),
            FigureFile("lyapunov_figure", "lyapunov.png", "lyapunov_figure", (self.lyapunov, p.restitution),
                       dpi=FIGURE_DPI),
            Table("lyapunov", "lyapunov", self.lyapunov,
                  title=f"Lyapunov exponents of the chaos impact map, A = {p.stroke:g} m, e = {p.restitution:g}",
                  note=f"State (impact time mod T_c, post-impact velocity); QR on the exact Jacobians, "
                       f"{self.lyapunov_impacts:,} impacts after {LYAPUNOV_TRANSIENT:,} discarded, {LYAPUNOV_RUNS} "
                       "balls per row. A rest resets the tangent basis (its tangent map is zero), so the exponents "
                       "are those between resets; −inf: every ball was absorbed, at rest for good (never released) "
                       "or in a sticking cycle (a periodic motion that ends in a rest each time, superstable). "
                       "Exponents are means over the balls not absorbed.")]
        return [samples, *figures, *tables, *reference]

    def markdown(self) -> str:
        return _summary(self)

    def to_json(self) -> dict:
        return {"swept": self.swept, "cases": [case.selection for case in self.cases], "overlap": self.overlap,
                "heights": self.heights, "lyapunov": self.lyapunov, "samples": self.samples, "seed": self.seed,
                "burn_in": self.burn_in, "seconds": self.seconds,
                "sensitivity": {key: value for key, value in self.sensitivity.items()
                                if key in ("separation_time", "separation_impact", "stroke", "chaos_acceleration")}}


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
    for orbit in THESIS_ORBITS:
        member, orbit_unknown = atlas_slice.classify(position, velocity, orbit=orbit, method=method)
        members.append(member)
        unknown |= orbit_unknown
    accepted = np.sum(members, axis=0)
    fractions = {orbit: float(member.mean()) for orbit, member in zip(THESIS_ORBITS, members)}
    fractions["unknown"] = float(unknown.mean())
    fractions["none"] = float(((accepted == 0) & ~unknown).mean())
    fractions["several"] = float(np.maximum(accepted - 1, 0).sum() / position.size)
    return fractions


# ------------------------------------------------------------------------------------------- the study


def _attractor_part(atlas, cases, swept, rng, *, samples, burn_in, progress):
    """Attractors (one per case: each stroke has its own), their basins, and the overlap and height tables."""
    rest_interval = cases[0].settings.rest_interval
    attractors, basins = [], []
    overlap = {method: [] for method in OVERLAP_METHODS}
    heights = []
    for case in progress_bar(cases, progress=progress, total=len(cases), description="attractors", unit="case"):
        p = case.parameters
        start = start_height(rng)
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
        basins.append(select_slice(atlas.dataset["label"], {"phase": CHAOS_BOTTOM_PHASE, **case.selection}).load())
    return attractors, basins, overlap, heights


def _reference_part(reference, rng, *, samples, burn_in, lyapunov_impacts, onset_accelerations,
                    lyapunov_accelerations, progress):
    """Sensitivity, onset and Lyapunov studies at the reference case."""
    p = reference.parameters
    rest_interval = reference.settings.rest_interval
    sensitivity = sensitivity_runs(p, rng, rest_interval=rest_interval, burn_in=max(1, burn_in))
    onset_samples = min(samples, ONSET_SAMPLES)
    onset = [bottom_point_states(p.stroke, factor * p.gravity, start_height(rng), samples=onset_samples,
                                 burn_in=burn_in, restitution=p.restitution, gravity=p.gravity,
                                 rest_interval=rest_interval)
             for factor in progress_bar(onset_accelerations, progress=progress, total=len(onset_accelerations),
                                        description="onset of chaos", unit="a_c")]
    lyapunov = lyapunov_sweep(p, lyapunov_accelerations, rng, impacts=lyapunov_impacts, rest_interval=rest_interval,
                              progress=progress)
    return sensitivity, onset, lyapunov


def attractor_study(atlas: Atlas, *, samples: int = 100_000, seed: int = 0, burn_in: int = 1_000,
                    lyapunov_impacts: int = 20_000,
                    onset_accelerations: Sequence[float] = DEFAULT_ONSET_ACCELERATIONS,
                    lyapunov_accelerations: Sequence[float] = DEFAULT_LYAPUNOV_ACCELERATIONS,
                    progress: bool = False) -> AttractorStudy:
    """Run the whole study on ``atlas``; writes nothing (:func:`atlas.report.write_result` renders the result).

    Args:
        atlas: an opened :class:`atlas.Atlas` built by basin-atlas (its stored spec gives the model)
            holding the chaos bottom phase 0.75.
        samples: bottom points recorded per attractor, >= 1 (the thesis plots 100,000).
        seed: seeds the balls' starting heights; the same seed reproduces every number.
        burn_in: bottom points (or impacts, for the sensitivity runs) skipped before recording, >= 0.
        lyapunov_impacts: impacts averaged per Lyapunov estimate, >= 1.
        onset_accelerations, lyapunov_accelerations: chaos accelerations a_c in units of g, each > 0.
        progress: draw ``tqdm.auto`` progress bars over the long loops (the attractors, the onset
            accelerations, the Lyapunov sweep); needs the optional tqdm (without it, no bars).

    Returns:
        :class:`AttractorStudy`.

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
    cases, swept = study_cases(atlas)
    rng = np.random.default_rng(seed)
    attractors, basins, overlap, heights = _attractor_part(atlas, cases, swept, rng, samples=samples, burn_in=burn_in,
                                                           progress=progress)
    reference = reference_case(cases)
    sensitivity, onset, lyapunov = _reference_part(
        reference, rng, samples=samples, burn_in=burn_in, lyapunov_impacts=lyapunov_impacts,
        onset_accelerations=onset_accelerations, lyapunov_accelerations=lyapunov_accelerations, progress=progress)
    seconds = time.perf_counter() - started
    logger.info("attractor study computed in %.1f s", seconds)
    return AttractorStudy(cases, swept, overlap, heights, sensitivity, lyapunov, list(onset_accelerations),
                          reference, attractors, basins, onset, samples, seed, burn_in, lyapunov_impacts, seconds)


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


def _summary(study: AttractorStudy) -> str:
    """The ``attractor.md`` report: the settings, every figure, table and data file, and the headline numbers."""
    p = study.reference.parameters
    samples, onset_samples = study.samples, min(study.samples, ONSET_SAMPLES)
    two_g = study.lyapunov_near(2.0)
    relative = file_names(study.outputs())
    sensitivity = study.sensitivity
    absorbing = ", ".join(f"{row['a_c / g']:g} g" for row in study.lyapunov if row["largest [1/impact]"] == -math.inf)
    lines = [
        "# Chaos attractor study (thesis Section 3.3)",
        "",
        f"Seed {study.seed}; {samples:,} bottom points per attractor after {study.burn_in:,} skipped; run time "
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
