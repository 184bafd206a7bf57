"""The basin metrics of one (x, v) slice, eagerly with numpy, exactly as MODEL.md section 8 defines them.

- ``fraction``: each outcome's points over the points in R (OUTSIDE never counts);
- ``basin_entropy`` S_b and ``boundary_basin_entropy`` S_bb (Daza et al. 2016): boxes of b x b points
  from index (0, 0), incomplete edge boxes and boxes holding an OUTSIDE point dropped, natural log;
- ``uncertain_fraction`` f(k) for k = 1, 2, 4, 8, 16, the ``uncertainty_exponent`` alpha of the least-squares
  fit ln f = alpha ln k + c, and the ``boundary_dimension`` D = 2 - alpha;
- ``mean_steps``: the mean ``steps`` (deciding impact) over each outcome's points;
- ``robust_core_fraction``: for each orbit and r = 1, 2, 4, 8, the share of its basin points whose ``margin``
  is >= r.

Outcomes are the label codes other than OUTSIDE (:data:`METRIC_OUTCOMES`; P13A, P13B and P13C distinct), plus
the P13 union where a metric is per outcome. The partition metrics (entropies, uncertainty) are given twice:
over the outcomes (``"outcomes"``, the definition) and with the three P13 phases merged (``"p13_union"``).
:mod:`atlas.metrics` runs this over every slice of an atlas.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..kernels import basin_margin, membership_table
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import (
    LABEL_CODES,
    LABEL_NAMES,
    ORBIT_NAMES,
    OUTCOME_CODES,
    OUTSIDE,
    P13_UNION,
    P13_UNION_NAME,
)
from .schema import LABEL_FILL, MARGIN_LIMIT, label_names

__all__ = [
    "CORE_ORBITS",
    "DEFAULT_BOX",
    "METRIC_OUTCOMES",
    "MetricAxes",
    "OFFSETS",
    "P13_UNION_NAME",
    "PARTITIONS",
    "RADII",
    "SliceMetrics",
    "box_entropy",
    "dense_labels",
    "metric_axes",
    "slice_metrics",
    "uncertain_fractions",
    "uncertainty_exponent",
]

#: Default box edge b of the basin entropy [grid points].
DEFAULT_BOX = 5
#: Offsets k [grid points] of the uncertainty exponent fit.
OFFSETS = (1, 2, 4, 8, 16)
#: Erosion radii r [cells] of the robust core.
RADII = (1, 2, 4, 8)
#: Outcome names of the per-outcome metrics: each outcome code's name (kernels.labels.OUTCOME_CODES), then the
#: P13 union.
METRIC_OUTCOMES = (*(LABEL_NAMES[code] for code in OUTCOME_CODES), P13_UNION_NAME)
#: Orbit names of the robust core: the atlas's orbits (kernels.labels.ORBIT_NAMES), then the P13 union.
CORE_ORBITS = (*ORBIT_NAMES, P13_UNION_NAME)
#: The partitions of the grid that the entropies and the uncertainty exponent are computed over.
PARTITIONS = ("outcomes", "p13_union")

_CODE_COUNT = len(LABEL_NAMES)  # codes -1..10 -> bins 0..11
#: label code + 1 -> the code in the "p13_union" partition (every P13 phase becomes the first).
_UNION_REMAP = np.array([code if code not in P13_UNION else P13_UNION[0] for code in sorted(LABEL_NAMES)],
                        dtype=np.int8)


@dataclasses.dataclass(frozen=True)
class MetricAxes:
    """What the per-outcome, robust-core and partition metrics of an atlas run over.

    ``outcomes`` and ``core``: (name, its label codes) each; ``partitions``: the partition names. The
    thesis's (:data:`METRIC_OUTCOMES`, :data:`CORE_ORBITS`, :data:`PARTITIONS`, with the P13 union) or an
    [excitation] atlas's own orbits (MODEL.md 10; one code each, no union): :func:`metric_axes`.
    """

    outcomes: tuple[tuple[str, tuple[int, ...]], ...]
    core: tuple[tuple[str, tuple[int, ...]], ...]
    partitions: tuple[str, ...]
    #: the stored ``margin``'s orbits, in storage order (its first axis)
    margin_orbits: tuple[str, ...]

    @property
    def highest_code(self) -> int:
        return max(code for _, codes in self.outcomes for code in codes)


def metric_axes(orbits=None) -> MetricAxes:
    """The :class:`MetricAxes` of an atlas whose ``orbit`` dimension holds ``orbits`` ((name, code) pairs,
    ``atlas.schema.atlas_orbits``); None: the thesis designs' (MODEL.md 4, with the P13 union)."""
    if orbits is None:
        return MetricAxes(tuple((LABEL_NAMES[code], (code,)) for code in OUTCOME_CODES) + ((P13_UNION_NAME, P13_UNION),),
                          tuple((name, (LABEL_CODES[name],)) for name in ORBIT_NAMES) + ((P13_UNION_NAME, P13_UNION),),
                          PARTITIONS, ORBIT_NAMES)
    names = label_names(orbits)
    return MetricAxes(tuple((name, (code,)) for code, name in names.items() if code != OUTSIDE),
                      tuple((name, (code,)) for name, code in orbits), ("outcomes",),
                      tuple(name for name, _ in orbits))


