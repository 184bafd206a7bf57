"""One writer for every study result (:mod:`atlas.results`): its report, tables, JSON, data files and figures.

:func:`write_result` renders any :class:`atlas.results.StudyResult`, so each file format is written by one
piece of code. This module imports :mod:`atlas.figures` and so matplotlib (the ``[plots]`` extra); the studies
and their results do not.
"""

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..kernels.errors import BasinAtlasError
from . import figures as figure_functions
from .results import DataFile, FigureFile, StudyResult, Table, json_ready, table_csv, table_markdown

__all__ = ["DEFAULT_FORMATS", "FORMATS", "write_result"]

logger = logging.getLogger(__name__)

#: What :func:`write_result` can write: the report, the tables' CSV, JSON, the data files and the figures.
FORMATS = ("md", "csv", "json", "data", "figures")
#: The formats written unless asked otherwise (JSON only on request).
DEFAULT_FORMATS = ("md", "csv", "data", "figures")


# ------------------------------------------------------------------------------------------- writing


def _write_data(data: DataFile, path: Path) -> None:
    if data.arrays is not None:
        np.savez_compressed(path, **data.arrays)
        return
    options = {} if data.zarr_format is None else {"zarr_format": data.zarr_format}
    with warnings.catch_warnings():
        # consolidated v3 metadata is a zarr-python extension that xarray reads; string coordinates have no
        # zarr v3 specification yet: both warnings are expected
        warnings.filterwarnings("ignore", "Consolidated metadata is currently not part", UserWarning)
        warnings.filterwarnings("ignore", message=".*does not have a Zarr V3 specification.*")
        data.dataset.to_zarr(path, mode="w", consolidated=data.consolidated, **options)


def _draw(spec: FigureFile, path: Path) -> None:
    draw: Callable = getattr(figure_functions, spec.function)
    draw(*spec.args, **spec.kwargs).savefig(path, dpi=spec.dpi)
    logger.debug("wrote %s", path)


def write_result(result: StudyResult, out: str | Path, *, formats: Sequence[str] = DEFAULT_FORMATS) -> dict[str, Path]:
    """Render ``result`` into the folder ``out`` (created if needed; its files there are replaced).

    Args:
        result: a study result (:class:`StudyResult`).
        out: the output folder.
        formats: which of :data:`FORMATS` to write: ``md`` the report and the titled tables' Markdown, ``csv``
            the tables, ``json`` ``to_json()`` beside the report, ``data`` the zarr and npz files, ``figures``
            the figures.

    Returns:
        output key -> path written, in the order of ``result.outputs()``, then ``"summary"`` (the report) and
        ``"json"``. A titled table's key names its Markdown file when ``md`` is written.
    """
    unknown = sorted(set(formats) - set(FORMATS))
    if isinstance(formats, str) or unknown:
        raise BasinAtlasError(f"formats={formats!r}: {unknown or formats!r} not understood; choose from {list(FORMATS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    for output in result.outputs():
        if isinstance(output, Table):
            if "csv" in formats:
                path = out / f"{output.name}.csv"
                path.write_text(table_csv(output), encoding="utf-8", newline="")
                written[output.key] = path
            if "md" in formats and output.title:
                path = out / f"{output.name}.md"
                path.write_text(table_markdown(output), encoding="utf-8")
                written[output.key] = path
        elif isinstance(output, DataFile) and "data" in formats:
            path = out / (f"{output.name}.npz" if output.arrays is not None else output.name)
            _write_data(output, path)
            written[output.key] = path
        elif isinstance(output, FigureFile) and "figures" in formats:
            path = out / output.name
            _draw(output, path)
            written[output.key] = path
    if result.report_name and "md" in formats:
        written["summary"] = out / result.report_name
        written["summary"].write_text(result.markdown(), encoding="utf-8")
    if "json" in formats:
        stem = Path(result.report_name).stem if result.report_name else "result"
        written["json"] = out / f"{stem}.json"
        written["json"].write_text(json.dumps(json_ready(result.to_json()), indent=2, sort_keys=True) + "\n",
                                   encoding="utf-8")
    return written
