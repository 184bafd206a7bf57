"""The single-ball reliability study of thesis Table 3.1, and beyond it (noise, the direct method).

For each trial a ball starts from a seeded random state under the chaos trajectory.  At every
candidate switching instant (every instant the chaos phase equals a phase the atlas holds) the
method is asked whether the *measured* state (true state plus Gaussian noise of standard deviation
sigma in m and m/s) lies in the wanted orbit's basin.  The run switches at the first acceptance;
the kernels then simulate the *true* state on the switched paddle to check the orbit really is
reached.  Reliability is the fraction of trials verified (a trial that never switches before
``give_up`` counts as a failure, as in the thesis: "how many of the 100 initial conditions
resulted in the desired periodic orbit ... divided by 100").

All methods and orbits see the same trials and the same noise draws (common random numbers),
so their differences are not sampling noise between them.

On an atlas over the ball's own restitution (``[model] design_restitution``, the built-in
``planner`` spec), ``restitution_spread`` gives every trial ball its own e ~ N(e, spread^2)
around the selected e, as ``plan`` does, with the paddle's design held at e_design.  The
classifiers then look the ball up on the restitution slice nearest its e, and ``direct`` and the
verification simulate it with its own e.  The study knows each ball's e: it measures the
interpolation methods, and estimating e is the planner's part (:mod:`atlas.restitution`).
"""

import dataclasses
import itertools
import logging
import time

import numpy as np

from .. import kernels
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import THESIS_ORBITS
from ..kernels.params import check_int, check_range
from .model import atlas_model
from .query import query_options
from .results import FigureFile, Table, markdown_table, table_csv
from .switching import (
    CLASSIFIER_METHODS,
    SwitchPoint,
    TrialSet,
    acceptance,
    chaos_from_bottom,
    check_decision_method,
    progress_bar,
    switch_candidates,
    verify_switches,
)

__all__ = ["EVALUATION_METHODS", "EVALUATION_ORBITS", "ReliabilityRow", "ReliabilityStudy", "reliability_study"]

logger = logging.getLogger(__name__)

#: Orbits of thesis Table 3.1, in its order.
EVALUATION_ORBITS = THESIS_ORBITS
#: The thesis's four interpolation methods, then the direct (shifting-window) upper bound.
EVALUATION_METHODS = (*CLASSIFIER_METHODS, "direct")


@dataclasses.dataclass(frozen=True)
class ReliabilityRow:
    """Outcome of ``trials`` trials of one (orbit, method, noise) cell.

    ``reliability`` = ``verified / trials``; switching times are seconds after the chaos start,
    over the trials that switched (NaN if none did).
    """

    orbit: str
    method: str
    noise: float
    trials: int
    switched: int
    verified: int
    reliability: float
    mean_switch_time: float
    median_switch_time: float
    gave_up: int
    give_up_time: float


