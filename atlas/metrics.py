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
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.labels import ORBIT_NAMES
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
    slice_metrics,
    uncertain_fractions,
    uncertainty_exponent,
)
from .query import open_atlas
from .results import DataFile, FigureFile, Table
from .schema import LABEL_FILL, ORBIT_CODES, PARAMETER_DIMS, package_version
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
    "SliceMetrics",
    "atlas_metrics",
    "best_designs",
    "box_entropy",
    "check_radius",
    "metrics_markdown",
    "metrics_rows",
    "metrics_study",
    "metrics_table",
    "slice_metrics",
    "swept_dims",
    "uncertain_fractions",
    "uncertainty_exponent",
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
    shape = tuple(reader.sizes[dim] for dim in SELECTION_DIMS)
    has_margin = "margin" in reader.data_vars
    stored_orbits = reader["orbit"].values.tolist() if has_margin else []
    # the orbit axis holds label codes (atlas.schema.ORBIT_CODES); stores built before held the names
    if has_margin and stored_orbits != list(ORBIT_CODES) and tuple(map(str, stored_orbits)) != ORBIT_NAMES:
        raise BasinAtlasError(f"the atlas's orbit axis is {reader['orbit'].values.tolist()}; expected {ORBIT_NAMES}")
    if not has_margin:
        logger.info("%s has no stored margin (not finalized); the robust core is computed from the labels", store)
    arrays: dict[str, np.ndarray] = {}
    indices = list(itertools.product(*(range(n) for n in shape)))
    for index in progress_bar(indices, progress=progress, description="metrics", unit="slice"):
        positions = dict(zip(SELECTION_DIMS, index))
        labels = reader["label"].isel(positions).transpose("x", "v").values
        if np.any(labels == LABEL_FILL):
            selection = {dim: float(reader[dim].values[i]) for dim, i in positions.items()}
            raise BasinAtlasError(f"the label slice at {selection} has points never written: the atlas is "
                                  "incomplete; resume its build, then `basin-atlas verify` it")
        steps = reader["steps"].isel(positions).transpose("x", "v").values
        margin = reader["margin"].isel(positions).transpose("orbit", "x", "v").values if has_margin else None
        metrics = slice_metrics(labels, steps, margin, box=box)
        for name in METRIC_VARIABLES:
            value = np.asarray(getattr(metrics, name))
            if name not in arrays:
                arrays[name] = np.empty(shape + value.shape, dtype=value.dtype)
            arrays[name][index] = value
    coords = {dim: (dim, np.asarray(reader[dim].values, dtype=np.float64), dict(reader[dim].attrs))
              for dim in SELECTION_DIMS}
    coords.update({name: (name, np.array(values, dtype=object if isinstance(values[0], str) else np.int64))
                   for name, values in _EXTRA_COORDS.items()})
    coords["radius"] = ("radius", np.array(RADII, dtype=np.int64), {"long_name": "erosion radius r", "units": "1"})
    coords["offset"] = ("offset", np.array(OFFSETS, dtype=np.int64), {"long_name": "offset k", "units": "1"})
    data = {name: ((*SELECTION_DIMS, *extra), arrays[name], {"long_name": long_name, "units": units})
            for name, (extra, long_name, units) in METRIC_VARIABLES.items()}
    attrs = {
        "title": f"Basin metrics (MODEL.md section 8) of {reader.attrs.get('title', 'an atlas')}",
        "source_store": str(store),
        "source_spec_hash": reader.attrs.get("spec_hash", ""),
        "box_size": box,
        "outcomes": "each label code other than OUTSIDE is its own outcome; P13 is the union of P13A, P13B, P13C",
        "partitions": "outcomes: the label codes; p13_union: P13A, P13B and P13C merged",
        "margin_source": "stored margin" if has_margin else "computed from the labels",
        "basin_atlas_version": package_version(),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def check_radius(radius) -> int:
    """``radius`` if it is one of :data:`RADII`, else a :class:`BasinAtlasError` naming the valid radii."""
    if radius not in RADII:
        raise BasinAtlasError(f"radius={radius!r} is not a robust-core radius; valid radii are {list(RADII)}")
    return radius


def swept_dims(metrics) -> list[str]:
    """The selection dims (parameters, phase) with more than one value."""
    return [dim for dim in SELECTION_DIMS if metrics.sizes[dim] > 1]


def _selection(metrics, index: Mapping[str, int]) -> dict[str, float]:
    return {dim: float(metrics[dim].values[i]) for dim, i in index.items()}


def best_designs(metrics, radius=2) -> list[dict]:
    """For each orbit of :data:`CORE_ORBITS`, the sweep point that maximises its robust-core fraction at ``radius``.

    Returns one dict per orbit: ``orbit``, ``selection`` (the six selection values; None when the orbit's
    basin is empty at every sweep point), ``robust_core_fraction``, ``fraction`` (its basin fraction there)
    and ``robust_share`` (fraction x robust-core fraction: the robust core's share of R). Ties go to the first
    sweep point in storage order.
    """
    check_radius(radius)
    rows = []
    for orbit in CORE_ORBITS:
        core = metrics["robust_core_fraction"].sel(orbit=orbit, radius=radius).transpose(*SELECTION_DIMS).values
        fraction = metrics["fraction"].sel(outcome=orbit).transpose(*SELECTION_DIMS).values
        if not np.isfinite(core).any():
            rows.append(dict(orbit=orbit, selection=None, robust_core_fraction=math.nan, fraction=0.0,
                             robust_share=0.0))
            continue
        flat = int(np.nanargmax(core))
        index = np.unravel_index(flat, core.shape)
        rows.append(dict(orbit=orbit, selection=_selection(metrics, dict(zip(SELECTION_DIMS, index))),
                         robust_core_fraction=float(core[index]), fraction=float(fraction[index]),
                         robust_share=float(core[index] * fraction[index])))
    return rows


def metrics_rows(metrics) -> list[dict]:
    """One dict per slice and outcome: the rows of ``metrics.csv`` (``basin-atlas metrics``).

    Columns: the six selection values, ``outcome``, ``points``, ``fraction``, ``mean_steps``,
    ``robust_core_r1`` ... (NaN for an outcome that is not an orbit), then the slice's partition metrics
    (``basin_entropy``, ``boundary_basin_entropy``, ``uncertainty_exponent``, ``boundary_dimension``, ``boxes``,
    ``boundary_boxes``, and the same with suffix ``_p13_union``).
    """
    records = []
    shape = tuple(metrics.sizes[dim] for dim in SELECTION_DIMS)
    core = metrics["robust_core_fraction"].transpose(*SELECTION_DIMS, "orbit", "radius").values
    per_outcome = {name: metrics[name].transpose(*SELECTION_DIMS, "outcome").values
                   for name in ("points", "fraction", "mean_steps")}
    partition = {name: metrics[name].transpose(*SELECTION_DIMS, "partition").values
                 for name in ("basin_entropy", "boundary_basin_entropy", "uncertainty_exponent", "boundary_dimension",
                              "boxes", "boundary_boxes")}
    for index in itertools.product(*(range(n) for n in shape)):
        selection = _selection(metrics, dict(zip(SELECTION_DIMS, index)))
        slice_columns = {}
        for name, values in partition.items():
            for position, label in enumerate(PARTITIONS):
                slice_columns[name if label == "outcomes" else f"{name}_{label}"] = values[index][position].item()
        for position, outcome in enumerate(METRIC_OUTCOMES):
            record = {**selection, "outcome": outcome,
                      **{name: values[index][position].item() for name, values in per_outcome.items()}}
            orbit = CORE_ORBITS.index(outcome) if outcome in CORE_ORBITS else None
            for r_position, r in enumerate(RADII):
                record[f"robust_core_r{r}"] = core[index][orbit, r_position].item() if orbit is not None else math.nan
            records.append({**record, **slice_columns})
    return records


def metrics_table(metrics):
    """:func:`metrics_rows` as a pandas DataFrame."""
    import pandas as pd

    return pd.DataFrame.from_records(metrics_rows(metrics))


def _number(value, digits=4) -> str:
    return "—" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.{digits}g}"


