"""Chapter 3 against Chapter 4 switching (thesis Table 3.1 layout), for the stability study (:mod:`atlas.stability`).

Seeded balls on the chaos trajectory. Chapter 3 switches at chaos bottom points when an interpolation
method (NNA, WAA, CA, RA of MODEL.md section 6) puts the state in the wanted orbit's basin on the
bottom-phase basin grid; Chapter 4 switches at any of ``phases`` instants per chaos period when the same
method puts the ball's first impact after the join, in (tau, w), in the orbit's impact-piece basin
(converged within ``within`` iterations). Each switch is verified by simulating the true state (MODEL.md
section 4); reliability and mean switching time are those of Table 3.1. The orbits compared, and the label
codes that verify each, are the orbit families (kernels.labels.ORBIT_FAMILIES).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..kernels import labels as L
from ..kernels.designs import CHAOS_BOTTOM_PHASE, StabilizingDesign
from ..kernels.errors import BasinAtlasError
from ..kernels.impact_basin import first_impact_kernel
from ..kernels.interpolate import METHOD_IDS, classify_batch, membership_table
from ..kernels.labels import ORBIT_FAMILIES
from ..kernels.params import check_int, check_range
from .query import CA_THICKNESS_FRACTION, QueryOptions
from .switching import (
    CLASSIFIER_METHODS,
    SwitchPoint,
    TrialSet,
    chaos_from_bottom,
    progress_bar,
    switch_candidates,
    verify_switches,
)

__all__ = ["SWITCHING_COLUMNS", "SWITCHING_KEYS", "SWITCHING_METHODS", "SwitchingRow", "switching_comparison"]

#: The ``[switching]`` section: the Chapter 3 vs Chapter 4 comparison.
SWITCHING_KEYS = {
    "trials": 100,
    "seed": 0,
    "give_up": 60.0,        # [s] after the chaos start
    "phases": 20,           # Chapter 4 candidate instants per chaos period
    "grid": 256,            # Chapter 3 bottom-phase basin grid, grid x grid points (MODEL.md section 5)
    "methods": list(CLASSIFIER_METHODS),  # the atlas's interpolation methods (MODEL.md section 6), Table 3.1
}
#: Methods the comparison can use on both grids: the atlas's classifiers.
SWITCHING_METHODS = CLASSIFIER_METHODS
#: The columns of ``switching.csv``: the fields of :class:`SwitchingRow`.
SWITCHING_COLUMNS = ("chapter", "orbit", "method", "trials", "switched", "verified", "reliability", "mean_switch_time")



@dataclass
class SwitchingRow:
    """One (chapter, orbit, method) cell of the comparison, as a Table 3.1 cell: reliability = verified / trials."""

    chapter: int
    orbit: str
    method: str
    trials: int
    switched: int
    verified: int
    reliability: float
    mean_switch_time: float


def _frame(design, join_time, t_hit):
    """Impact time after the join in the design's phase-0 frame, folded into one period."""
    s = design.bottom_time + (t_hit - join_time)
    return design.trajectory.start_time + (s - design.trajectory.start_time) % design.period


def _grid_members(labels, axis0, axis1, codes, query0, query1, method):
    """Whether ``method`` (an atlas interpolation method) puts each query into the basin of ``codes`` on the grid.

    The grid is ``labels[i, j]`` at (axis0[i], axis1[j]), uniform; unknown answers (off the grid,
    next to OUTSIDE, NaN) count as "no", as a switching decision must.
    """
    member = membership_table(codes)
    d0, d1 = axis0[1] - axis0[0], axis1[1] - axis1[0]
    grid = (float(axis0[0]), float(d0), float(axis1[0]), float(d1))
    options = QueryOptions()
    q0 = np.ascontiguousarray(query0, dtype=np.float64).ravel()
    q1 = np.ascontiguousarray(query1, dtype=np.float64).ravel()
    out_member, out_unknown = np.empty(q0.size, np.bool_), np.empty(q0.size, np.bool_)
    labels = np.ascontiguousarray(labels, dtype=np.int8)
    classify_batch(labels, member, np.zeros_like(labels), grid, q0, q1, METHOD_IDS[method], options.alpha,
                   CA_THICKNESS_FRACTION * math.hypot(d0, d1), options.radius, out_member, out_unknown)  # fmt: skip
    return out_member.reshape(np.shape(query0))


