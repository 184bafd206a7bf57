"""The summary of an atlas store: dimensions, parameter values, completeness and label fractions.

:func:`store_summary` reads the store's metadata and its labels one (x, v) slice at a time and returns a
:class:`StoreSummary`; how many tiles the build plan holds and how many are present come from the caller
(:func:`pipeline.verify.store_status` knows the plan), so this module needs nothing above the atlas.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from typing import Any

import numpy as np

from ..kernels.certificate import CLASSIFICATION_MEANINGS
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES
from .excitation_schema import stored_excitation
from .schema import LABEL_FILL, atlas_dims, stored_label_names
from .stores import METADATA_ADVICE, check_label_dtype, decoded_or_named, open_store_dataset, reading_store

__all__ = ["StoreSummary", "label_fractions", "open_summary_dataset", "store_summary"]

logger = logging.getLogger(__name__)


def label_fractions(label, store: str | None = None, names: dict[int, str] | None = None) -> tuple[dict[str, float], int]:
    """Fraction of each label among the written grid points, and how many points are unwritten.

    Unwritten points (tiles not built yet) hold the fill value and are left out of the fractions.
    ``label`` is read one (x, v) slice at a time, so memory stays at one slice; with a lazily
    indexed (non-dask) variable this also keeps dask, and with it distributed, unimported.
    With ``store`` (its location), a slice that cannot be decoded is named in one clear line.
    ``names``: code -> name of the atlas's labels (``atlas.schema.stored_label_names``); None: MODEL.md 4's.
    """
    counts = np.zeros(256, dtype=np.int64)
    outer = [dim for dim in label.dims if dim not in ("x", "v")]
    for index in itertools.product(*(range(label.sizes[dim]) for dim in outer)):
        positions = dict(zip(outer, index))
        if store is None:
            block = np.asarray(label.isel(positions).values)
        else:
            block = np.asarray(decoded_or_named(store, "label", label.dims, positions, f"the label slice at {positions}",
                                                lambda positions=positions: label.isel(positions).values))
        counts += np.bincount(block.ravel().astype(np.int16) - LABEL_FILL, minlength=256)
    unwritten = int(counts[0])
    written = counts.sum() - unwritten
    names = LABEL_NAMES if names is None else names
    fractions = {name: float(counts[code - LABEL_FILL]) / written if written else 0.0 for code, name in names.items()}
    return fractions, unwritten


def open_summary_dataset(store: str, finalized: bool):
    """The store as a lazily indexed Dataset, with its metadata and coordinates checked (one clear line if damaged).

    A finalized store should have consolidated metadata; without it (deleted, or a copy that
    dropped it) the store is read directly (:func:`atlas.stores.open_store_dataset`), with a warning.
    """
    with reading_store(store, "its metadata"):
        dataset, consolidated = open_store_dataset(store, consolidated=finalized, missing_only=True)
    if finalized and not consolidated:
        logger.warning("store %s is finalized but has no consolidated metadata; reading it directly "
                       "(basin-atlas verify reports it)", store)
    if "label" not in dataset.data_vars:
        raise BasinAtlasError(f"store={store!r} has no 'label' variable; it is not a complete atlas: "
                              + METADATA_ADVICE.format(store=store))
    check_label_dtype(dataset["label"].dtype, store)
    for dim in atlas_dims(dataset):
        with reading_store(store, f"the {dim!r} coordinate"):
            values = dataset[dim].values
        if not np.all(np.isfinite(values)):
            raise BasinAtlasError(f"store={store!r}: the {dim!r} coordinate has non-finite values: its chunk "
                                  f"({dim}/c/0) is missing or damaged: " + METADATA_ADVICE.format(store=store))
    return dataset


@dataclasses.dataclass(frozen=True)
class StoreSummary:
    """What ``basin-atlas info`` reports about a store (:meth:`to_json` is its ``--json`` document).

    ``coordinates`` maps each dimension to its ``units`` and ``values``; ``label_fractions`` are over the
    written points (``unwritten_points`` left out).
    """

    store: str
    title: Any
    spec_hash: Any
    basin_atlas_version: Any
    dimensions: dict[str, int]
    coordinates: dict[str, dict[str, Any]]
    tiles_total: int
    tiles_present: int
    finalized: bool
    unwritten_points: int
    label_fractions: dict[str, float]
    classification: str = "model"  # the atlas's attribute; an atlas from before the attribute was built so
    report_name: str = ""
    #: an [excitation] atlas's paddle (MODEL.md 10), from its excitation_* attributes; "" for the thesis designs
    excitation: str = ""

    def outputs(self) -> list:
        return []

    def lines(self) -> list[str]:
        """The summary as the lines ``basin-atlas info`` prints."""
        lines = [f"store: {self.store}", f"title: {self.title}",
                 f"spec hash: {self.spec_hash}  (basin-atlas {self.basin_atlas_version})",
                 f"classification: {self.classification} ({CLASSIFICATION_MEANINGS.get(self.classification, 'unknown')})",
                 *([f"excitation: {self.excitation}"] if self.excitation else []),
                 "dimensions: " + ", ".join(f"{dim}={size}" for dim, size in self.dimensions.items()), "parameters:"]
        for dim, coordinate in self.coordinates.items():
            values = coordinate["values"]
            shown = (f"{values[0]:g} .. {values[-1]:g} ({len(values)} points)" if dim in ("x", "v")
                     else ", ".join(f"{value:g}" for value in values))
            lines.append(f"  {dim} [{coordinate['units']}]: {shown}")
        total, present = self.tiles_total, self.tiles_present
        state = "finalized" if self.finalized else "not finalized (build incomplete or interrupted)"
        lines.append(f"completeness: {present}/{total} tiles ({100 * present / total:.1f}%), {state}")
        unwritten = self.unwritten_points
        lines.append("label fractions" + (f" (of written points; {unwritten} points unwritten)" if unwritten else "")
                     + ":")
        lines += [f"  {name:<10} {fraction:.4f}" for name, fraction in self.label_fractions.items()]
        return lines

    def markdown(self) -> str:
        return "\n".join(self.lines()) + "\n"

    def to_json(self) -> dict:
        return {field.name: getattr(self, field.name) for field in dataclasses.fields(self)
                if field.name != "report_name"}


def store_summary(store: str, *, tiles_total: int, tiles_present: int, finalized: bool) -> StoreSummary:
    """The :class:`StoreSummary` of the atlas at ``store``, given its build plan's tile counts and whether it is
    finalized (as :func:`pipeline.verify.store_status` finds them).

    Raises:
        BasinAtlasError: the store's metadata, a coordinate or a label slice is missing or damaged.
    """
    dataset = open_summary_dataset(store, finalized)
    fractions, unwritten = label_fractions(dataset.label, store, stored_label_names(dataset))
    return StoreSummary(
        store=str(store),
        title=dataset.attrs.get("title"),
        spec_hash=dataset.attrs.get("spec_hash"),
        basin_atlas_version=dataset.attrs.get("basin_atlas_version"),
        dimensions=dict(dataset.sizes),
        coordinates={dim: {"units": dataset[dim].attrs.get("units", ""), "values": dataset[dim].values.tolist()}
                     for dim in atlas_dims(dataset)},
        tiles_total=tiles_total,
        tiles_present=tiles_present,
        finalized=finalized,
        unwritten_points=unwritten,
        label_fractions=fractions,
        classification=str(dataset.attrs.get("classification", "model")),
        excitation=", ".join(f"{key} = {f'[{len(value)} values]' if isinstance(value, list) and len(value) > 8 else value}"
                             for key, value in (stored_excitation(dataset.attrs) or {}).items()),  # pieces: their count
    )
