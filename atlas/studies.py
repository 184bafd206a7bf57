"""Each study computed and written in one call: the study's result, then :func:`atlas.report.write_result`.

These are the entry points of scripts and the ``basin-atlas`` commands that want the files; a notebook calls
the study (e.g. :func:`atlas.metrics.metrics_study`) and gets the numbers without writing anything. Importing
this module imports matplotlib (through :mod:`atlas.report`).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

from .attractor import DEFAULT_LYAPUNOV_ACCELERATIONS, DEFAULT_ONSET_ACCELERATIONS, AttractorStudy, attractor_study
from .basin_metrics import DEFAULT_BOX
from .feasibility import FeasibilityResult, feasibility_study
from .metrics import metrics_study, swept_dims
from .report import DEFAULT_FORMATS, write_result
from .stability import StabilityResult, stability_study
from .study_spec import StudySpec

__all__ = ["MetricsOutputs", "run_attractor_study", "run_feasibility_study", "run_stability_study", "write_metrics"]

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


def run_attractor_study(atlas, out, *, samples=100_000, seed=0, burn_in=1_000, lyapunov_impacts=20_000,
                        onset_accelerations=DEFAULT_ONSET_ACCELERATIONS,
                        lyapunov_accelerations=DEFAULT_LYAPUNOV_ACCELERATIONS, progress=False) -> AttractorStudy:
    """Run :func:`atlas.attractor.attractor_study` (same arguments) and write its figures, tables and data into
    ``out`` (listed in its ``attractor.md``); the result's ``out`` and ``files`` name them.

    Nothing is written when the study fails (a bad argument or an atlas that cannot serve it).
    """
    result = attractor_study(atlas, samples=samples, seed=seed, burn_in=burn_in, lyapunov_impacts=lyapunov_impacts,
                             onset_accelerations=onset_accelerations, lyapunov_accelerations=lyapunov_accelerations,
                             progress=progress)
    files = write_result(result, out)
    logger.info("attractor study written to %s", out)
    return dataclasses.replace(result, out=Path(out), files=files)