def switching_comparison(params, settings, basins, section, within, *, progress=False):
    """Reliability and mean switching time of Chapter 3 and Chapter 4 switching per orbit and method (module docstring)."""
    trials = check_int("trials", section["trials"], 1)
    give_up = check_range("give_up", section["give_up"], 0.0)
    n_phases = check_int("phases", section["phases"], 1)
    grid_n = check_int("grid", section["grid"], 4)
    methods = list(section["methods"])
    for method in methods:
        if method not in SWITCHING_METHODS:
            raise BasinAtlasError(f"[switching] methods: {method!r} is not one of {list(SWITCHING_METHODS)}")
    rng = np.random.default_rng(check_int("seed", section["seed"], 0))
    x0 = -params.stroke + rng.uniform(0.05, 1.0, trials)  # as the Table 3.1 study draws them
    v0 = rng.uniform(-2.0, 2.0, trials)
    chaos = chaos_from_bottom(params, 0.0)
    design = StabilizingDesign(params)
    by_name = {b.orbit: b for b in basins}
    rows = []
    # Chapter 3: bottom points, the atlas's methods on the bottom-phase basin grid.
    x_grid, v_grid = kernels.default_grid(params, settings, grid_n, grid_n)
    labels, _ = kernels.simulate_tile(x_grid, v_grid, params, CHAOS_BOTTOM_PHASE, settings)
    times3, _ = switch_candidates(0.0, chaos.period, [CHAOS_BOTTOM_PHASE], give_up)
    x3, v3, _ = kernels.BallStates(0.0, x0, v0, params.restitution).sample(chaos, times3)
    bottom_trials = TrialSet(times3, np.zeros(times3.size, int), x3, v3,
                             [SwitchPoint(params, settings, CHAOS_BOTTOM_PHASE)])
    for orbit, codes in ORBIT_FAMILIES.items():
        for method in methods:
            accepted = _grid_members(labels, x_grid, v_grid, codes, x3, v3, method)
            rows.append(_row(3, orbit, method, verify_switches(bottom_trials, accepted, codes)))
    # Chapter 4: any of n_phases instants per chaos period, first impact after the join on the impact piece.
    phases = (np.arange(n_phases) / n_phases).tolist()
    times4, phase_index = switch_candidates(0.0, chaos.period, phases, give_up)
    x4, v4, _ = kernels.BallStates(0.0, x0, v0, params.restitution).sample(chaos, times4)
    switches = [SwitchPoint(params, settings, phase) for phase in phases]
    first_time = np.full(x4.shape, np.nan)
    first_velocity = np.full(x4.shape, np.nan)
    for p, switch in enumerate(progress_bar(switches, progress=progress, description="chapter 4", unit="phase")):
        columns = np.flatnonzero(phase_index == p)
        xs = np.ascontiguousarray(x4[:, columns].ravel())
        vs = np.ascontiguousarray(v4[:, columns].ravel())
        t_hit, v_hit = np.empty(xs.size), np.empty(xs.size)
        first_impact_kernel(switch.paddle.trajectory.kernel_args(), params.gravity, xs, vs, t_hit, v_hit)
        # An impact during the transfer is not on the stabilizing trajectory: no Chapter 4 decision.
        after_join = np.isfinite(t_hit) & (t_hit >= switch.paddle.join_time)
        frame = np.where(after_join, _frame(design, switch.paddle.join_time, np.where(after_join, t_hit, 0.0)), np.nan)
        first_time[:, columns] = frame.reshape(trials, columns.size)
        first_velocity[:, columns] = v_hit.reshape(trials, columns.size)
    phase_trials = TrialSet(times4, phase_index, x4, v4, switches)
    for orbit, codes in ORBIT_FAMILIES.items():
        basin = by_name.get(orbit)
        if basin is None:
            continue
        tau = first_time - basin.point.time
        w = (first_velocity - basin.point.velocity_before) / params.gravity
        converged = np.where(basin.iterations == -3, L.OUTSIDE, basin.converged(within)).astype(np.int8)
        for method in methods:
            accepted = _grid_members(converged, basin.taus, basin.ws, (1,), tau, w, method)
            rows.append(_row(4, orbit, method, verify_switches(phase_trials, accepted, codes)))
    return rows


def _row(chapter, orbit, method, outcome):
    return SwitchingRow(chapter, orbit, method, outcome.trials, outcome.switched, outcome.verified,
                        outcome.reliability, outcome.mean_switch_time)
