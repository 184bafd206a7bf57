"""Local and non-local stability of the stabilizing trajectory's orbits (thesis Chapter 4), and orbit continuation.

The study computes, and its result renders as:

- **continuation branches** (``branches.zarr``, ``continuation.png``): each fixed point of the
  catalogue (P11, P12, P13, P21) continued by Newton on the exact impact map over each parameter
  of the spec (a_p, e, h1, c), both ways from the spec's value, with |lambda| along the branch and
  the located folds (+1) and period doublings (-1) (:mod:`kernels.continuation`);
- **local stability** (``local_stability.png``, thesis Fig. 4.2): the largest |lambda| of (4.17)
  against a_p, the eigenvalues of central-difference Jacobians of the simulated map at the P11
  fixed point, and the continuation branch, with the stable interval marked;
- **non-local basins on the impact piece** (``impact_basins.zarr``, ``impact_basins.png``,
  thesis Sec. 4.2, Fig. 4.3) for every orbit, in the normalised coordinates (tau, w), converged
  after 10, 20, 50 and 100 iterations (:mod:`kernels.impact_basin`);
- **Chapter 3 against Chapter 4 switching** (``switching.csv``, Table 3.1 layout;
  :mod:`atlas.chapter_switching`): seeded balls on
  the chaos trajectory; Chapter 3 switches at chaos bottom points when an interpolation method
  (NNA, WAA, CA, RA of MODEL.md section 6) puts the state in the wanted orbit's basin on the
  bottom-phase basin grid; Chapter 4 switches at any of ``phases`` instants per chaos period when
  the same method puts the ball's first impact after the join, in (tau, w), in the orbit's
  impact-piece basin (converged within the largest iteration count).  Each switch is verified by simulating the true
  state (MODEL.md section 4); reliability and mean switching time are those of Table 3.1.
- ``stability.md`` lists every figure and number.

:func:`stability_study` computes a :class:`StabilityResult` and writes nothing; :func:`atlas.report.write_result`
renders it (:func:`atlas.studies.run_stability_study` does both).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..kernels.catalogue import map_jacobian
from ..kernels.chaos import stability_limit
from ..kernels.continuation import (
    BRANCH_PARAMETERS,
    FIXED_POINT_ORBITS,
    OrbitNotFound,
    continue_orbit,
    orbit_fixed_point,
)
from ..kernels.designs import StabilizingDesign
from ..kernels.errors import BasinAtlasError
from ..kernels.impact_basin import impact_basin_kernel
from ..kernels.labels import ORBIT_FAMILIES
from ..kernels.params import check_int, check_range
from .chapter_switching import SWITCHING_COLUMNS, SWITCHING_KEYS, SWITCHING_METHODS, switching_comparison
from .cycles import cycle_states
from .results import DataFile, FigureFile, Table, file_names
from .study_spec import StudySpec
from .switching import progress_bar

__all__ = ["STABILITY_KEYS", "SWITCHING_KEYS", "SWITCHING_METHODS", "StabilityResult", "analytic_modulus",
           "branches_dataset", "basins_dataset", "finite_difference_moduli", "impact_piece_basins",
           "stability_branches", "stability_markdown", "stability_study", "switching_comparison"]  # fmt: skip

logger = logging.getLogger(__name__)

#: The ``[stability]`` section of a study spec, with its defaults.
STABILITY_KEYS = {
    "parameters": list(BRANCH_PARAMETERS),
    "impact_acceleration": [-12.0, -0.5],  # continuation range [m/s^2] (from the spec's value both ways)
    "restitution": [0.3, 0.97],
    "apex_height": [0.02, 0.3],            # [m]
    "start_velocity_factor": [1.05, 5.0],
    "steps": 400,                          # continuation steps each way
    "fd_points": 25,                       # a_p values of the finite-difference eigenvalues
    "epsilon": 1e-3,                       # convergence |tau| + |w| < epsilon [s] (4.23)
    "iterations": [10, 20, 50, 100],
    "tau_points": 161,
    "w_points": 161,
    "w_range": 0.12,                       # |w| <= w_range [s] (w = dv / g)
}


def analytic_modulus(acceleration, restitution, gravity):
    """Largest |lambda| of (4.17) at paddle accelerations ``acceleration`` [m/s^2] (array)."""
    a = np.asarray(acceleration, dtype=float)
    b = gravity + a * (1 + restitution) ** 2 + gravity * restitution**2
    disc = (b * b - 4 * restitution**2 * gravity**2).astype(complex)
    roots = np.stack([(b + np.sqrt(disc)) / (2 * gravity), (b - np.sqrt(disc)) / (2 * gravity)])
    return np.max(np.abs(roots), axis=0)


# ----------------------------------------------------------------------------------- continuation


def stability_branches(params, section, *, progress=False):
    """Every (orbit, parameter, direction) branch: a list of :class:`kernels.continuation.Branch`, and failures."""
    steps = check_int("steps", section["steps"], 2)
    branches, failures = [], []
    jobs = [(orbit, parameter) for orbit in FIXED_POINT_ORBITS for parameter in section["parameters"]]
    for orbit, parameter in progress_bar(jobs, progress=progress, description="continuation", unit="branch"):
        if parameter not in BRANCH_PARAMETERS:
            raise BasinAtlasError(f"[stability] parameters: {parameter!r} cannot be continued; choose from "
                                  f"{list(BRANCH_PARAMETERS)}")  # fmt: skip
        try:
            start = orbit_fixed_point(params, orbit)
        except OrbitNotFound as error:
            failures.append(f"{orbit}: {error}")
            continue
        base = getattr(params, parameter)
        low, high = (float(v) for v in section[parameter])
        for end in (low, high):
            if (end - base) == 0:
                continue
            values = np.linspace(base, end, steps)
            try:
                branches.append(continue_orbit(start, parameter, values, params, name=orbit))
            except OrbitNotFound as error:
                failures.append(str(error))
    return branches, failures


def branches_dataset(branches):
    """The branches as one xarray Dataset: dimension ``branch`` x ``step`` (NaN-padded)."""
    import xarray as xr

    n = max(b.values.size for b in branches)

    def pad(values):
        out = np.full(n, np.nan)
        out[: values.size] = values
        return out

    data = {
        "value": [pad(b.values) for b in branches],
        "time": [pad(b.times) for b in branches],
        "velocity_before": [pad(b.velocities_before) for b in branches],
        "modulus": [pad(b.modulus) for b in branches],
        "fold_test": [pad(b.fold) for b in branches],
        "flip_test": [pad(b.flip) for b in branches],
    }
    return xr.Dataset(
        {key: (("branch", "step"), np.array(rows)) for key, rows in data.items()},
        coords={
            "orbit": ("branch", [b.name for b in branches]),
            "parameter": ("branch", [b.parameter for b in branches]),
            "end_value": ("branch", [b.end_value for b in branches]),
            "end_reason": ("branch", [b.end_reason or "none" for b in branches]),
        },
        attrs={"events": "; ".join(f"{b.name} over {b.parameter}: {e.kind} at {e.value!r} (|bracket| {e.bracket:.1e})"
                                   for b in branches for e in b.events) or "none"},  # fmt: skip
    )


def finite_difference_moduli(params, accelerations):
    """Largest |lambda| of the central-difference Jacobian of the simulated map at the P11 fixed point, per a_p."""
    out = []
    for a in accelerations:
        p = params.replace(impact_acceleration=float(a))
        try:
            design = StabilizingDesign(p)
        except BasinAtlasError:
            out.append(np.nan)
            continue
        jac = map_jacobian(design, 0.0, -p.gravity * design.period / 2)
        out.append(float(np.max(np.abs(np.linalg.eigvals(jac)))))
    return np.array(out)


# ------------------------------------------------------------------------------ impact-piece basins


@dataclass
class ImpactBasin:
    """One orbit's impact-piece basin: ``iterations[i, j]`` at (taus[i] [s], ws[j] [s]); codes of kernels.impact_basin."""

    orbit: str
    point: object
    taus: np.ndarray
    ws: np.ndarray
    iterations: np.ndarray
    windows: np.ndarray
    epsilon: float

    def converged(self, within):
        return (self.iterations >= 0) & (self.iterations <= within)

    def lookup(self, tau, w, within):
        """NNA: whether the nearest grid point of each (tau, w) converged within ``within`` iterations."""
        tau, w = np.asarray(tau, dtype=float), np.asarray(w, dtype=float)
        dt, dw = self.taus[1] - self.taus[0], self.ws[1] - self.ws[0]
        i = np.rint((tau - self.taus[0]) / dt)
        j = np.rint((w - self.ws[0]) / dw)
        inside = np.isfinite(i) & np.isfinite(j) & (i >= 0) & (i < self.taus.size) & (j >= 0) & (j < self.ws.size)
        result = np.zeros(tau.shape, dtype=bool)
        ii, jj = i[inside].astype(int), j[inside].astype(int)
        result[inside] = self.converged(within)[ii, jj]
        return result