def _arrays(metrics, name, *extra) -> np.ndarray:
    """``metrics[name]`` as numpy, selection dims first (indexing numpy is far cheaper than xarray per slice)."""
    return metrics[name].transpose(*SELECTION_DIMS, *extra).values


def metrics_markdown(metrics, radius=2) -> str:
    """The ``metrics.md`` report: per-slice partition metrics, orbit fractions, and the best-design table."""
    check_radius(radius)
    dims = list(SELECTION_DIMS)
    coordinates = [metrics[dim].values for dim in dims]
    shape = tuple(len(values) for values in coordinates)
    first, union = PARTITIONS.index("outcomes"), PARTITIONS.index("p13_union")
    partition = {name: _arrays(metrics, name, "partition") for name in
                 ("basin_entropy", "boundary_basin_entropy", "boxes", "boundary_boxes", "uncertainty_exponent",
                  "boundary_dimension")}
    fraction = _arrays(metrics, "fraction", "outcome")
    core = _arrays(metrics, "robust_core_fraction", "orbit", "radius")[..., RADII.index(radius)]
    lines = [f"# {metrics.attrs.get('title', 'Basin metrics')}", "",
             f"Source: `{metrics.attrs.get('source_store', '')}`; box b = {metrics.attrs.get('box_size')}; "
             "definitions: MODEL.md section 8 (natural log; alpha fitted over k = 1, 2, 4, 8, 16; D = 2 - alpha). "
             "The `p13_union` columns merge P13A, P13B and P13C. — marks an undefined value.", "",
             "## Per slice", ""]
    header = [*dims, "S_b", "S_bb", "N_b / N", "alpha", "D", "S_bb (P13 union)", "D (P13 union)"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    indices = list(itertools.product(*(range(n) for n in shape)))
    for index in indices:
        cells = [f"{values[i]:g}" for values, i in zip(coordinates, index)]
        cells += [_number(float(partition["basin_entropy"][index][first])),
                  _number(float(partition["boundary_basin_entropy"][index][first])),
                  f"{int(partition['boundary_boxes'][index][first])} / {int(partition['boxes'][index][first])}",
                  _number(float(partition["uncertainty_exponent"][index][first])),
                  _number(float(partition["boundary_dimension"][index][first])),
                  _number(float(partition["boundary_basin_entropy"][index][union])),
                  _number(float(partition["boundary_dimension"][index][union]))]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"## Orbit fractions and robust-core fractions (r = {radius})", ""]
    header = [*dims, *(f"{orbit} f / core" for orbit in CORE_ORBITS)]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for index in indices:
        cells = [f"{values[i]:g}" for values, i in zip(coordinates, index)]
        cells += [f"{_number(float(fraction[index][METRIC_OUTCOMES.index(orbit)]), 3)} / "
                  f"{_number(float(core[index][position]), 3)}" for position, orbit in enumerate(CORE_ORBITS)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"## Best design: the sweep point maximising each orbit's robust-core fraction at r = {radius}", "",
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
                   Table("table", "metrics", metrics_rows(self.metrics), line_terminator="\n", nan_text="")]
        if swept_dims(self.metrics):
            outputs.append(FigureFile("continuation", "continuation.png", "basin_continuation_figure",
                                      (self.metrics,), {"radius": self.radius}, dpi=110))
        return outputs

    def markdown(self) -> str:
        return metrics_markdown(self.metrics, self.radius)

    def to_json(self) -> dict:
        return {"attrs": dict(self.metrics.attrs), "swept": swept_dims(self.metrics), "radius": self.radius,
                "best_designs": best_designs(self.metrics, self.radius), "rows": metrics_rows(self.metrics)}


def metrics_study(store, *, box=DEFAULT_BOX, radius=2, progress=False, storage_options=None) -> MetricsResult:
    """The :class:`MetricsResult` of the atlas at ``store`` (see :func:`atlas_metrics`); writes nothing."""
    check_radius(radius)
    return MetricsResult(atlas_metrics(store, box=box, progress=progress, storage_options=storage_options), radius)