@dataclasses.dataclass(frozen=True)
class ReliabilityStudy:
    """All rows of a study, with its settings and timing [s].

    Renders (:func:`atlas.report.write_result`) as ``table.md`` (a Table 3.1 layout per noise level, titled
    with ``source``, where the atlas was opened from: :attr:`atlas.query.Atlas.location`), ``table.csv`` (every row) and ``reliability_noise_<sigma>.png`` per
    noise level (:func:`atlas.figures.reliability_figure`).
    """

    rows: list
    trials: int
    seed: int
    give_up: float
    selection: dict
    candidates_per_trial: int
    wall_time: float
    source: str = ""
    report_name: str = "table.md"
    #: Standard deviation of the trial balls' own restitutions around the selected e (0: all at it).
    restitution_spread: float = 0.0

    def row(self, orbit, method, noise=0.0):
        for row in self.rows:
            if row.orbit == orbit and row.method == method and row.noise == noise:
                return row
        raise KeyError((orbit, method, noise))

    @property
    def noise_levels(self):
        return sorted({row.noise for row in self.rows})

    @property
    def methods(self):
        return list(dict.fromkeys(row.method for row in self.rows))

    @property
    def orbits(self):
        return list(dict.fromkeys(row.orbit for row in self.rows))

    def to_markdown(self, noise=0.0):
        """A table in the layout of thesis Table 3.1: reliability / mean switching time [s]."""
        rows = []
        for orbit in self.orbits:
            cells = []
            for method in self.methods:
                r = self.row(orbit, method, noise)
                time_text = "–" if np.isnan(r.mean_switch_time) else f"{r.mean_switch_time:.1f}"
                cells.append(f"{r.reliability:.2f} / {time_text}")
            rows.append([orbit, *cells])
        return "\n".join(markdown_table(["orbit", *(m.upper() for m in self.methods)], rows))

    def table(self) -> Table:
        """Every row (one per orbit, method and noise level): ``table.csv``."""
        return Table("table", "table", [dataclasses.asdict(row) for row in self.rows],
                     columns=[f.name for f in dataclasses.fields(ReliabilityRow)], line_terminator="\n")

    def to_csv(self):
        """:meth:`table` as CSV text."""
        return table_csv(self.table())

    def outputs(self) -> list:
        figures = [FigureFile(f"reliability_noise_{sigma:g}", f"reliability_noise_{sigma:g}.png", "reliability_figure",
                              (self,), {"noise": sigma}, dpi=120) for sigma in self.noise_levels]
        return [*figures, self.table()]

    def markdown(self) -> str:
        """The report: the settings, then one Table 3.1 layout per noise level."""
        sections = [f"# Reliability study of {self.source}\n",
                    f"{self.trials} trials per cell, seed {self.seed}, give up after {self.give_up:g} s, "
                    f"{self.candidates_per_trial} candidate switching instants per trial; cells are reliability / "
                    "mean switching time [s]."
                    + (f" Each ball has its own restitution e ~ N({self.selection.get('restitution')}, "
                       f"{self.restitution_spread:g}^2), looked up on the nearest restitution slice."
                       if self.restitution_spread else "") + "\n"]
        sections += [f"## Measurement noise sigma = {sigma:g} (m, m/s)\n\n{self.to_markdown(sigma)}\n"
                     for sigma in self.noise_levels]
        return "\n".join(sections)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def _check_noise(noise_levels):
    try:
        levels = [float(s) for s in noise_levels]
    except (TypeError, ValueError):
        levels = []
    if not levels:
        raise BasinAtlasError(f"noise_levels={noise_levels!r} must be a non-empty list of finite standard "
                              "deviations >= 0 (m and m/s), e.g. (0.0, 1e-3)")
    for s in levels:
        if not np.isfinite(s) or s < 0:
            raise BasinAtlasError(f"noise_levels={list(noise_levels)!r}: noise level {s!r} is invalid; each must be a "
                                  "finite standard deviation >= 0 (m and m/s)")
    return levels


def reliability_study(
    atlas,
    *,
    trials=100,
    seed=0,
    noise_levels=(0.0,),
    orbits=EVALUATION_ORBITS,
    methods=EVALUATION_METHODS,
    give_up=300.0,
    options=None,
    progress=False,
    restitution_spread=0.0,
    **parameters,
):
    """Run the reliability study on ``atlas`` (one parameter set; every phase the atlas holds).

    Args:
        trials: number of seeded single-ball trials (the same for every orbit and method).
        seed: seed of the initial states and the noise draws.
        noise_levels: standard deviations sigma of the measurement noise [m and m/s].
        orbits, methods: which cells to run; methods are the atlas classifiers plus "direct".
        give_up: a trial that has not switched this long [s] after the chaos start fails.
        options: the classifier options, a :class:`atlas.query.QueryOptions` (None: the defaults).
        progress: draw a ``tqdm.auto`` progress bar over the (noise level, method) cells; needs the
            optional tqdm (without it the study runs without a bar).
        restitution_spread: standard deviation of each trial ball's own restitution around the
            selected e (>= 0; needs an atlas over the ball's restitution, see the module docstring).
        **parameters: exact parameter coordinates selecting the slice (when an axis is swept).

    Returns:
        :class:`ReliabilityStudy`.
    """
    started = time.perf_counter()
    trials = check_int("trials", trials, 1)
    seed = check_int("seed", seed, 0)
    options = query_options(options)  # validated before any simulation
    give_up = check_range("give_up", give_up, 0.0)
    levels = _check_noise(noise_levels)
    for name, names, valid in (("methods", methods, EVALUATION_METHODS),
                               ("orbits", orbits, EVALUATION_ORBITS)):
        if isinstance(names, str) or not len(names):
            raise BasinAtlasError(f"{name}={names!r} must be a non-empty list of names, e.g. {list(valid)}")
    methods = [check_decision_method(m) for m in methods]
    for orbit in orbits:
        kernels.orbit_codes(orbit)
    spread = check_range("restitution_spread", restitution_spread, 0.0, low_open=False)
    phases = [float(p) for p in np.atleast_1d(atlas.dataset["phase"].values)]
    slices = [atlas.slice(phase=phase, **parameters) for phase in phases]
    params, settings = atlas_model(atlas, slices[0].selection)
    switches = [SwitchPoint(params, settings, phase) for phase in phases]

    rng = np.random.default_rng(seed)
    x0 = -params.stroke + rng.uniform(0.05, 1.0, trials)  # dropped 5 cm - 1 m above the chaos bottom
    v0 = rng.uniform(-2.0, 2.0, trials)
    restitution = _trial_restitutions(atlas, params, spread, seed, trials)
    chaos = chaos_from_bottom(params, 0.0)
    times, phase_index = switch_candidates(0.0, chaos.period, phases, give_up)
    balls = kernels.BallStates(0.0, x0, v0, params.restitution if restitution is None else restitution)
    true_x, true_v, _ = balls.sample(chaos, times)
    candidates = TrialSet(times, phase_index, true_x, true_v, switches, restitution)
    groups = _slice_groups(atlas, phases, parameters, restitution, slices)
    logger.info("reliability study: %d trials x %d candidates, %d phase(s)", trials, times.size, len(phases))

    cells = {}
    seen = None  # (noise number, measured x, measured v): one noise draw serves every method
    all_cells = progress_bar(itertools.product(enumerate(levels), methods), progress=progress,
                             total=len(levels) * len(methods), description="reliability", unit="cell")
    for (noise_number, sigma), method in all_cells:
        if seen is None or seen[0] != noise_number:
            noise_rng = np.random.default_rng([seed, noise_number])
            seen = (noise_number, true_x + sigma * noise_rng.standard_normal(true_x.shape),
                    true_v + sigma * noise_rng.standard_normal(true_v.shape))
        accepted = {orbit: np.zeros(true_x.shape, dtype=bool) for orbit in orbits}
        for rows_of, group_slices in groups:  # the trials looked up on one restitution slice
            part = acceptance(method, orbits, group_slices, switches, seen[1][rows_of], seen[2][rows_of], phase_index,
                              options=options, restitution=None if restitution is None else restitution[rows_of])
            for orbit in orbits:
                accepted[orbit][rows_of] = part[orbit]
        for orbit in orbits:
            outcome = verify_switches(candidates, accepted[orbit], kernels.orbit_codes(orbit))
            cells[noise_number, orbit, method] = _row(orbit, method, sigma, outcome, give_up)
    rows = [cells[number, orbit, method] for number in range(len(levels)) for orbit in orbits for method in methods]
    wall = time.perf_counter() - started
    logger.info("reliability study done in %.1f s", wall)
    return ReliabilityStudy(rows, trials, seed, give_up, dict(slices[0].selection), times.size, wall,
                            source=atlas.location, restitution_spread=spread)