def _windows(design, times):
    """The [start, end] of the trajectory pieces holding each impact time (phase-0 frame)."""
    table = design.trajectory.kernel_args()[0]
    windows = []
    for t in times:
        s = design.trajectory.start_time + (t - design.trajectory.start_time) % design.period
        for row in table:
            if row[0] <= s <= row[0] + row[1]:
                windows.append((row[0], row[0] + row[1]))
                break
    return np.unique(np.array(windows), axis=0)


def impact_piece_basins(params, settings, section):
    """Every orbit's :class:`ImpactBasin` (thesis Fig. 4.3, for every orbit), and failures."""
    design = StabilizingDesign(params)
    epsilon = check_range("epsilon", section["epsilon"], 0.0)
    iterations = [check_int("iterations", n, 1) for n in section["iterations"]]
    n_tau = check_int("tau_points", section["tau_points"], 2)
    n_w = check_int("w_points", section["w_points"], 2)
    w_range = check_range("w_range", section["w_range"], 0.0)
    basins, failures = [], []
    for orbit in FIXED_POINT_ORBITS:
        try:
            point = orbit_fixed_point(params, orbit)
        except OrbitNotFound as error:
            failures.append(f"{orbit}: {error}")
            continue
        times, befores = cycle_states(design, point)
        windows = _windows(design, times)
        first = _windows(design, times[:1])[0]
        taus = np.linspace(first[0] - times[0], first[1] - times[0], n_tau)
        ws = np.linspace(-w_range, w_range, n_w)
        out = np.empty((n_tau, n_w), np.int16)
        impact_basin_kernel(design.trajectory.kernel_args(), params.gravity, params.restitution, settings.rest_interval,
                            settings.height_limit, design.period, times, befores, windows, taus, ws, epsilon,
                            max(iterations), out)  # fmt: skip
        basins.append(ImpactBasin(orbit, point, taus, ws, out, windows, epsilon))
    return basins, failures


