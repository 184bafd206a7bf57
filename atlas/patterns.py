"""Every juggling pattern of 1-4 balls: success rate and time to pattern within the thesis's 5 minutes.

There are 125 multisets of 1 to 4 orbits drawn from the five (P13 counts as one): 5 + 15 + 35 + 70.
Each is planned with ``seeds`` seeds; a seed succeeds when the pattern is verified within
``give_up`` seconds of chaos ("reasonable time", thesis 3.4.1).
"""

import dataclasses
import itertools
import logging
import math
import multiprocessing
import time

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.params import check_int
from .planner import MAX_BALLS, PATTERN_ORBITS, plan
from .query import open_atlas
from .results import FigureFile, Table, markdown_table, table_csv
from .switching import DEFAULT_PLANNER_METHOD, progress_bar

__all__ = ["PatternRow", "PatternStudy", "all_patterns", "pattern_study"]

logger = logging.getLogger(__name__)


def all_patterns(max_balls=4):
    """The multisets of 1..max_balls orbits from :data:`PATTERN_ORBITS`, in a stable order."""
    max_balls = check_int("max_balls", max_balls, 1, MAX_BALLS)
    return [combo for n in range(1, max_balls + 1) for combo in itertools.combinations_with_replacement(PATTERN_ORBITS, n)]


@dataclasses.dataclass(frozen=True)
class PatternRow:
    """One multiset: success rate over the seeds and the distribution of the time to pattern [s] of successes."""

    pattern: tuple
    seeds: int
    successes: int
    success_rate: float
    median_time: float
    p90_time: float
    mean_time: float
    mean_retries: float


@dataclasses.dataclass(frozen=True)
class PatternStudy:
    """One :class:`PatternRow` per pattern, the planner's method, seeds per pattern, give-up time [s], run time [s].

    Renders (:func:`atlas.report.write_result`) as ``patterns.md``, ``patterns.csv`` and the heatmap
    ``patterns.png`` (:func:`atlas.figures.patterns_figure`).
    """

    rows: list
    method: str
    seeds: int
    give_up: float
    wall_time: float
    report_name: str = "patterns.md"

    def to_markdown(self):
        """The table: success rate, median and 90% time to pattern [s], mean retries per pattern."""
        cells = []
        for r in self.rows:
            med = "–" if math.isnan(r.median_time) else f"{r.median_time:.1f}"
            p90 = "–" if math.isnan(r.p90_time) else f"{r.p90_time:.1f}"
            cells.append([",".join(r.pattern), f"{r.success_rate:.2f}", med, p90, f"{r.mean_retries:.1f}"])
        return "\n".join(markdown_table(["pattern", "success rate", "median t [s]", "90% t [s]", "mean retries"],
                                         cells))

    def table(self) -> Table:
        """Every row: ``patterns.csv`` (times in seconds)."""
        rows = [{"pattern": ",".join(r.pattern), "seeds": r.seeds, "successes": r.successes,
                 "success_rate": r.success_rate, "median_time_s": r.median_time, "p90_time_s": r.p90_time,
                 "mean_time_s": r.mean_time, "mean_retries": r.mean_retries} for r in self.rows]
        return Table("table", "patterns", rows, columns=["pattern", "seeds", "successes", "success_rate", "median_time_s",
                                                       "p90_time_s", "mean_time_s", "mean_retries"],
                     line_terminator="\n")

    def to_csv(self):
        """:meth:`table` as CSV text."""
        return table_csv(self.table())

    def outputs(self) -> list:
        return [self.table(), FigureFile("figure", "patterns.png", "patterns_figure", (self,), dpi=120)]

    def markdown(self) -> str:
        return (f"# All patterns, method {self.method.upper()}, {self.seeds} seeds, give up {self.give_up:g} s\n\n"
                f"{self.to_markdown()}\n")

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def pattern_study(atlas, *, seeds=20, method=DEFAULT_PLANNER_METHOD, give_up=300.0, patterns=None, progress=False,
                  processes=1, **plan_options):
    """Plan every pattern with seeds ``0..seeds-1`` and summarise each pattern's successes.

    Args:
        atlas: an opened :class:`atlas.Atlas`.
        seeds: seeds per pattern, >= 1.
        method, give_up, **plan_options: passed to :func:`atlas.planner.plan` (``ideal=True`` gives
            the ideal planner).
        patterns: multisets of orbit names; default :func:`all_patterns` (the 125 of 1-4 balls).
        progress: draw a ``tqdm.auto`` progress bar over the patterns (one tick per finished
            pattern); needs the optional tqdm (without it the study runs without a bar).  A callable
            is also accepted: it is called with each finished :class:`PatternRow` instead of drawing
            a bar.
        processes: plan in a pool of this many processes (each opens the atlas from its
            location); 1 plans in this process.  The rows are the same either way.

    Returns:
        :class:`PatternStudy`, one row per pattern in the order given.
    """
    started = time.perf_counter()
    seeds = check_int("seeds", seeds, 1)
    processes = check_int("processes", processes, 1, 256)
    patterns = list(all_patterns() if patterns is None else patterns)
    if not patterns:
        raise BasinAtlasError("patterns=[] holds no pattern; pass multisets of orbit names, or None for all "
                              f"{len(all_patterns())} patterns of 1-{MAX_BALLS} balls")
    on_row = progress if callable(progress) else None
    rows = []
    options = {"method": method, "give_up": give_up, **plan_options}
    pool = _pool(atlas, processes) if processes > 1 else None
    try:
        for pattern in progress_bar(patterns, progress=bool(progress) and on_row is None, total=len(patterns),
                                    description="patterns", unit="pattern"):
            jobs = [(tuple(pattern), seed, options) for seed in range(seeds)]
            results = pool.map(_planned, jobs) if pool is not None else [_summary(plan(atlas, p, seed=s, **o))
                                                                           for p, s, o in jobs]
            rows.append(_row(pattern, seeds, results))
            if on_row is not None:
                on_row(rows[-1])
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    wall = time.perf_counter() - started
    logger.info("pattern study: %d patterns x %d seeds in %.1f s", len(rows), seeds, wall)
    return PatternStudy(rows, "ideal" if plan_options.get("ideal") else method, seeds, give_up, wall)


_POOL_ATLAS = None


def _pool(atlas, processes):
    location = getattr(atlas, "location", None)
    if location is None:
        raise BasinAtlasError("processes > 1 needs an atlas opened from a path or URL (its location), "
                              f"got {atlas!r}; open it with basin_atlas.open(path)")
    return multiprocessing.get_context("spawn").Pool(processes, initializer=_open_pool_atlas, initargs=(str(location),))


def _open_pool_atlas(location):
    global _POOL_ATLAS
    _POOL_ATLAS = open_atlas(location)


def _planned(job):
    pattern, seed, options = job
    return _summary(plan(_POOL_ATLAS, pattern, seed=seed, **options))


def _summary(result):
    """What a row needs of one plan: success, time to pattern [s], retries."""
    return result.success, result.time_to_pattern, result.retries


def _row(pattern, seeds, results):
    """The :class:`PatternRow` of one pattern's ``(success, time to pattern, retries)`` per seed."""
    times = np.array([t for ok, t, _ in results if ok])
    return PatternRow(
        pattern=tuple(pattern),
        seeds=seeds,
        successes=int(times.size),
        success_rate=times.size / seeds,
        median_time=float(np.median(times)) if times.size else math.nan,
        p90_time=float(np.quantile(times, 0.9)) if times.size else math.nan,
        mean_time=float(times.mean()) if times.size else math.nan,
        mean_retries=float(np.mean([r for _, _, r in results])),
    )
