"""Basin metrics (MODEL.md section 8, :mod:`atlas.basin_metrics`) of every (parameters, phase) slice of an atlas.

:func:`atlas_metrics` streams over an atlas one slice at a time (never the whole atlas in memory) and returns an
xarray Dataset whose dimensions are the atlas's five parameter dimensions plus ``phase`` (plus ``outcome``,
``orbit``, ``radius``, ``offset``, ``partition`` where they apply): a sweep's metrics are a cube.
:func:`metrics_study` wraps it in a :class:`MetricsResult`, which :func:`atlas.report.write_result` renders as the
cube, its table (:func:`metrics_rows`), its report (:func:`metrics_markdown`) and the continuation figure.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..kernels.catalogue import orbit_catalogue
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES, UNRESOLVED
from .basin_metrics import (
    CORE_ORBITS,
    DEFAULT_BOX,
    METRIC_OUTCOMES,
    OFFSETS,
    P13_UNION_NAME,
    PARTITIONS,
    RADII,
    SliceMetrics,
    box_entropy,
    metric_axes,
    slice_metrics,
    uncertain_fractions,
    uncertainty_exponent,
)
from .query import open_atlas
from .results import DataFile, FigureFile, Table
from .schema import LABEL_FILL, ORBIT_CODES, PARAMETER_DIMS, atlas_orbits, package_version, selection_dims
from .switching import progress_bar

logger = logging.getLogger(__name__)

__all__ = [
    "CORE_ORBITS",
    "DEFAULT_BOX",
    "METRIC_OUTCOMES",
    "METRIC_VARIABLES",
    "MetricsResult",
    "OFFSETS",
    "P13_UNION_NAME",
    "PARTITIONS",
    "RADII",
    "SELECTION_DIMS",
    "BUDGET_FACTOR",
    "SliceMetrics",
    "UNRESOLVED_LIMIT",
    "atlas_metrics",
    "best_designs",
    "contraction_budget",
    "contraction_impacts",
    "box_entropy",
    "check_radius",
    "metrics_dims",
    "metrics_markdown",
    "metrics_rows",
    "metrics_study",
    "metrics_table",
    "slice_metrics",
    "swept_dims",
    "uncertain_fractions",
    "uncertainty_exponent",
    "unranked_slices",
]

#: The sweep axes of the metrics cube.
SELECTION_DIMS = (*PARAMETER_DIMS, "phase")


#: Variable -> (extra dims after the selection dims, long_name, units); the metrics Dataset's schema.
METRIC_VARIABLES: dict[str, tuple[tuple[str, ...], str, str]] = {
    "points_in_region": ((), "grid points in R (label not OUTSIDE)", "1"),
    "points": (("outcome",), "grid points of the outcome", "1"),
    "fraction": (("outcome",), "fraction of the points in R with the outcome (basin stability)", "1"),
    "mean_steps": (("outcome",), "mean impact index at which the outcome was decided", "1"),
    "robust_core_fraction": (("orbit", "radius"), "share of the orbit's basin points with margin >= r", "1"),
    "boxes": (("partition",), "boxes N kept for the basin entropy", "1"),
    "boundary_boxes": (("partition",), "kept boxes N_b holding more than one outcome", "1"),
    "basin_entropy": (("partition",), "basin entropy S_b (natural log)", "1"),
    "boundary_basin_entropy": (("partition",), "boundary basin entropy S_bb (natural log)", "1"),
    "uncertainty_points": (("partition", "offset"), "points whose four offset neighbours exist and lie in R", "1"),
    "uncertain_fraction": (("partition", "offset"), "uncertain fraction f(k) of the counted points", "1"),
    "uncertainty_exponent": (("partition",), "uncertainty exponent alpha, least-squares slope of ln f(k) on ln k",
                             "1"),
    "boundary_dimension": (("partition",), "basin boundary dimension D = 2 - alpha", "1"),
}

_EXTRA_COORDS = {"outcome": METRIC_OUTCOMES, "orbit": CORE_ORBITS, "radius": RADII, "offset": OFFSETS, "partition": PARTITIONS}

#: A slice whose UNRESOLVED share of R is above this is not ranked: its entropies, dimension and fractions then
#: mostly trace slow convergence within the impact budget, not basins (at e = 0.9, |lambda| = e needs about 110
#: impacts to reach the 1e-5 tolerance, and half of R was UNRESOLVED within 100). 5 % keeps every slice of the
#: reference sweep up to e = 0.85 (UNRESOLVED below 1 % there).
UNRESOLVED_LIMIT = 0.05
#: Why a partition metric is NaN: the words every output uses for it (MODEL.md section 8 leaves them undefined).
UNDEFINED_REASONS = {
    "boundary_basin_entropy": "undefined: no kept box holds two outcomes (N_b = 0)",
    "uncertainty_exponent": "undefined: f(k) = 0 at some offset k (ln 0), or no point counts there",
    "boundary_dimension": "undefined: alpha is undefined (f(k) = 0 at some offset k, or no point counts there)",
    "basin_entropy": "undefined: no box is kept",
}
UNDEFINED = "undefined"
_SLICE_VARIABLES = {
    "contraction_impacts": "impacts the slowest-contracting stable orbit needs to converge within the orbit "
                           "tolerance (estimate: l ln(tol) / ln|lambda| + 2 l); NaN: no stable orbit",
    "ranked": "whether best_designs ranks the slice (UNRESOLVED share of R <= unresolved_limit)",
}


def contraction_impacts(modulus, impacts_per_cycle, tolerance) -> float:
    """Impacts an orbit whose return map contracts by ``modulus`` per cycle needs to pass the MODEL.md section 4 test.

    A deviation of order 1 (in the test's units) shrinks by ``modulus`` every cycle of ``impacts_per_cycle`` (l)
    impacts, so it falls below ``tolerance`` after l ln(tol) / ln(modulus) impacts; the test then looks back 2 l
    impacts. An estimate (the initial deviation is not 1), good to a few impacts; NaN unless 0 < modulus < 1.

    >>> contraction_impacts(0.9, 1, 1e-5), contraction_impacts(0.8, 1, 1e-5)
    (112.0, 54.0)
    """
    if not 0.0 < modulus < 1.0:
        return math.nan
    return float(math.ceil(impacts_per_cycle * math.log(tolerance) / math.log(modulus)) + 2 * impacts_per_cycle)


#: The impact budget a sweep point gets per impact its slowest contraction needs (:func:`contraction_budget`).
#: About as many impacts again go into the transient from the switching state to the orbit's neighbourhood:
#: the thesis's 100 impacts at e = 0.8 are 1.9 times the 54 that |lambda| = 0.8 needs (2 % UNRESOLVED), and at
#: e = 0.9 a budget of 112 (the contraction alone) leaves 25 % UNRESOLVED while 150 leaves none (48 x 48 grid).
BUDGET_FACTOR = 2.0


def contraction_budget(params, settings) -> tuple[int | None, str | None, float]:
    """(impact budget, orbit, its contraction impacts) from the slowest-contracting stable orbit at ``params``.

    The orbit catalogue (:func:`kernels.catalogue.orbit_catalogue`) gives each stable orbit's eigenvalue
    modulus; :func:`contraction_impacts` turns it into impacts at ``settings.orbit_tolerance``, and the budget
    is :data:`BUDGET_FACTOR` times the slowest. ``(None, None, nan)`` when no orbit is stable. ``basin-atlas
    metrics`` raises a spec's ``max_impacts`` to the largest budget over the sweep where that is more.

    >>> from basin_atlas.kernels import ModelParameters, SimulationSettings
    >>> contraction_budget(ModelParameters(restitution=0.9), SimulationSettings())[:2]
    (228, 'P21')
    """
    needed = [(contraction_impacts(info.eigenvalue_modulus, info.l, settings.orbit_tolerance), info.name)
              for info in orbit_catalogue(params, settings) if info.stable]
    needed = [(impacts, name) for impacts, name in needed if math.isfinite(impacts)]
    if not needed:
        return None, None, math.nan
    impacts, name = max(needed)
    return math.ceil(BUDGET_FACTOR * impacts), name, impacts


def _budget(attrs) -> tuple[int, float, str]:
    """(max_impacts, orbit_tolerance, classification) of the atlas, from its spec (the ``spec_toml`` attribute)."""
    try:
        simulation = tomllib.loads(str(attrs.get("spec_toml", ""))).get("simulation", {})
    except tomllib.TOMLDecodeError:
        simulation = {}
    return (int(simulation.get("max_impacts", 100)), float(simulation.get("orbit_tolerance", 1e-5)),
            str(simulation.get("classification", attrs.get("classification", "model"))))


def _slice_contraction(reader, shape, tolerance, dims=SELECTION_DIMS) -> np.ndarray:
    """Per (parameters, phase) slice, :func:`contraction_impacts` of its slowest stable orbit (the stored catalogue).

    ``dims``: the atlas's selection dims (its parameters, then phase)."""
    needed = np.full(shape, np.nan)
    names = ("orbit_eigenvalue_modulus", "orbit_l", "orbit_stable")
    if not all(name in reader.data_vars for name in names):
        return needed
    variables = [reader[name].load() for name in names]  # small: (orbit,) or (orbit, parameters)
    parameter_dims = dims[:-1]
    for index in itertools.product(*(range(n) for n in shape[:len(parameter_dims)])):
        at = dict(zip(parameter_dims, index))
        modulus, cycle, stable = (np.asarray(variable.isel({dim: at[dim] for dim in variable.dims if dim in at})
                                             .transpose("orbit").values) for variable in variables)
        values = [contraction_impacts(float(m), int(l), tolerance) for m, l, ok in zip(modulus, cycle, stable) if ok]
        values = [value for value in values if math.isfinite(value)]
        needed[index] = max(values) if values else math.nan
    return needed


def unranked_slices(metrics) -> list[dict]:
    """The slices :func:`best_designs` leaves out (UNRESOLVED share above the limit), one dict per slice.

    Keys: ``selection`` (the six values), ``unresolved`` (share of R), ``contraction_impacts`` (what the
    slowest stable orbit needs) and ``budget`` (the atlas's max_impacts).
    """
    if "ranked" not in metrics:
        return []
    ranked = _arrays(metrics, "ranked")
    unresolved = _arrays(metrics, "fraction", "outcome")[..., _outcomes(metrics).index(LABEL_NAMES[UNRESOLVED])]
    needed = _arrays(metrics, "contraction_impacts")
    return [dict(selection=_selection(metrics, dict(zip(metrics_dims(metrics), index))), unresolved=float(unresolved[index]),
                 contraction_impacts=float(needed[index]), budget=int(metrics.attrs.get("impact_budget", 0)))
            for index in zip(*np.nonzero(~ranked))]


def _warn_unranked(metrics, store) -> None:
    unranked = unranked_slices(metrics)
    if not unranked:
        return
    worst = max(unranked, key=lambda row: row["unresolved"])
    needed = max((row["contraction_impacts"] for row in unranked if math.isfinite(row["contraction_impacts"])),
                 default=math.nan)
    # Certified early decisions (MODEL.md 9) exist for the thesis designs only, not for an [excitation] atlas.
    certified = " or use classification = \"certified\"" if metrics_dims(metrics) == SELECTION_DIMS else ""
    advice = (f"raise [simulation] max_impacts to {math.ceil(BUDGET_FACTOR * needed)} ({BUDGET_FACTOR:g} x the "
              f"{needed:.0f} impacts of the slowest contraction){certified}" if math.isfinite(needed)
              else ("use classification = \"certified\"" if certified else "raise [simulation] max_impacts"))
    logger.warning("%s: %d of %d slice(s) are more than %.0f %% UNRESOLVED (worst %.0f %% at %s, impact budget %d): "
                   "their metrics trace slow convergence, not basins, and the best-design table leaves them out; %s",
                   store, len(unranked), int(metrics["ranked"].size), 100 * UNRESOLVED_LIMIT, 100 * worst["unresolved"],
                   worst["selection"], worst["budget"], advice)


def atlas_metrics(store, *, box=DEFAULT_BOX, progress=False, storage_options=None):
    """The metrics of every (parameters, phase) slice of the atlas at ``store``, as an xarray Dataset.

    Slices are read one at a time (label, steps and the stored margin), so memory stays at one slice whatever
    the atlas's size. Dimensions: the five parameter dims and ``phase`` of the atlas (same coordinates), then
    ``outcome`` (:data:`METRIC_OUTCOMES`), ``orbit`` (:data:`CORE_ORBITS`), ``radius`` (:data:`RADII`), ``offset``
    (:data:`OFFSETS`) and ``partition`` (:data:`PARTITIONS`) where a variable needs them.

    Args:
        store: path or URL of an atlas.
        box: the basin-entropy box edge b [grid points].
        progress: draw a progress bar over the slices.
        storage_options: for fsspec URLs, as in :func:`atlas.query.open_atlas`.

    Raises:
        BasinAtlasError: no atlas at ``store``, an incomplete slice, or a bad ``box``.
    """
    import xarray as xr

    reader = open_atlas(store, cache_size=1, storage_options=storage_options).reader
    # The selection dims and orbits come from the store: the thesis's, or an [excitation] atlas's own (MODEL.md 10).
    dims = selection_dims(reader) if tuple(reader["label"].dims[:-2]) != SELECTION_DIMS else SELECTION_DIMS
    orbits = None if dims == SELECTION_DIMS else atlas_orbits(reader)
    axes = metric_axes(orbits)
    shape = tuple(reader.sizes[dim] for dim in dims)
    has_margin = "margin" in reader.data_vars
    stored_orbits = reader["orbit"].values.tolist() if has_margin else []
    # the orbit axis holds label codes (atlas.schema.ORBIT_CODES); stores built before held the names
    if orbits is None and has_margin and stored_orbits != list(ORBIT_CODES) and \
            tuple(map(str, stored_orbits)) != ORBIT_NAMES:
        raise BasinAtlasError(f"the atlas's orbit axis is {reader['orbit'].values.tolist()}; expected {ORBIT_NAMES}")
    if not has_margin:
        logger.info("%s has no stored margin (not finalized); the robust core is computed from the labels", store)
    arrays: dict[str, np.ndarray] = {}
    indices = list(itertools.product(*(range(n) for n in shape)))
    for index in progress_bar(indices, progress=progress, description="metrics", unit="slice"):
        positions = dict(zip(dims, index))
        labels = reader["label"].isel(positions).transpose("x", "v").values
        if np.any(labels == LABEL_FILL):
            selection = {dim: float(reader[dim].values[i]) for dim, i in positions.items()}
            raise BasinAtlasError(f"the label slice at {selection} has points never written: the atlas is "
                                  "incomplete; resume its build, then `basin-atlas verify` it")
        steps = reader["steps"].isel(positions).transpose("x", "v").values
        margin = reader["margin"].isel(positions).transpose("orbit", "x", "v").values if has_margin else None
        metrics = slice_metrics(labels, steps, margin, box=box, orbits=orbits)
        for name in METRIC_VARIABLES:
            value = np.asarray(getattr(metrics, name))
            if name not in arrays:
                arrays[name] = np.empty(shape + value.shape, dtype=value.dtype)
            arrays[name][index] = value
    coords = {dim: (dim, np.asarray(reader[dim].values, dtype=np.float64), dict(reader[dim].attrs))
              for dim in dims}
    extra = {**_EXTRA_COORDS, "outcome": tuple(name for name, _ in axes.outcomes),
             "orbit": tuple(name for name, _ in axes.core), "partition": axes.partitions}
    coords.update({name: (name, np.array(values, dtype=object if isinstance(values[0], str) else np.int64))
                   for name, values in extra.items()})
    coords["radius"] = ("radius", np.array(RADII, dtype=np.int64), {"long_name": "erosion radius r", "units": "1"})
    coords["offset"] = ("offset", np.array(OFFSETS, dtype=np.int64), {"long_name": "offset k", "units": "1"})
    data = {name: ((*dims, *extra), arrays[name], {"long_name": long_name, "units": units})
            for name, (extra, long_name, units) in METRIC_VARIABLES.items()}
    for name, reason in UNDEFINED_REASONS.items():
        data[name][2]["comment"] = f"NaN: {reason}"
    budget, tolerance, classification = _budget(reader.attrs)
    needed = _slice_contraction(reader, shape, tolerance, dims)
    unresolved = arrays["fraction"][..., [name for name, _ in axes.outcomes].index(LABEL_NAMES[UNRESOLVED])]
    data["contraction_impacts"] = (dims, needed, {"long_name": _SLICE_VARIABLES["contraction_impacts"], "units": "1"})
    data["ranked"] = (dims, ~(unresolved > UNRESOLVED_LIMIT), {"long_name": _SLICE_VARIABLES["ranked"]})
    attrs = {
        "title": f"Basin metrics (MODEL.md section 8) of {reader.attrs.get('title', 'an atlas')}",
        "source_store": str(store),
        "source_spec_hash": reader.attrs.get("spec_hash", ""),
        "box_size": box,
        "outcomes": "each label code other than OUTSIDE is its own outcome" + (
            "; P13 is the union of P13A, P13B, P13C" if orbits is None else
            " (an [excitation] atlas's own orbit branches, MODEL.md 10)"),
        "partitions": "outcomes: the label codes" + ("; p13_union: P13A, P13B and P13C merged" if orbits is None else ""),
        "margin_source": "stored margin" if has_margin else "computed from the labels",
        "impact_budget": budget,
        "orbit_tolerance": tolerance,
        "classification": classification,
        "unresolved_limit": UNRESOLVED_LIMIT,
        "basin_atlas_version": package_version(),
    }
    metrics = xr.Dataset(data, coords=coords, attrs=attrs)
    _warn_unranked(metrics, store)
    return metrics


def check_radius(radius) -> int:
    """``radius`` if it is one of :data:`RADII`, else a :class:`BasinAtlasError` naming the valid radii."""
    if radius not in RADII:
        raise BasinAtlasError(f"radius={radius!r} is not a robust-core radius; valid radii are {list(RADII)}")
    return radius


def swept_dims(metrics) -> list[str]:
    """The selection dims (parameters, phase) with more than one value."""
    return [dim for dim in metrics_dims(metrics) if metrics.sizes[dim] > 1]


def metrics_dims(metrics) -> tuple[str, ...]:
    """The metrics cube's selection dims: :data:`SELECTION_DIMS`, or an [excitation] atlas's (MODEL.md 10)."""
    return tuple(metrics["points_in_region"].dims)


def _outcomes(metrics) -> list[str]:
    return [str(name) for name in metrics["outcome"].values]


def _cores(metrics) -> list[str]:
    return [str(name) for name in metrics["orbit"].values]


def _partitions(metrics) -> list[str]:
    return [str(name) for name in metrics["partition"].values]


def _selection(metrics, index: Mapping[str, int]) -> dict[str, float]:
    return {dim: float(metrics[dim].values[i]) for dim, i in index.items()}


def best_designs(metrics, radius=2) -> list[dict]:
    """For each orbit of :data:`CORE_ORBITS`, the sweep point that maximises its robust-core fraction at ``radius``.

    Returns one dict per orbit: ``orbit``, ``selection`` (the six selection values; None when the orbit's
    basin is empty at every sweep point), ``robust_core_fraction``, ``fraction`` (its basin fraction there)
    and ``robust_share`` (fraction x robust-core fraction: the robust core's share of R). Ties go to the first
    sweep point in storage order. Slices whose UNRESOLVED share exceeds :data:`UNRESOLVED_LIMIT` (``ranked``
    False) are never picked: their numbers trace slow convergence (:func:`unranked_slices`).
    """
    check_radius(radius)
    rows = []
    ranked = _arrays(metrics, "ranked") if "ranked" in metrics else True
    dims = metrics_dims(metrics)
    for orbit in _cores(metrics):
        core = metrics["robust_core_fraction"].sel(orbit=orbit, radius=radius).transpose(*dims).values
        core = np.where(ranked, core, np.nan)  # an UNRESOLVED-dominated slice is not a design to pick
        fraction = metrics["fraction"].sel(outcome=orbit).transpose(*dims).values
        if not np.isfinite(core).any():
            rows.append(dict(orbit=orbit, selection=None, robust_core_fraction=math.nan, fraction=0.0,
                             robust_share=0.0))
            continue
        flat = int(np.nanargmax(core))
        index = np.unravel_index(flat, core.shape)
        rows.append(dict(orbit=orbit, selection=_selection(metrics, dict(zip(dims, index))),
                         robust_core_fraction=float(core[index]), fraction=float(fraction[index]),
                         robust_share=float(core[index] * fraction[index])))
    return rows


def metrics_rows(metrics) -> list[dict]:
    """One dict per slice and outcome: the rows of ``metrics.csv`` (``basin-atlas metrics``).

    Columns: the six selection values, ``outcome``, ``points``, ``fraction``, ``mean_steps``,
    ``robust_core_r1`` ... (NaN for an outcome that is not an orbit), then the slice's partition metrics
    (``basin_entropy``, ``boundary_basin_entropy``, ``uncertainty_exponent``, ``boundary_dimension``, ``boxes``,
    ``boundary_boxes``, and the same with suffix ``_p13_union``), ``contraction_impacts`` and ``ranked``
    (:data:`UNRESOLVED_LIMIT`). In ``metrics.csv`` a NaN is written ``undefined`` (:data:`UNDEFINED_REASONS`).
    """
    records = []
    dims, outcomes, cores, partitions = metrics_dims(metrics), _outcomes(metrics), _cores(metrics), _partitions(metrics)
    shape = tuple(metrics.sizes[dim] for dim in dims)
    core = metrics["robust_core_fraction"].transpose(*dims, "orbit", "radius").values
    per_outcome = {name: metrics[name].transpose(*dims, "outcome").values
                   for name in ("points", "fraction", "mean_steps")}
    partition = {name: metrics[name].transpose(*dims, "partition").values
                 for name in ("basin_entropy", "boundary_basin_entropy", "uncertainty_exponent", "boundary_dimension",
                              "boxes", "boundary_boxes")}
    per_slice = {name: _arrays(metrics, name) for name in _SLICE_VARIABLES if name in metrics}
    for index in itertools.product(*(range(n) for n in shape)):
        selection = _selection(metrics, dict(zip(dims, index)))
        slice_columns = {}
        for name, values in partition.items():
            for position, label in enumerate(partitions):
                slice_columns[name if label == "outcomes" else f"{name}_{label}"] = values[index][position].item()
        for name, values in per_slice.items():
            slice_columns[name] = values[index].item()
        for position, outcome in enumerate(outcomes):
            record = {**selection, "outcome": outcome,
                      **{name: values[index][position].item() for name, values in per_outcome.items()}}
            orbit = cores.index(outcome) if outcome in cores else None
            for r_position, r in enumerate(RADII):
                record[f"robust_core_r{r}"] = core[index][orbit, r_position].item() if orbit is not None else math.nan
            records.append({**record, **slice_columns})
    return records


def metrics_table(metrics):
    """:func:`metrics_rows` as a pandas DataFrame."""
    import pandas as pd

    return pd.DataFrame.from_records(metrics_rows(metrics))


def _number(value, digits=4) -> str:
    return UNDEFINED if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.{digits}g}"