def basins_dataset(basins, iterations):
    import xarray as xr

    variables = {}
    for basin in basins:
        variables[f"{basin.orbit}_iterations"] = ((f"{basin.orbit}_tau", f"{basin.orbit}_w"), basin.iterations,
                                                  {"long_name": "iterations to |tau| + |w| < epsilon; -1 never, "
                                                                "-2 left the pieces, -3 not an impact"})  # fmt: skip
        for n in iterations:
            variables[f"{basin.orbit}_fraction_{n}"] = ((), float(basin.converged(n).mean()))
    coords = {}
    for basin in basins:
        coords[f"{basin.orbit}_tau"] = (f"{basin.orbit}_tau", basin.taus, {"units": "s"})
        coords[f"{basin.orbit}_w"] = (f"{basin.orbit}_w", basin.ws, {"units": "s"})
    return xr.Dataset(variables, coords=coords, attrs={"epsilon": basins[0].epsilon if basins else math.nan,
                                                         "iterations": list(iterations)})  # fmt: skip


# ---------------------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class StabilityResult:
    """Everything :func:`stability_study` computed (SI units; ``seconds`` its run time), for the spec's ``params``.

    Renders (:func:`atlas.report.write_result`) as ``branches.zarr`` and ``continuation.png`` (when a branch was
    continued), ``local_stability.png``, ``impact_basins.zarr`` and ``impact_basins.png`` (when a basin was
    computed), ``switching.csv`` (when the comparison ran) and ``stability.md``; ``files`` names what
    :func:`atlas.studies.run_stability_study` wrote (empty until then).
    """

    branches: list
    failures: list
    fd_accelerations: np.ndarray
    fd_moduli: np.ndarray
    basins: list
    switching: list
    seconds: float
    params: Any = None
    iterations: tuple = ()
    files: Mapping[str, Path] = dataclasses.field(default_factory=dict)
    report_name: str = "stability.md"

    def outputs(self) -> list:
        outputs = []
        if self.branches:
            outputs += [DataFile("branches", "branches.zarr", branches_dataset(self.branches)),
                        FigureFile("continuation figure", "continuation.png", "branch_figure", (self.branches,))]
        p11 = [b for b in self.branches if b.name == "P11" and b.parameter == "impact_acceleration"]
        outputs.append(FigureFile("local stability figure (Fig. 4.2)", "local_stability.png", "local_stability_figure",
                                  (self.params, self.fd_accelerations, self.fd_moduli, p11, analytic_modulus)))
        if self.basins:
            outputs += [DataFile("impact-piece basins", "impact_basins.zarr", basins_dataset(self.basins, self.iterations)),
                        FigureFile("impact-piece basins figure (Fig. 4.3)", "impact_basins.png", "impact_basins_figure",
                                   (self.basins, list(self.iterations)))]
        if self.switching:
            outputs.append(Table("switching comparison", "switching", [dataclasses.asdict(r) for r in self.switching],
                                 columns=SWITCHING_COLUMNS))
        return outputs

    def markdown(self) -> str:
        return stability_markdown(self, self.params, list(self.iterations))

    def to_json(self) -> dict:
        return {"failures": self.failures, "seconds": self.seconds, "iterations": list(self.iterations),
                "branches": [{"orbit": b.name, "parameter": b.parameter, "end_value": b.end_value,
                              "end_reason": b.end_reason,
                              "events": [{"kind": e.kind, "value": e.value, "stable_side": e.stable_side}
                                         for e in b.events]} for b in self.branches],
                "impact_basins": {basin.orbit: {str(n): float(basin.converged(n).mean()) for n in self.iterations}
                                  for basin in self.basins},
                "switching": [dataclasses.asdict(r) for r in self.switching]}


