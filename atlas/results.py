"""The contract of a study result, and how its tables render: what :func:`atlas.report.write_result` writes.

A study (reliability, patterns, attractor, metrics, feasibility, stability, the store summary) computes a
result object and writes nothing. A result offers (:class:`StudyResult`):

- ``outputs()``: what it renders, in the order its report lists them: :class:`Table` (``<name>.csv``, and a
  titled ``<name>.md`` when it has a title), :class:`DataFile` (an xarray Dataset as zarr, or numpy arrays as
  ``.npz``) and :class:`FigureFile` (a figure of :mod:`atlas.figures`, named here and drawn only when written);
- ``report_name`` and ``markdown()``: the report file and its text (empty name: no report);
- ``to_json()``: its numbers as plain data, written as ``<report stem>.json`` when asked for.

This module imports the standard library only, so a study that builds its result needs neither matplotlib
nor xarray for it.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

__all__ = [
    "DataFile",
    "FigureFile",
    "StudyResult",
    "Table",
    "file_names",
    "json_ready",
    "markdown_table",
    "table_csv",
    "table_markdown",
]


@dataclasses.dataclass(frozen=True)
class Table:
    """Rows of one table (dicts with the same keys), written as ``<name>.csv`` and, with a title, ``<name>.md``.

    ``columns`` defaults to the first row's keys. In CSV, None is written as an empty field, NaN as
    ``nan_text`` (None: Python's ``nan``) and floats in full precision; in Markdown, floats get ``digits``
    decimals, -inf is written as ``−inf`` and None as ``–``.
    """

    key: str
    name: str
    rows: Sequence[Mapping[str, Any]]
    columns: Sequence[str] | None = None
    title: str = ""
    note: str = ""
    digits: int = 4
    line_terminator: str = "\r\n"
    nan_text: str | None = None

    def fields(self) -> list[str]:
        return list(self.columns) if self.columns is not None else list(self.rows[0]) if self.rows else []


@dataclasses.dataclass(frozen=True)
class DataFile:
    """An xarray Dataset written as the zarr store ``name``, or ``arrays`` (name -> numpy array) as ``name``.npz.

    ``zarr_format`` and ``consolidated`` are passed to :meth:`xarray.Dataset.to_zarr` (None: xarray's default).
    """

    key: str
    name: str
    dataset: Any = None
    arrays: Mapping[str, Any] | None = None
    zarr_format: int | None = None
    consolidated: bool = False


@dataclasses.dataclass(frozen=True)
class FigureFile:
    """The figure that :mod:`atlas.figures` function ``function`` draws from ``args``/``kwargs``, saved as ``name``."""

    key: str
    name: str
    function: str
    args: tuple = ()
    kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    dpi: int = 110


class StudyResult(Protocol):
    """What :func:`write_result` renders (see the module docstring)."""

    report_name: str

    def outputs(self) -> Sequence[Table | DataFile | FigureFile]: ...

    def markdown(self) -> str: ...

    def to_json(self) -> dict: ...


# ----------------------------------------------------------------------------------------- rendering


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """The lines of a Markdown table with ``header`` and rows of already formatted cells."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(cells) + " |" for cells in rows)]


def table_markdown(table: Table) -> str:
    """``table`` as a titled Markdown document (title, the note, then the table)."""
    columns = table.fields()

    def shown(value: Any) -> str:
        if isinstance(value, float):
            return "−inf" if value == -math.inf else f"{value:.{table.digits}f}"
        return "–" if value is None else str(value)

    lines = [f"# {table.title}", "", *([table.note, ""] if table.note else []),
             *markdown_table(columns, [[shown(row[column]) for column in columns] for row in table.rows])]
    return "\n".join(lines) + "\n"


def table_csv(table: Table) -> str:
    """``table`` as CSV text (see :class:`Table` for how None, NaN and floats are written)."""

    def cell(value: Any) -> Any:
        if value is None:
            return ""
        if table.nan_text is not None and isinstance(value, float) and math.isnan(value):
            return table.nan_text
        return value

    out = io.StringIO()
    writer = csv.writer(out, lineterminator=table.line_terminator)
    columns = table.fields()
    writer.writerow(columns)
    writer.writerows([cell(row[column]) for column in columns] for row in table.rows)
    return out.getvalue()


def json_ready(value: Any) -> Any:
    """``value`` as plain JSON data: numpy scalars and arrays become numbers and lists, NaN and infinities null,
    dataclasses dicts, paths strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {field.name: json_ready(getattr(value, field.name)) for field in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(key): json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [json_ready(item) for item in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist"):
        return json_ready(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def file_names(outputs: Sequence[Table | DataFile | FigureFile]) -> dict[str, str]:
    """Output key -> the file name :func:`atlas.report.write_result` gives it with every format written
    (a titled table: its Markdown file), for a report that lists its files."""
    names = {}
    for output in outputs:
        if isinstance(output, Table):
            names[output.key] = f"{output.name}.md" if output.title else f"{output.name}.csv"
        elif isinstance(output, DataFile):
            names[output.key] = f"{output.name}.npz" if output.arrays is not None else output.name
        else:
            names[output.key] = output.name
    return names