def dense_labels(labels) -> np.ndarray:
    """Labels renumbered 0, 1, ... by code order (OUTSIDE stays -1): the same partition, with codes
    :func:`box_entropy` bins (an [excitation] atlas's own codes reach 127)."""
    codes = np.unique(labels[labels != OUTSIDE])
    dense = np.full(labels.shape, OUTSIDE, dtype=np.int8)
    for index, code in enumerate(codes.tolist()):
        dense[labels == code] = index
    return dense



@dataclasses.dataclass(frozen=True)
class SliceMetrics:
    """The MODEL.md section 8 metrics of one (x, v) slice (see the module docstring).

    Arrays run over :data:`METRIC_OUTCOMES` (``fraction``, ``mean_steps``, ``points``), :data:`CORE_ORBITS` x :data:`RADII`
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


def _check_labels(labels, highest=None) -> np.ndarray:
    highest = max(LABEL_NAMES) if highest is None else highest
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.dtype.kind not in "iu":
        raise BasinAtlasError(f"labels must be a 2-D integer (x, v) array; got dtype {labels.dtype} and shape "
                              f"{labels.shape}")
    if labels.size and (labels.min() < OUTSIDE or labels.max() > highest):
        unwritten = int(np.count_nonzero(labels == LABEL_FILL))
        hint = f" ({unwritten} points never written: the atlas is incomplete)" if unwritten else ""
        raise BasinAtlasError(f"labels hold codes in [{labels.min()}, {labels.max()}]{hint}; valid label codes "
                              f"are {OUTSIDE}..{highest} (MODEL.md section 4)")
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
    return basin_margin(np.ascontiguousarray(labels), membership_table(P13_UNION), MARGIN_LIMIT)


def _robust_core(labels, margin, axes) -> np.ndarray:
    """(len(axes.core), len(RADII)) share of each orbit's basin points with margin >= r."""
    core = np.full((len(axes.core), len(RADII)), np.nan)
    for position, (orbit, codes) in enumerate(axes.core):
        basin = np.isin(labels, codes)
        size = int(basin.sum())
        if size == 0:
            continue
        if orbit not in axes.margin_orbits:  # the P13 union
            orbit_margin = _union_margin(labels)
        elif margin is None:
            orbit_margin = basin_margin(np.ascontiguousarray(labels), membership_table(codes), MARGIN_LIMIT)
        else:
            orbit_margin = margin[axes.margin_orbits.index(orbit)]
        histogram = np.bincount(np.clip(orbit_margin[basin].astype(np.int64), 0, max(RADII)), minlength=max(RADII) + 1)
        at_least = np.cumsum(histogram[::-1])[::-1]  # at_least[r] = points with margin >= r
        core[position] = at_least[list(RADII)] / size
    return core