def stability_study(spec: StudySpec, *, progress=False, switching=True) -> StabilityResult:
    """The whole study of the module docstring for ``spec`` (its model, ``[stability]`` and ``[switching]``)."""
    started = time.perf_counter()
    params, settings = spec.params, spec.settings
    section = spec.section("stability")
    branches, failures = stability_branches(params, section, progress=progress)
    limit = stability_limit(params.restitution, params.gravity)
    fd_a = np.linspace(-1.2 * limit, -0.5, check_int("fd_points", section["fd_points"], 2))
    fd_m = finite_difference_moduli(params, fd_a)
    basins, basin_failures = impact_piece_basins(params, settings, section)
    failures += basin_failures
    iterations = tuple(int(n) for n in section["iterations"])
    rows = []
    if switching:
        rows = switching_comparison(params, settings, basins, spec.section("switching"), max(iterations),
                                    progress=progress)  # fmt: skip
    return StabilityResult(branches, failures, fd_a, fd_m, basins, rows, time.perf_counter() - started, params,
                           iterations)


def stability_markdown(result, params, iterations):
    """The ``stability.md`` report: the stable interval, branches, basin fractions, switching, failures, files."""
    g, e = params.gravity, params.restitution
    limit = stability_limit(e, g)
    lines = ["# Local and non-local stability (thesis Chapter 4)", "",
             f"Stable interval of (4.17): {-limit:.6f} < a_p < 0 m/s^2 (e = {e:g}).", "",
             "## Continuation branches", "", "| orbit | parameter | from | to | events | end |", "|---|---|---|---|---|---|"]  # fmt: skip
    for b in result.branches:
        events = "; ".join(f"{ev.kind} at {ev.value:.9g} (stable {ev.stable_side})" for ev in b.events) or "–"
        end = f"{b.end_value:.9g}: {b.end_reason}" if b.end_reason else "–"
        lines.append(f"| {b.name} | {b.parameter} | {b.values[0]:.6g} | {b.values[-1]:.6g} | {events} | {end} |")
    lines += ["", "## Impact-piece basins (fraction of the (tau, w) grid converged within N iterations)", "",
              "| orbit | " + " | ".join(f"N = {n}" for n in iterations) + " |", "|---|" + "---|" * len(iterations)]
    for basin in result.basins:
        lines.append(f"| {basin.orbit} | " + " | ".join(f"{basin.converged(n).mean():.4f}" for n in iterations) + " |")
    if result.switching:
        methods = list(dict.fromkeys(r.method for r in result.switching))
        columns = [(chapter, method) for chapter in (3, 4) for method in methods]
        lines += ["", "## Switching: Chapter 3 (bottom points, bottom-phase grid) vs Chapter 4 (anywhere, "
                  "impact-piece basin)", "", "reliability / mean switching time [s], as in Table 3.1", "",
                  "| orbit | " + " | ".join(f"Ch. {c} {m.upper()}" for c, m in columns) + " |",
                  "|---|" + "---|" * len(columns)]  # fmt: skip
        for orbit in ORBIT_FAMILIES:
            cells = []
            for chapter, method in columns:
                row = next((r for r in result.switching if (r.chapter, r.orbit, r.method) == (chapter, orbit, method)),
                           None)  # fmt: skip
                mean = "–" if row is None or math.isnan(row.mean_switch_time) else f"{row.mean_switch_time:.1f}"
                cells.append("–" if row is None else f"{row.reliability:.2f} / {mean}")
            lines.append(f"| {orbit} | " + " | ".join(cells) + " |")
    lines += ["", "## Failures", ""] + ([f"- {f}" for f in result.failures] or ["- none"])
    files = {**file_names(result.outputs()), "summary": result.report_name}
    lines += ["", "## Files", ""] + [f"- {name}: {file}" for name, file in files.items()]
    lines += ["", f"Computed in {result.seconds:.1f} s."]
    return "\n".join(lines) + "\n"

