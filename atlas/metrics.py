"""Basin metrics of every (parameters, phase) slice of an atlas, exactly as MODEL.md section 8 defines them.

Per 2-D (x, v) slice (:func:`slice_metrics`, eager, numpy only):

- ``fraction``: each outcome's points over the points in R (OUTSIDE never counts);
- ``basin_entropy`` S_b and ``boundary_basin_entropy`` S_bb (Daza et al. 2016): boxes of b x b points
  from index (0, 0), incomplete edge boxes and boxes holding an OUTSIDE point dropped, natural log;
- ``uncertain_fraction`` f(k) for k = 1, 2, 4, 8, 16, the ``uncertainty_exponent`` alpha of the least-squares
  fit ln f = alpha ln k + c, and the ``boundary_dimension`` D = 2 - alpha;
- ``mean_steps``: the mean ``steps`` (deciding impact) over each outcome's points;
- ``robust_core_fraction``: for each orbit and r = 1, 2, 4, 8, the share of its basin points whose ``margin``
  is >= r.

Outcomes are the label codes other than OUTSIDE (:data:`OUTCOMES`; P13A, P13B and P13C distinct), plus the P13
union where a metric is per outcome. The partition metrics (entropies, uncertainty) are given twice along the
``partition`` dimension: over the outcomes (``"outcomes"``, the definition) and with the three P13 phases merged
(``"p13_union"``).

:func:`atlas_metrics` streams over an atlas one slice at a time (never the whole atlas in memory) and returns an
xarray Dataset whose dimensions are the atlas's five parameter dimensions plus ``phase`` (plus ``outcome``,
``orbit``, ``radius``, ``offset``, ``partition`` where they apply): a sweep's metrics are a cube.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES, OUTSIDE, P13A, P13B, P13C
from .schema import LABEL_FILL, MARGIN_LIMIT, PARAMETER_DIMS

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_BOX",
    "OFFSETS",
    "ORBITS",
    "OUTCOMES",
    "PARTITIONS",
    "RADII",
    "SliceMetrics",
    "atlas_metrics",
    "best_designs",
    "metrics_markdown",
    "metrics_table",
    "slice_metrics",
    "write_metrics",
]

#: Default box edge b of the basin entropy [grid points].
DEFAULT_BOX = 5
#: Offsets k [grid points] of the uncertainty exponent fit.
OFFSETS = (1, 2, 4, 8, 16)
#: Erosion radii r [cells] of the robust core.
RADII = (1, 2, 4, 8)
#: The label codes that are outcomes (all but OUTSIDE), in code order.
OUTCOME_CODES = tuple(code for code in LABEL_NAMES if code != OUTSIDE)
P13_CODES = (P13A, P13B, P13C)
#: Outcome names of the per-outcome metrics: each label code but OUTSIDE, then the P13 union.
OUTCOMES = (*(LABEL_NAMES[code] for code in OUTCOME_CODES), "P13")
#: Orbit names of the robust core: the atlas's orbits, then the P13 union.
ORBITS = (*ORBIT_NAMES, "P13")
#: The partitions of the grid that the entropies and the uncertainty exponent are computed over.
PARTITIONS = ("outcomes", "p13_union")
#: The sweep axes of the metrics cube.
SELECTION_DIMS = (*PARAMETER_DIMS, "phase")

_CODE_COUNT = len(LABEL_NAMES)  # codes -1..10 -> bins 0..11
#: label code + 1 -> the code in the "p13_union" partition (P13B and P13C become P13A).
_UNION_REMAP = np.array([code if code not in P13_CODES else P13A for code in sorted(LABEL_NAMES)], dtype=np.int8)


@dataclasses.dataclass(frozen=True)
class SliceMetrics:
    """The MODEL.md section 8 metrics of one (x, v) slice (see the module docstring).

    Arrays run over :data:`OUTCOMES` (``fraction``, ``mean_steps``, ``points``), :data:`ORBITS` x :data:`RADII`
    (``robust_core_fraction``) and :data:`PARTITIONS` (the rest; ``uncertain_fraction`` and
    ``uncertainty_points`` also over :data:`OFFSETS`). NaN marks a metric with nothing to average: an empty
    basin, no box kept, no boundary box, or an f(k) that is 0 or undefined (then alpha and D are NaN).
    """

    box: int
    points_in_region: int
    points: np.ndarray
    fraction: np.ndarray
    mean_steps: np.ndarray
    robust_core_fraction: np.ndarray
    boxes: np.ndarray
    boundary_boxes: np.ndarray
    basin_entropy: np.ndarray
    boundary_basin_entropy: np.ndarray
    uncertainty_points: np.ndarray
    uncertain_fraction: np.ndarray
    uncertainty_exponent: np.ndarray
    boundary_dimension: np.ndarray


def _check_labels(labels) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.dtype.kind not in "iu":
        raise BasinAtlasError(f"labels must be a 2-D integer (x, v) array; got dtype {labels.dtype} and shape "
                              f"{labels.shape}")
    if labels.size and (labels.min() < OUTSIDE or labels.max() > max(LABEL_NAMES)):
        unwritten = int(np.count_nonzero(labels == LABEL_FILL))
        hint = f" ({unwritten} points never written: the atlas is incomplete)" if unwritten else ""
        raise BasinAtlasError(f"labels hold codes in [{labels.min()}, {labels.max()}]{hint}; valid label codes "
                              f"are {OUTSIDE}..{max(LABEL_NAMES)} (MODEL.md section 4)")
    return labels.astype(np.int8, copy=False)


def box_entropy(labels, box=DEFAULT_BOX) -> tuple[int, int, float, float]:
    """(N, N_b, S_b, S_bb) of an int8 label slice with boxes of ``box`` x ``box`` points (MODEL.md section 8).

    Boxes start at index (0, 0); incomplete boxes at the far edges and boxes holding an OUTSIDE point are
    dropped. S_b is NaN when no box is kept, S_bb when no kept box holds two outcomes.

    >>> labels = np.ones((10, 10), dtype=np.int8); labels[:, 5:] = 2
    >>> box_entropy(labels, 5)
    (4, 0, 0.0, nan)
    """
    nx, nv = labels.shape
    rows, columns = nx // box, nv // box
    if rows == 0 or columns == 0:
        return 0, 0, math.nan, math.nan
    blocks = labels[:rows * box, :columns * box].reshape(rows, box, columns, box).transpose(0, 2, 1, 3)
    blocks = blocks.reshape(rows * columns, box * box)
    kept = blocks[~(blocks == OUTSIDE).any(axis=1)]
    if kept.shape[0] == 0:
        return 0, 0, math.nan, math.nan
    bins = np.arange(kept.shape[0])[:, None] * _CODE_COUNT + (kept.astype(np.int64) - OUTSIDE)
    counts = np.bincount(bins.ravel(), minlength=kept.shape[0] * _CODE_COUNT).reshape(kept.shape[0], _CODE_COUNT)
    p = counts / float(box * box)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(counts > 0, p * np.log(np.where(counts > 0, p, 1.0)), 0.0)
    entropy = -terms.sum(axis=1)
    boundary = np.count_nonzero(counts, axis=1) > 1  # S_i > 0 exactly when the box holds two outcomes
    entropy[~boundary] = 0.0
    n_boundary = int(boundary.sum())
    return (int(kept.shape[0]), n_boundary, float(entropy.mean()),
            float(entropy[boundary].mean()) if n_boundary else math.nan)


def uncertain_fractions(labels, offsets=OFFSETS) -> tuple[np.ndarray, np.ndarray]:
    """(points counted, uncertain fraction f(k)) per offset k of an int8 label slice (MODEL.md section 8).

    A point counts at offset k when it and its four offset neighbours (i +- k, j), (i, j +- k) exist and lie
    in R; it is uncertain when one of them has another outcome. f(k) is NaN where no point counts.
    """
    nx, nv = labels.shape
    counted = np.zeros(len(offsets), dtype=np.int64)
    fraction = np.full(len(offsets), np.nan)
    inside = labels != OUTSIDE
    for position, k in enumerate(offsets):
        if nx <= 2 * k or nv <= 2 * k:
            continue
        centre = labels[k:nx - k, k:nv - k]
        neighbours = (labels[:nx - 2 * k, k:nv - k], labels[2 * k:, k:nv - k],
                      labels[k:nx - k, :nv - 2 * k], labels[k:nx - k, 2 * k:])
        valid = inside[k:nx - k, k:nv - k].copy()
        differs = np.zeros_like(valid)
        for neighbour in neighbours:
            valid &= neighbour != OUTSIDE
            differs |= neighbour != centre
        counted[position] = np.count_nonzero(valid)
        if counted[position]:
            fraction[position] = np.count_nonzero(valid & differs) / counted[position]
    return counted, fraction


def uncertainty_exponent(fraction, offsets=OFFSETS) -> float:
    """alpha of the least-squares fit ln f = alpha ln k + c; NaN unless every f(k) is positive."""
    fraction = np.asarray(fraction, dtype=np.float64)
    if not (np.all(np.isfinite(fraction)) and np.all(fraction > 0)):
        return math.nan
    slope, _ = np.polyfit(np.log(np.asarray(offsets, dtype=np.float64)), np.log(fraction), 1)
    return float(slope)


def _union_margin(labels) -> np.ndarray:
    """The margin of the P13 union's basin (the stored ``margin`` holds one per orbit)."""
    from ..kernels import basin_margin, membership_table

    return basin_margin(np.ascontiguousarray(labels), membership_table(P13_CODES), MARGIN_LIMIT)