def slice_metrics(labels, steps=None, margin=None, *, box=DEFAULT_BOX, orbits=None) -> SliceMetrics:
    """The MODEL.md section 8 metrics of one (x, v) slice, eagerly.

    Args:
        labels: integer (nx, nv) label codes (MODEL.md section 4).
        steps: the (nx, nv) deciding impacts, or None (``mean_steps`` is then NaN).
        margin: the stored int8 (7, nx, nv) ``margin``, one per :data:`kernels.labels.ORBIT_NAMES`, or None to
            compute it from the labels (``kernels.basin_margin``, the kernel that made the stored one). The P13
            union's margin is always computed from the labels.
        box: the box edge b of the basin entropy, an integer >= 1.
        orbits: an [excitation] atlas's (name, code) orbits (MODEL.md 10; ``atlas.schema.atlas_orbits``):
            the metrics then run over :func:`metric_axes` of them (its own orbits, no P13 union); the
            margin holds one per orbit. None: the thesis designs'.

    Raises:
        BasinAtlasError: bad shapes, codes outside MODEL.md section 4 (an unwritten, incomplete slice), or a bad box.
    """
    if isinstance(box, bool) or not isinstance(box, (int, np.integer)) or box < 1:
        raise BasinAtlasError(f"box={box!r} is not a box edge; give an integer number of grid points >= 1")
    box = int(box)
    axes = metric_axes(orbits)
    labels = _check_labels(labels, axes.highest_code)
    if steps is not None:
        steps = np.asarray(steps)
        if steps.shape != labels.shape:
            raise BasinAtlasError(f"steps has shape {steps.shape}; the labels have {labels.shape}")
    if margin is not None:
        margin = np.asarray(margin)
        expected = (len(axes.margin_orbits), *labels.shape)
        if margin.shape != expected:
            raise BasinAtlasError(f"margin has shape {margin.shape}; expected {expected} "
                                  f"(one per orbit {axes.margin_orbits})")
        if margin.size and margin.min() < 0:
            raise BasinAtlasError("margin holds negative values (never written); finalize the atlas first")

    bins = labels.ravel().astype(np.int64) - OUTSIDE
    size = max(_CODE_COUNT, axes.highest_code - OUTSIDE + 1)
    counts = np.bincount(bins, minlength=size)
    # Each outcome sums its codes' counts (one code, or the P13 union's three).
    points = np.array([counts[[code - OUTSIDE for code in codes]].sum() for _, codes in axes.outcomes])
    in_region = int(counts[1:].sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = points / in_region if in_region else np.full(points.shape, np.nan)
        if steps is None:
            mean_steps = np.full(points.shape, np.nan)
        else:
            sums = np.bincount(bins, weights=steps.ravel().astype(np.float64), minlength=size)
            step_sums = np.array([sums[[code - OUTSIDE for code in codes]].sum() for _, codes in axes.outcomes])
            mean_steps = np.where(points > 0, step_sums / np.where(points > 0, points, 1), np.nan)

    if orbits is None:
        partitions = {"outcomes": labels, "p13_union": _UNION_REMAP[labels.astype(np.int64) - OUTSIDE]}
    else:
        partitions = {"outcomes": dense_labels(labels)}
    entropies = [box_entropy(partitions[name], box) for name in axes.partitions]
    uncertainty = [uncertain_fractions(partitions[name]) for name in axes.partitions]
    alpha = np.array([uncertainty_exponent(fractions) for _, fractions in uncertainty])
    return SliceMetrics(
        box=box,
        points_in_region=in_region,
        points=points.astype(np.int64),
        fraction=np.asarray(fraction, dtype=np.float64),
        mean_steps=np.asarray(mean_steps, dtype=np.float64),
        robust_core_fraction=_robust_core(labels, margin, axes),
        boxes=np.array([entry[0] for entry in entropies], dtype=np.int64),
        boundary_boxes=np.array([entry[1] for entry in entropies], dtype=np.int64),
        basin_entropy=np.array([entry[2] for entry in entropies]),
        boundary_basin_entropy=np.array([entry[3] for entry in entropies]),
        uncertainty_points=np.stack([counted for counted, _ in uncertainty]),
        uncertain_fraction=np.stack([fractions for _, fractions in uncertainty]),
        uncertainty_exponent=alpha,
        boundary_dimension=2.0 - alpha,
    )
