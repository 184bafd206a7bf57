"""Seeded runs of one ball on the chaos stroke: the sensitivity to a tiny change (thesis Fig. 3.10) and the
Lyapunov exponents of the impact map over the chaos acceleration a_c.

The numerics live in :mod:`kernels.chaos`; these functions choose the runs and tabulate them for the attractor
study (:mod:`atlas.attractor`). Every random choice (a ball's starting height) comes from the generator passed
in, so a seed reproduces every number.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..kernels import BallStates, ModelParameters, chaos_trajectory, impact_sequence
from ..kernels.chaos import lyapunov_exponents
from .switching import progress_bar

__all__ = [
    "LYAPUNOV_RUNS",
    "LYAPUNOV_TRANSIENT",
    "SENSITIVITY_PERTURBATION",
    "SEPARATION_DISTANCE",
    "START_HEIGHTS",
    "lyapunov_sweep",
    "sensitivity_runs",
    "start_height",
]

logger = logging.getLogger(__name__)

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
#: Independent balls (starting heights) per a_c in the Lyapunov sweep ...
LYAPUNOV_RUNS = 3
#: ... each discarding this many impacts before averaging.
LYAPUNOV_TRANSIENT = 1_000


def start_height(rng: np.random.Generator) -> float:
    """A starting height [m] drawn from :data:`START_HEIGHTS` (a ball falls from rest from it at t = 0)."""
    return float(rng.uniform(*START_HEIGHTS))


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
    warm = impact_sequence(trajectory, start_height(rng), 0.0, restitution=e, gravity=g, max_impacts=burn_in,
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
        estimates = [lyapunov_exponents(trajectory, start_height(rng), 0.0, restitution=parameters.restitution,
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
