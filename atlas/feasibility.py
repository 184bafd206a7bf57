"""The feasibility diagram of thesis Sec. 2.3 (Fig. 2.6): which orbits dropped balls reach, over the paddle frequency.

The paddle frequency 1/xi is swept through the P11 apex height h1 (xi = 2 sqrt(2 h1 / g)), from a
small h1 up to where P13's apex 9 h1 reaches the height limit (thesis 2.20).  At each frequency
``drops`` balls fall from rest from seeded random heights in (0, 2] m onto the stabilizing trajectory
(:func:`kernels.feasibility.drop_balls`, the atlas's classifier).  Every orbit a ball reaches is
refined by Newton's method on the exact impact map (:mod:`kernels.continuation`), its apex
heights and |lambda| computed from the exact fixed point, and cross-checked against the orbit
catalogue (:func:`kernels.orbit_catalogue`: existence, fixed point and |lambda|).  Catalogue orbits
that are stable but that no ball reached are reported.

The result (:class:`FeasibilityResult`) holds an :class:`xarray.Dataset` (dimensions ``apex_height`` with the
``frequency`` coordinate, ``orbit``, ``impact`` and ``outcome``); :func:`atlas.report.write_result` renders it as
``feasibility.zarr``, the figure ``feasibility.png`` and ``feasibility.md``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..kernels import labels as L
from ..kernels.catalogue import orbit_catalogue
from ..kernels.continuation import OrbitNotFound, solve_fixed_point
from ..kernels.feasibility import drop_balls
from ..kernels.labels import ORBIT_NAMES, OUTCOME_NAMES
from ..kernels.params import check_int, check_range
from .cycles import cycle_apexes, cycle_states, post_impact_velocities
from .results import DataFile, FigureFile
from .study_spec import StudySpec
from .switching import progress_bar

__all__ = [
    "FEASIBILITY_KEYS",
    "FEASIBILITY_ORBITS",
    "FeasibilityResult",
    "feasibility_markdown",
    "feasibility_study",
]

logger = logging.getLogger(__name__)

#: The orbit axis of the dataset: the catalogue's orbits, then anything else (OTHER).
FEASIBILITY_ORBITS = (*ORBIT_NAMES, L.LABEL_NAMES[L.OTHER])
#: The ``[feasibility]`` section of a study spec, with its defaults.
FEASIBILITY_KEYS = {
    "apex_height_min": 0.02,       # h1 [m] of the highest frequency
    "apex_height_max": 0.0,        # h1 [m] of the lowest frequency; 0: height_limit / 9 (thesis 2.20)
    "frequencies": 200,            # frequencies, uniform in 1/xi
    "drops": 1000,                 # balls dropped per frequency
    "drop_height_max": 2.0,        # drops fall from rest from U(0, max] [m]
    "seed": 0,
}
#: A ball's last state belongs to a refined orbit when |dt|/xi + |dv|/(g xi) is below this.
SAME_ORBIT = 1e-3
#: A reached orbit matches the catalogue's when its fixed point agrees to this [s, m/s] ...
CATALOGUE_STATE_TOLERANCE = 1e-8
#: ... and |lambda| to this (the catalogue's Jacobian is a central difference).
CATALOGUE_MODULUS_TOLERANCE = 1e-5


@dataclasses.dataclass(frozen=True)
class FeasibilityResult:
    """The dataset, the stable-but-unreached catalogue orbits (orbit -> list of h1 [m]), the problems found and
    the run time [s]; ``files`` names what :func:`atlas.studies.run_feasibility_study` wrote (empty until then).

    Renders (:func:`atlas.report.write_result`) as ``feasibility.zarr``, ``feasibility.png``
    (:func:`atlas.figures.feasibility_figure`) and ``feasibility.md`` (:func:`feasibility_markdown`).
    """

    dataset: Any
    unreached: dict[str, list[float]]
    problems: list[str]
    seconds: float
    files: Mapping[str, Path] = dataclasses.field(default_factory=dict)
    report_name: str = "feasibility.md"

    def outputs(self) -> list:
        return [DataFile("dataset", "feasibility.zarr", self.dataset),
                FigureFile("figure", "feasibility.png", "feasibility_figure", (self.dataset,), dpi=120)]

    def markdown(self) -> str:
        return feasibility_markdown(self)

    def to_json(self) -> dict:
        return {"attrs": dict(self.dataset.attrs), "unreached": self.unreached, "problems": self.problems,
                "seconds": self.seconds, "dataset": self.dataset.to_dict()}


def _frequencies(spec_section, settings, gravity):
    low = check_range("apex_height_min", spec_section["apex_height_min"], 0.0)
    high = float(spec_section["apex_height_max"]) or settings.height_limit / 9.0
    high = check_range("apex_height_max", high, low)
    n = check_int("frequencies", spec_section["frequencies"], 2)
    frequency = np.linspace(1.0 / _period(high, gravity), 1.0 / _period(low, gravity), n)  # uniform in 1/xi
    return gravity / (8.0 * frequency**2)  # xi = 2 sqrt(2 h1 / g), so h1 = g xi^2 / 8


def _period(apex_height, gravity):
    return 2.0 * math.sqrt(2.0 * apex_height / gravity)


def _orbit_slot(code):
    return FEASIBILITY_ORBITS.index(L.LABEL_NAMES[code])


def feasibility_study(spec: StudySpec, *, progress=False) -> FeasibilityResult:
    """Run the feasibility sweep of ``spec`` (its model and ``[feasibility]`` section); see the module docstring."""
    started = time.perf_counter()
    section = spec.section("feasibility")
    params, settings = spec.params, spec.settings
    sweep = _Sweep.empty(_frequencies(section, settings, params.gravity), params.gravity)
    drops = check_int("drops", section["drops"], 1)
    top = check_range("drop_height_max", section["drop_height_max"], 0.0)
    rng = np.random.default_rng(check_int("seed", section["seed"], 0))
    heights = top * (1.0 - rng.random(drops))  # U(0, top]
    for i, h1 in enumerate(progress_bar(sweep.apex_heights, progress=progress, description="feasibility", unit="freq")):
        p = params.replace(apex_height=float(h1))
        drop = drop_balls(heights, p, settings)
        sweep.record_outcomes(i, drop.labels)
        catalogue = {o.name: o for o in orbit_catalogue(p, settings)}
        sweep.record_catalogue(i, catalogue)
        sweep.record_drops(i, drop, heights, catalogue)
    dataset = sweep.to_dataset(attrs={"title": spec.title or "feasibility diagram (thesis Fig. 2.6)", "drops": drops,
                                      "drop_height_max": top, "seed": int(section["seed"]), "spec": spec.source})
    seconds = time.perf_counter() - started
    logger.info("feasibility: %d frequencies x %d drops in %.1f s", sweep.apex_heights.size, drops, seconds)
    return FeasibilityResult(dataset, sweep.unreached(), sweep.problems, seconds)


@dataclasses.dataclass
class _Sweep:
    """The sweep's numbers as they are found: rows are the P11 apex heights h1 [m] (``apex_heights``), columns the
    :data:`FEASIBILITY_ORBITS` (the arrays of the dataset's variables, see :meth:`to_dataset`), and the problems
    found, in the order found; ``gravity`` [m/s^2]."""

    apex_heights: np.ndarray
    gravity: float
    count: np.ndarray
    apex: np.ndarray
    above: np.ndarray
    modulus: np.ndarray
    lag_k: np.ndarray
    in_catalogue: np.ndarray
    catalogue_modulus: np.ndarray
    catalogue_stable: np.ndarray
    catalogue_apex: np.ndarray
    outcome: np.ndarray
    problems: list[str]

    @classmethod
    def empty(cls, apex_heights, gravity) -> _Sweep:
        n_h, n_o = apex_heights.size, len(FEASIBILITY_ORBITS)
        return cls(apex_heights, gravity, count=np.zeros((n_h, n_o), np.int64), apex=np.full((n_h, n_o, 2), np.nan),
                   above=np.full((n_h, n_o, 2), np.nan), modulus=np.full((n_h, n_o), np.nan),
                   lag_k=np.zeros((n_h, n_o, 2), np.int64), in_catalogue=np.zeros((n_h, n_o), bool),
                   catalogue_modulus=np.full((n_h, n_o), np.nan), catalogue_stable=np.zeros((n_h, n_o), bool),
                   catalogue_apex=np.full((n_h, n_o, 2), np.nan),
                   outcome=np.zeros((n_h, len(OUTCOME_NAMES)), np.int64), problems=[])  # fmt: skip

    def record_outcomes(self, i, labels) -> None:
        """Drops per label at sweep point ``i``."""
        codes, counts = np.unique(labels, return_counts=True)
        for code, n in zip(codes.tolist(), counts.tolist()):
            self.outcome[i, OUTCOME_NAMES.index(L.LABEL_NAMES[code])] = n

    def record_catalogue(self, i, catalogue) -> None:
        """The catalogue's orbits at sweep point ``i``: |lambda|, stability and apex heights, highest first."""
        for name, entry in catalogue.items():
            slot = FEASIBILITY_ORBITS.index(name)
            self.catalogue_modulus[i, slot] = entry.eigenvalue_modulus
            self.catalogue_stable[i, slot] = entry.stable
            self.catalogue_apex[i, slot, : entry.l] = np.sort(entry.apex_heights)[::-1]

    def record_drops(self, i, drop, heights, catalogue) -> None:
        """Refine each orbit the drops (:func:`kernels.feasibility.drop_balls` of ``heights`` [m]) reached at sweep
        point ``i`` by Newton's method, count the drops on it, and record it (:meth:`record_orbit`)."""
        h1 = self.apex_heights[i]
        remaining = np.flatnonzero(np.isfinite(drop.times))
        while remaining.size:
            b = remaining[0]
            code, lag, order = int(drop.labels[b]), int(drop.lags[b]), int(drop.orders[b])
            same = remaining[(drop.labels[remaining] == code)]
            try:
                point = solve_fixed_point(drop.design, lag, order, drop.times[b], drop.velocities[b])
            except OrbitNotFound as error:
                self.problems.append(f"h1={h1:.6g}: {L.LABEL_NAMES[code]} reached by a drop from {heights[b]:.4g} m, "
                                     f"but {error}")  # fmt: skip
                remaining = remaining[remaining != b]
                continue
            orbit = _RefinedOrbit(point, (lag, order), *cycle_states(drop.design, point))
            members = _on_orbit(drop, same, orbit, self.gravity)
            if members.size == 0:
                members = np.array([b])
            remaining = np.setdiff1d(remaining, members)
            self.record_orbit(i, _orbit_slot(code), orbit, members.size, drop.design, catalogue)

    def record_orbit(self, i, slot, orbit, drops, design, catalogue) -> None:
        """The refined ``orbit`` that ``drops`` drops reached at sweep point ``i`` (in the ``slot`` of its label):
        its apex heights and |lambda|, and whether it is the catalogue's (the first orbit of a slot is kept)."""
        h1, (lag, order), point = self.apex_heights[i], orbit.lag_k, orbit.point
        if self.count[i, slot]:
            self.problems.append(f"h1={h1:.6g}: two distinct {FEASIBILITY_ORBITS[slot]} orbits reached "
                                 f"(P{lag}{order}); the dataset keeps the first")  # fmt: skip
            self.count[i, slot] += drops
            return
        self.count[i, slot] = drops
        absolute, rise = cycle_apexes(design, point)
        order_desc = np.argsort(absolute)[::-1]
        self.apex[i, slot, : point.l] = np.array(absolute)[order_desc]
        self.above[i, slot, : point.l] = np.array(rise)[order_desc]
        self.modulus[i, slot] = point.modulus
        self.lag_k[i, slot] = orbit.lag_k
        entry = catalogue.get(FEASIBILITY_ORBITS[slot])
        if entry is None:
            self.problems.append(f"h1={h1:.6g}: a P{lag}{order} orbit (OTHER) was reached, which the catalogue "
                                 "does not list")  # fmt: skip
            return
        times, befores = orbit.times, orbit.befores
        ok = _matches(entry, times, befores, point.modulus, design.period)
        self.in_catalogue[i, slot] = ok
        if not ok:
            self.problems.append(f"h1={h1:.6g}: the {entry.name} orbit reached (t={times.tolist()}, "
                                 f"v-={befores.tolist()}, |lambda|={point.modulus:.6g}) is not the catalogue's "
                                 f"(t={entry.impact_times.tolist()}, v-={entry.impact_velocities.tolist()}, "
                                 f"|lambda|={entry.eigenvalue_modulus:.6g})")  # fmt: skip

    def unreached(self) -> dict[str, list[float]]:
        """Catalogue orbit -> the h1 [m] where it is stable but no drop reached it."""
        unreached = {}
        for slot, name in enumerate(FEASIBILITY_ORBITS[:-1]):
            never = self.catalogue_stable[:, slot] & (self.count[:, slot] == 0)
            if never.any():
                unreached[name] = self.apex_heights[never].tolist()
        return unreached

    def to_dataset(self, attrs):
        """The :class:`xarray.Dataset` of the sweep (see the module docstring), with the global ``attrs``."""
        import xarray as xr

        xi = 2.0 * np.sqrt(2.0 * self.apex_heights / self.gravity)
        return xr.Dataset(
            {
                "count": (("apex_height", "orbit"), self.count, {"long_name": "drops that reached the orbit"}),
                "apex": (("apex_height", "orbit", "impact"), self.apex,
                         {"units": "m", "long_name": "apex height of the Newton-refined orbit (absolute), highest first"}),
                "apex_above_impact": (("apex_height", "orbit", "impact"), self.above,
                                      {"units": "m", "long_name": "apex above the impact point"}),
                "modulus": (("apex_height", "orbit"), self.modulus, {"long_name": "largest |lambda| of the reached orbit"}),
                "lk": (("apex_height", "orbit", "lk_index"), self.lag_k, {"long_name": "(l, k) of the reached orbit"}),
                "in_catalogue": (("apex_height", "orbit"), self.in_catalogue,
                                 {"long_name": "reached orbit equals the catalogue's (fixed point, |lambda|)"}),
                "catalogue_modulus": (("apex_height", "orbit"), self.catalogue_modulus),
                "catalogue_stable": (("apex_height", "orbit"), self.catalogue_stable),
                "catalogue_apex": (("apex_height", "orbit", "impact"), self.catalogue_apex,
                                   {"units": "m", "long_name": "apex heights of the catalogue's orbit, highest first"}),
                "outcome_count": (("apex_height", "outcome"), self.outcome, {"long_name": "drops per label"}),
            },
            coords={
                "apex_height": ("apex_height", self.apex_heights, {"units": "m", "long_name": "P11 apex height h1"}),
                "frequency": ("apex_height", 1.0 / xi, {"units": "Hz", "long_name": "paddle frequency 1/xi"}),
                "orbit": list(FEASIBILITY_ORBITS),
                "outcome": list(OUTCOME_NAMES),
                "impact": [0, 1],
                "lk_index": ["l", "k"],
            },
            attrs=attrs,
        )


@dataclasses.dataclass(frozen=True)
class _RefinedOrbit:
    """An orbit refined by Newton's method (``point``, of :func:`kernels.continuation.solve_fixed_point`), its
    (l, k), and its cycle's impact times [s] and velocities before impact [m/s] (:func:`atlas.cycles.cycle_states`)."""

    point: Any
    lag_k: tuple[int, int]
    times: np.ndarray
    befores: np.ndarray


def _on_orbit(drop, candidates, orbit, gravity):
    """The drops among ``candidates`` (indices into ``drop``) whose last state lies on ``orbit``: near any impact of
    its cycle, |dt|/xi + |dv|/(g xi) below :data:`SAME_ORBIT`."""
    design = drop.design
    folded = (drop.times[candidates][:, None] - orbit.times[None, :]) % design.period
    dt = np.minimum(folded, design.period - folded)
    posts = post_impact_velocities(design, orbit.times, orbit.befores)
    dv = np.abs(drop.velocities[candidates][:, None] - posts[None, :])
    on = np.min(dt / design.period + dv / (gravity * design.period), axis=1) < SAME_ORBIT
    return candidates[on]


def _matches(entry, times, befores, modulus, period):
    if not np.all(np.isfinite(entry.impact_times)):
        return False
    for t, vb in zip(times, befores):
        dt = np.abs(entry.impact_times - t)
        dt = np.minimum(dt % period, period - dt % period)
        if not np.any((dt < CATALOGUE_STATE_TOLERANCE) & (np.abs(entry.impact_velocities - vb) < CATALOGUE_STATE_TOLERANCE)):
            return False
    return abs(entry.eigenvalue_modulus - modulus) < CATALOGUE_MODULUS_TOLERANCE


def _intervals(h, mask):
    """Runs of consecutive sweep points where ``mask`` holds, as (first h1, last h1) pairs."""
    index = np.flatnonzero(mask)
    if index.size == 0:
        return []
    splits = np.flatnonzero(np.diff(index) > 1) + 1
    return [(float(h[run[0]]), float(h[run[-1]])) for run in np.split(index, splits)]


def _runs_text(h, mask):
    return ", ".join(f"{a:.4f}" if a == b else f"{a:.4f}-{b:.4f}" for a, b in _intervals(h, mask)) or "never"


def feasibility_markdown(result: FeasibilityResult) -> str:
    """The ``feasibility.md`` report: where each orbit is reached, unreached stable orbits, problems."""
    ds = result.dataset
    h = ds["apex_height"].values
    lines = [f"# {ds.attrs['title']}", "",
             f"{h.size} frequencies ({float(ds['frequency'].min()):.3f}-{float(ds['frequency'].max()):.3f} Hz, "
             f"h1 {h.min():.4f}-{h.max():.4f} m) x {ds.attrs['drops']} drops from U(0, {ds.attrs['drop_height_max']:g}] m.",
             "", "| orbit | reached at h1 [m] | drops | in catalogue |", "|---|---|---|---|"]  # fmt: skip
    for name in FEASIBILITY_ORBITS:
        counts = ds["count"].sel(orbit=name).values
        runs = _runs_text(h, counts > 0)
        checked = ds["in_catalogue"].sel(orbit=name).values[counts > 0]
        lines.append(f"| {name} | {runs} | {int(counts.sum())} | {int(checked.sum())}/{int((counts > 0).sum())} |")
    lines += ["", "Catalogue orbits stable but never reached:"]
    if not result.unreached:
        lines.append("- none")
    for name, values in result.unreached.items():
        runs = _runs_text(h, np.isin(h, values))
        lines.append(f"- {name}: h1 {runs} m ({len(values)} frequencies)")
    lines += ["", "Problems:"] + ([f"- {p}" for p in result.problems] or ["- none"])
    lines += ["", f"Computed in {result.seconds:.1f} s."]
    return "\n".join(lines) + "\n"