def _trial_restitutions(atlas, params, spread, seed, trials):
    """Each trial ball's own e (None without a spread): N(e, spread^2) around the selected e, in (0, 1)."""
    if spread == 0.0:
        return None
    if atlas.dataset.attrs.get("design_restitution") is None or "restitution" not in atlas.dataset.dims:
        raise BasinAtlasError(
            f"restitution_spread={spread!r} needs an atlas over the ball's own restitution (a [sweep] of "
            "model.restitution with [model] design_restitution, as the built-in spec 'planner'); "
            f"{atlas.location} has none")
    drawn = params.restitution + spread * np.random.default_rng([seed, 2**31]).standard_normal(trials)
    if np.any((drawn <= 0) | (drawn >= 1)):
        raise BasinAtlasError(f"restitution_spread={spread!r} drew restitutions outside (0, 1) around "
                              f"{params.restitution}; give a spread well below the distance to 0 and 1")
    axis = np.asarray(atlas.dataset["restitution"].values, dtype=float)
    outside = int(np.count_nonzero((drawn < axis.min()) | (drawn > axis.max())))
    if outside:
        logger.warning("%d of %d trial balls have e outside the atlas's restitution axis [%g, %g]; they are looked "
                       "up on its end slice", outside, trials, axis.min(), axis.max())
    return drawn


def _slice_groups(atlas, phases, parameters, restitution, slices):
    """``[(trial indices, per-phase slices)]``: with own restitutions, the trials nearest each restitution slice."""
    if restitution is None:
        return [(slice(None), slices)]
    axis = np.asarray(atlas.dataset["restitution"].values, dtype=float)
    nearest = np.abs(restitution[:, None] - axis[None, :]).argmin(axis=1)
    other = {k: v for k, v in parameters.items() if k != "restitution"}
    return [(np.flatnonzero(nearest == s), [atlas.slice(phase=phase, restitution=float(axis[s]), **other)
                                            for phase in phases])
            for s in np.unique(nearest)]


def _row(orbit, method, sigma, outcome, give_up):
    """The cell of ``orbit`` and ``method`` at noise ``sigma`` from its :class:`atlas.switching.SwitchOutcome`
    (the true states verified against ``orbit``'s codes, as :func:`atlas.switching.accepts` counts them)."""
    return ReliabilityRow(
        orbit=orbit,
        method=method,
        noise=sigma,
        trials=outcome.trials,
        switched=outcome.switched,
        verified=outcome.verified,
        reliability=outcome.reliability,
        mean_switch_time=outcome.mean_switch_time,
        median_switch_time=outcome.median_switch_time,
        gave_up=outcome.trials - outcome.switched,
        give_up_time=give_up,
    )
