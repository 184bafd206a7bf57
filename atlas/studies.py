"""Each study computed and written in one call: the study's result, then :func:`atlas.report.write_result`.

These are the entry points of scripts and the ``basin-atlas`` commands that want the files; a notebook calls
the study (e.g. :func:`atlas.metrics.metrics_study`) and gets the numbers without writing anything. Importing
this module imports matplotlib (through :mod:`atlas.report`).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

from .basin_metrics import DEFAULT_BOX
from .feasibility import FeasibilityResult, feasibility_study
from .metrics import metrics_study, swept_dims
from .report import DEFAULT_FORMATS, write_result
from .stability import StabilityResult, stability_study
from .study_spec import StudySpec

__all__ = ["MetricsOutputs", "run_feasibility_study", "run_stability_study", "write_metrics"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class MetricsOutputs:
    """What :func:`write_metrics` wrote: the metrics Dataset and the paths of its files."""

    metrics: object
    dataset: Path
    table: Path
    report: Path
    figures: tuple[Path, ...]


def write_metrics(store, out, *, box=DEFAULT_BOX, radius=2, progress=False, figures=True) -> MetricsOutputs:
    """Compute :func:`atlas.metrics.metrics_study` and write ``metrics.zarr``, ``metrics.csv``, ``metrics.md`` and
    the figure into ``out`` (created if needed; files there are replaced).

    The figure (``continuation.png``; only for an atlas that sweeps a parameter or the phase) is
    :func:`atlas.figures.basin_continuation_figure` at ``radius``.
    """
    result = metrics_study(store, box=box, radius=radius, progress=progress)
    formats = DEFAULT_FORMATS if figures else tuple(f for f in DEFAULT_FORMATS if f != "figures")
    written = write_result(result, out, formats=formats)
    if figures and not swept_dims(result.metrics):
        logger.info("the atlas sweeps no parameter and one phase: no continuation figure")
    return MetricsOutputs(result.metrics, written["dataset"], written["table"], written["summary"],
                          tuple(path for key, path in written.items() if key == "continuation"))


def run_feasibility_study(spec: StudySpec, out, *, progress=False) -> FeasibilityResult:
    """Run :func:`atlas.feasibility.feasibility_study` and write ``feasibility.zarr``, ``feasibility.png`` and
    ``feasibility.md`` into ``out``; the result's ``files`` names them."""
    result = feasibility_study(spec, progress=progress)
    return dataclasses.replace(result, files=write_result(result, out))


def run_stability_study(spec: StudySpec, out, *, progress=False, switching=True) -> StabilityResult:
    """Run :func:`atlas.stability.stability_study` and write its files (listed in ``stability.md``) into ``out``;
    the result's ``files`` names them."""
    result = stability_study(spec, progress=progress, switching=switching)
    return dataclasses.replace(result, files=write_result(result, out))