def _arrays(metrics, name, *extra) -> np.ndarray:
    """``metrics[name]`` as numpy, selection dims first (indexing numpy is far cheaper than xarray per slice)."""
    return metrics[name].transpose(*metrics_dims(metrics), *extra).values


def metrics_markdown(metrics, radius=2) -> str:
    """The ``metrics.md`` report: per-slice partition metrics, orbit fractions, and the best-design table."""
    check_radius(radius)
    dims, outcomes, cores, partitions = list(metrics_dims(metrics)), _outcomes(metrics), _cores(metrics), _partitions(metrics)
    coordinates = [metrics[dim].values for dim in dims]
    shape = tuple(len(values) for values in coordinates)
    # An [excitation] atlas (MODEL.md 10) has no P13 union: its columns are left out.
    first, union = partitions.index("outcomes"), (partitions.index("p13_union") if "p13_union" in partitions else None)
    thesis = tuple(dims) == SELECTION_DIMS  # certified decisions (MODEL.md 9) exist for the thesis designs only
    partition = {name: _arrays(metrics, name, "partition") for name in
                 ("basin_entropy", "boundary_basin_entropy", "boxes", "boundary_boxes", "uncertainty_exponent",
                  "boundary_dimension")}
    fraction = _arrays(metrics, "fraction", "outcome")
    core = _arrays(metrics, "robust_core_fraction", "orbit", "radius")[..., RADII.index(radius)]
    ranked = _arrays(metrics, "ranked") if "ranked" in metrics else np.ones(shape, dtype=bool)
    lines = [f"# {metrics.attrs.get('title', 'Basin metrics')}", "",
             f"Source: `{metrics.attrs.get('source_store', '')}`; box b = {metrics.attrs.get('box_size')}; "
             "definitions: MODEL.md section 8 (natural log; alpha fitted over k = 1, 2, 4, 8, 16; D = 2 - alpha). "
             + ("The `p13_union` columns merge P13A, P13B and P13C. " if union is not None else "") + "; ".join(
                 f"{symbol} {UNDEFINED_REASONS[name].replace(UNDEFINED + ':', 'is ' + UNDEFINED + ' where')}"
                 for symbol, name in (("S_bb", "boundary_basin_entropy"), ("alpha", "uncertainty_exponent"))) + ".",
             ""]
    unranked = unranked_slices(metrics)
    budget = metrics.attrs.get("impact_budget")
    if unranked:
        needed = max((row["contraction_impacts"] for row in unranked if math.isfinite(row["contraction_impacts"])),
                     default=math.nan)
        lines += ["## Warning: slices dominated by UNRESOLVED", "",
                  f"{len(unranked)} of {int(metrics['ranked'].size)} slice(s) leave more than "
                  f"{100 * UNRESOLVED_LIMIT:g} % of R UNRESOLVED within the impact budget of {budget} impacts. Their "
                  "fractions, entropies and dimension mostly trace slow convergence, not basins, so the best-design "
                  "table below does not rank them. "
                  + (f"The slowest stable orbit there needs about {needed:.0f} impacts to pass the orbit test once "
                     f"near it: raise `[simulation] max_impacts` to {math.ceil(BUDGET_FACTOR * needed)} "
                     f"({BUDGET_FACTOR:g} x, for the transient)"
                     + (", or use `classification = \"certified\"`." if thesis else ".")
                     if math.isfinite(needed) else
                     ("Use `classification = \"certified\"`." if thesis else "Raise `[simulation] max_impacts`.")), "",
                  "| " + " | ".join([*dims, "UNRESOLVED share", "impacts needed"]) + " |", "|" + "---|" * (len(dims) + 2)]
        for row in unranked:
            lines.append("| " + " | ".join([*(f"{row['selection'][dim]:g}" for dim in dims), f"{row['unresolved']:.3f}",
                                            _number(row["contraction_impacts"])]) + " |")
        lines.append("")
    lines += ["## Per slice", ""]
    header = [*dims, "S_b", "S_bb", "N_b / N", "alpha", "D",
              *(("S_bb (P13 union)", "D (P13 union)") if union is not None else ()), "UNRESOLVED", "ranked"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    indices = list(itertools.product(*(range(n) for n in shape)))
    for index in indices:
        cells = [f"{values[i]:g}" for values, i in zip(coordinates, index)]
        cells += [_number(float(partition["basin_entropy"][index][first])),
                  _number(float(partition["boundary_basin_entropy"][index][first])),
                  f"{int(partition['boundary_boxes'][index][first])} / {int(partition['boxes'][index][first])}",
                  _number(float(partition["uncertainty_exponent"][index][first])),
                  _number(float(partition["boundary_dimension"][index][first])),
                  *((_number(float(partition["boundary_basin_entropy"][index][union])),
                     _number(float(partition["boundary_dimension"][index][union]))) if union is not None else ()),
                  _number(float(fraction[index][outcomes.index(LABEL_NAMES[UNRESOLVED])]), 3),
                  ("yes" if bool(ranked[index]) else "no")]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"## Orbit fractions and robust-core fractions (r = {radius})", ""]
    header = [*dims, *(f"{orbit} f / core" for orbit in cores)]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for index in indices:
        cells = [f"{values[i]:g}" for values, i in zip(coordinates, index)]
        cells += [f"{_number(float(fraction[index][outcomes.index(orbit)]), 3)} / "
                  f"{_number(float(core[index][position]), 3)}" for position, orbit in enumerate(cores)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"## Best design: the sweep point maximising each orbit's robust-core fraction at r = {radius}", "",
              f"Only ranked slices (UNRESOLVED share at most {100 * UNRESOLVED_LIMIT:g} %) compete.", "",
              "| orbit | " + " | ".join(dims) + " | robust-core fraction | basin fraction | robust share of R |",
              "|" + "---|" * (len(dims) + 4)]
    for row in best_designs(metrics, radius):
        selection = row["selection"]
        cells = ([f"{selection[dim]:g}" for dim in dims] if selection else ["—"] * len(dims))
        lines.append(f"| {row['orbit']} | " + " | ".join(cells) + f" | {_number(row['robust_core_fraction'])} | "
                     f"{_number(row['fraction'])} | {_number(row['robust_share'])} |")
    return "\n".join(lines) + "\n"