def _robust_core(labels, margin) -> np.ndarray:
    """(len(ORBITS), len(RADII)) share of each orbit's basin points with margin >= r."""
    from ..kernels import basin_margin, membership_table
    from ..kernels.labels import LABEL_CODES

    core = np.full((len(ORBITS), len(RADII)), np.nan)
    for position, orbit in enumerate(ORBITS):
        codes = P13_CODES if orbit == "P13" else (LABEL_CODES[orbit],)
        basin = np.isin(labels, codes)
        size = int(basin.sum())
        if size == 0:
            continue
        if orbit == "P13":
            orbit_margin = _union_margin(labels)
        elif margin is None:
            orbit_margin = basin_margin(np.ascontiguousarray(labels), membership_table(codes), MARGIN_LIMIT)
        else:
            orbit_margin = margin[ORBIT_NAMES.index(orbit)]
        histogram = np.bincount(np.clip(orbit_margin[basin].astype(np.int64), 0, max(RADII)), minlength=max(RADII) + 1)
        at_least = np.cumsum(histogram[::-1])[::-1]  # at_least[r] = points with margin >= r
        core[position] = at_least[list(RADII)] / size
    return core


def slice_metrics(labels, steps=None, margin=None, *, box=DEFAULT_BOX) -> SliceMetrics:
    """The MODEL.md section 8 metrics of one (x, v) slice, eagerly.

    Args:
        labels: integer (nx, nv) label codes (MODEL.md section 4).
        steps: the (nx, nv) deciding impacts, or None (``mean_steps`` is then NaN).
        margin: the stored int8 (7, nx, nv) ``margin``, one per :data:`kernels.labels.ORBIT_NAMES`, or None to
            compute it from the labels (``kernels.basin_margin``, the kernel that made the stored one). The P13
            union's margin is always computed from the labels.
        box: the box edge b of the basin entropy, an integer >= 1.

    Raises:
        BasinAtlasError: bad shapes, codes outside MODEL.md section 4 (an unwritten, incomplete slice), or a bad box.
    """
    if isinstance(box, bool) or not isinstance(box, (int, np.integer)) or box < 1:
        raise BasinAtlasError(f"box={box!r} is not a box edge; give an integer number of grid points >= 1")
    box = int(box)
    labels = _check_labels(labels)
    if steps is not None:
        steps = np.asarray(steps)
        if steps.shape != labels.shape:
            raise BasinAtlasError(f"steps has shape {steps.shape}; the labels have {labels.shape}")
    if margin is not None:
        margin = np.asarray(margin)
        if margin.shape != (len(ORBIT_NAMES), *labels.shape):
            raise BasinAtlasError(f"margin has shape {margin.shape}; expected {(len(ORBIT_NAMES), *labels.shape)} "
                                  f"(one per orbit {ORBIT_NAMES})")
        if margin.size and margin.min() < 0:
            raise BasinAtlasError("margin holds negative values (never written); finalize the atlas first")

    bins = labels.ravel().astype(np.int64) - OUTSIDE
    counts = np.bincount(bins, minlength=_CODE_COUNT)
    per_code = counts[[code - OUTSIDE for code in OUTCOME_CODES]]
    p13 = per_code[[OUTCOME_CODES.index(code) for code in P13_CODES]].sum()
    points = np.append(per_code, p13)
    in_region = int(per_code.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = points / in_region if in_region else np.full(points.shape, np.nan)
        if steps is None:
            mean_steps = np.full(points.shape, np.nan)
        else:
            sums = np.bincount(bins, weights=steps.ravel().astype(np.float64), minlength=_CODE_COUNT)
            per_code_sums = sums[[code - OUTSIDE for code in OUTCOME_CODES]]
            step_sums = np.append(per_code_sums, per_code_sums[[OUTCOME_CODES.index(c) for c in P13_CODES]].sum())
            mean_steps = np.where(points > 0, step_sums / np.where(points > 0, points, 1), np.nan)

    partitions = {"outcomes": labels, "p13_union": _UNION_REMAP[labels.astype(np.int64) - OUTSIDE]}
    entropies = [box_entropy(partitions[name], box) for name in PARTITIONS]
    uncertainty = [uncertain_fractions(partitions[name]) for name in PARTITIONS]
    alpha = np.array([uncertainty_exponent(fractions) for _, fractions in uncertainty])
    return SliceMetrics(
        box=box,
        points_in_region=in_region,
        points=points.astype(np.int64),
        fraction=np.asarray(fraction, dtype=np.float64),
        mean_steps=np.asarray(mean_steps, dtype=np.float64),
        robust_core_fraction=_robust_core(labels, margin),
        boxes=np.array([entry[0] for entry in entropies], dtype=np.int64),
        boundary_boxes=np.array([entry[1] for entry in entropies], dtype=np.int64),
        basin_entropy=np.array([entry[2] for entry in entropies]),
        boundary_basin_entropy=np.array([entry[3] for entry in entropies]),
        uncertainty_points=np.stack([counted for counted, _ in uncertainty]),
        uncertain_fraction=np.stack([fractions for _, fractions in uncertainty]),
        uncertainty_exponent=alpha,
        boundary_dimension=2.0 - alpha,
    )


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

_EXTRA_COORDS = {"outcome": OUTCOMES, "orbit": ORBITS, "radius": RADII, "offset": OFFSETS, "partition": PARTITIONS}


def atlas_metrics(store, *, box=DEFAULT_BOX, progress=False, storage_options=None):
    """The metrics of every (parameters, phase) slice of the atlas at ``store``, as an xarray Dataset.

    Slices are read one at a time (label, steps and the stored margin), so memory stays at one slice whatever
    the atlas's size. Dimensions: the five parameter dims and ``phase`` of the atlas (same coordinates), then
    ``outcome`` (:data:`OUTCOMES`), ``orbit`` (:data:`ORBITS`), ``radius`` (:data:`RADII`), ``offset``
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

    from .query import open_atlas
    from .switching import progress_bar

    reader = open_atlas(store, cache_size=1, storage_options=storage_options).reader
    shape = tuple(reader.sizes[dim] for dim in SELECTION_DIMS)
    has_margin = "margin" in reader.data_vars
    if has_margin and tuple(str(name) for name in reader["orbit"].values) != ORBIT_NAMES:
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
        "basin_atlas_version": _version(),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _version() -> str:
    from .schema import package_version

    return package_version()


def swept_dims(metrics) -> list[str]:
    """The selection dims (parameters, phase) with more than one value."""
    return [dim for dim in SELECTION_DIMS if metrics.sizes[dim] > 1]


def _selection(metrics, index: Mapping[str, int]) -> dict[str, float]:
    return {dim: float(metrics[dim].values[i]) for dim, i in index.items()}


def best_designs(metrics, radius=2) -> list[dict]:
    """For each orbit of :data:`ORBITS`, the sweep point that maximises its robust-core fraction at ``radius``.

    Returns one dict per orbit: ``orbit``, ``selection`` (the six selection values; None when the orbit's
    basin is empty at every sweep point), ``robust_core_fraction``, ``fraction`` (its basin fraction there)
    and ``robust_share`` (fraction x robust-core fraction: the robust core's share of R). Ties go to the first
    sweep point in storage order.
    """
    if radius not in RADII:
        raise BasinAtlasError(f"radius={radius!r} is not a robust-core radius; valid radii are {list(RADII)}")
    rows = []
    for orbit in ORBITS:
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


def metrics_table(metrics):
    """A pandas DataFrame with one row per slice and outcome (the ``metrics.csv`` of ``basin-atlas metrics``).

    Columns: the six selection values, ``outcome``, ``points``, ``fraction``, ``mean_steps``,
    ``robust_core_r1`` ... (NaN for an outcome that is not an orbit), then the slice's partition metrics
    (``basin_entropy``, ``boundary_basin_entropy``, ``uncertainty_exponent``, ``boundary_dimension``, ``boxes``,
    ``boundary_boxes``, and the same with suffix ``_p13_union``).
    """
    import pandas as pd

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
        for position, outcome in enumerate(OUTCOMES):
            record = {**selection, "outcome": outcome,
                      **{name: values[index][position].item() for name, values in per_outcome.items()}}
            orbit = ORBITS.index(outcome) if outcome in ORBITS else None
            for r_position, r in enumerate(RADII):
                record[f"robust_core_r{r}"] = core[index][orbit, r_position].item() if orbit is not None else math.nan
            records.append({**record, **slice_columns})
    return pd.DataFrame.from_records(records)


def _number(value, digits=4) -> str:
    return "—" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.{digits}g}"


def _arrays(metrics, name, *extra) -> np.ndarray:
    """``metrics[name]`` as numpy, selection dims first (indexing numpy is far cheaper than xarray per slice)."""
    return metrics[name].transpose(*SELECTION_DIMS, *extra).values


def metrics_markdown(metrics, radius=2) -> str:
    """The ``metrics.md`` report: per-slice partition metrics, orbit fractions, and the best-design table."""
    if radius not in RADII:
        raise BasinAtlasError(f"radius={radius!r} is not a robust-core radius; valid radii are {list(RADII)}")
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
    header = [*dims, *(f"{orbit} f / core" for orbit in ORBITS)]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for index in indices:
        cells = [f"{values[i]:g}" for values, i in zip(coordinates, index)]
        cells += [f"{_number(float(fraction[index][OUTCOMES.index(orbit)]), 3)} / "
                  f"{_number(float(core[index][position]), 3)}" for position, orbit in enumerate(ORBITS)]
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
class MetricsOutputs:
    """What :func:`write_metrics` wrote: the metrics Dataset and the paths of its files."""

    metrics: object
    dataset: Path
    table: Path
    report: Path
    figures: tuple[Path, ...]


def write_metrics(store, out, *, box=DEFAULT_BOX, radius=2, progress=False, figures=True) -> MetricsOutputs:
    """Compute :func:`atlas_metrics` and write ``metrics.zarr``, ``metrics.csv``, ``metrics.md`` and the figures.

    The figures (``continuation.png``; only for an atlas that sweeps a parameter or the phase) are
    :func:`atlas.figures.basin_continuation_figure` at ``radius``. ``out`` is created if needed; files there are
    replaced.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    metrics = atlas_metrics(store, box=box, progress=progress)
    dataset_path = out / "metrics.zarr"
    with warnings.catch_warnings():  # consolidated v3 metadata is a zarr-python extension that xarray reads
        warnings.filterwarnings("ignore", "Consolidated metadata is currently not part", UserWarning)
        metrics.to_zarr(dataset_path, mode="w", zarr_format=3, consolidated=True)
    table_path = out / "metrics.csv"
    metrics_table(metrics).to_csv(table_path, index=False)
    report_path = out / "metrics.md"
    report_path.write_text(metrics_markdown(metrics, radius), encoding="utf-8")
    written = []
    if figures and swept_dims(metrics):
        from .figures import basin_continuation_figure

        path = out / "continuation.png"
        basin_continuation_figure(metrics, radius=radius).savefig(path, dpi=110)
        written.append(path)
    elif figures:
        logger.info("the atlas sweeps no parameter and one phase: no continuation figure")
    return MetricsOutputs(metrics, dataset_path, table_path, report_path, tuple(written))