@dataclasses.dataclass(frozen=True)
class MetricsResult:
    """The metrics cube of an atlas (:func:`atlas_metrics`) and the robust-core radius its report shows.

    Renders (:func:`atlas.report.write_result`) as ``metrics.zarr`` (the cube), ``metrics.csv``
    (:func:`metrics_rows`), ``metrics.md`` (:func:`metrics_markdown`) and, for an atlas that sweeps a parameter
    or the phase, ``continuation.png`` (:func:`atlas.figures.basin_continuation_figure` at ``radius``).
    """

    metrics: Any
    radius: int = 2
    report_name: str = "metrics.md"

    def __post_init__(self):
        check_radius(self.radius)

    def outputs(self) -> list:
        outputs = [DataFile("dataset", "metrics.zarr", self.metrics, zarr_format=3, consolidated=True),
                   Table("table", "metrics", metrics_rows(self.metrics), line_terminator="\n", nan_text=UNDEFINED)]
        if swept_dims(self.metrics):
            outputs.append(FigureFile("continuation", "continuation.png", "basin_continuation_figure",
                                      (self.metrics,), {"radius": self.radius}, dpi=110))
        return outputs

    def markdown(self) -> str:
        return metrics_markdown(self.metrics, self.radius)

    def to_json(self) -> dict:
        return {"attrs": dict(self.metrics.attrs), "swept": swept_dims(self.metrics), "radius": self.radius,
                "best_designs": best_designs(self.metrics, self.radius), "unranked": unranked_slices(self.metrics),
                "rows": metrics_rows(self.metrics)}


def metrics_study(store, *, box=DEFAULT_BOX, radius=2, progress=False, storage_options=None) -> MetricsResult:
    """The :class:`MetricsResult` of the atlas at ``store`` (see :func:`atlas_metrics`); writes nothing."""
    check_radius(radius)
    return MetricsResult(atlas_metrics(store, box=box, progress=progress, storage_options=storage_options), radius)
