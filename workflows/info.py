"""``basin-atlas info STORE``: dimensions, parameter values, completeness and label fractions."""

from __future__ import annotations

import click

from ._options import echo_json, json_option, store_argument

__all__ = ["command", "label_fractions"]


def label_fractions(label, store: str | None = None) -> tuple[dict[str, float], int]:
    """Fraction of each label among the written grid points, and how many points are unwritten.

    Unwritten points (tiles not built yet) hold the fill value and are left out of the fractions.
    ``label`` is read one (x, v) slice at a time, so memory stays at one slice; with a lazily
    indexed (non-dask) variable this also keeps dask, and with it distributed, unimported.
    With ``store`` (its location), a slice that cannot be decoded is named in one clear line.
    """
    import itertools

    import numpy as np

    from ..atlas.schema import LABEL_FILL
    from ..kernels.labels import LABEL_NAMES

    counts = np.zeros(256, dtype=np.int64)
    outer = [dim for dim in label.dims if dim not in ("x", "v")]
    for index in itertools.product(*(range(label.sizes[dim]) for dim in outer)):
        positions = dict(zip(outer, index))
        if store is None:
            block = np.asarray(label.isel(positions).values)
        else:
            from ..atlas.stores import decoded_or_named

            block = np.asarray(decoded_or_named(store, "label", label.dims, positions, f"the label slice at {positions}",
                                                lambda positions=positions: label.isel(positions).values))
        counts += np.bincount(block.ravel().astype(np.int16) - LABEL_FILL, minlength=256)
    unwritten = int(counts[0])
    written = counts.sum() - unwritten
    fractions = {name: float(counts[code - LABEL_FILL]) / written if written else 0.0 for code, name in LABEL_NAMES.items()}
    return fractions, unwritten


def summary(store: str) -> dict:
    """Everything ``info`` reports, as plain data (the ``--json`` document)."""
    from ..atlas.schema import DIMS
    from ..pipeline.verify import store_status

    status = store_status(store)
    dataset = _open_checked(store, status.finalized)
    fractions, unwritten = label_fractions(dataset.label, store)
    return {
        "store": str(store),
        "title": dataset.attrs.get("title"),
        "spec_hash": dataset.attrs.get("spec_hash"),
        "basin_atlas_version": dataset.attrs.get("basin_atlas_version"),
        "dimensions": dict(dataset.sizes),
        "coordinates": {dim: {"units": dataset[dim].attrs.get("units", ""), "values": dataset[dim].values.tolist()}
                        for dim in DIMS},
        "tiles_total": len(status.plan.tiles),
        "tiles_present": len(status.plan.tiles) - len(status.missing),
        "finalized": status.finalized,
        "unwritten_points": unwritten,
        "label_fractions": fractions,
    }


def _open_checked(store: str, finalized: bool):
    """The store as a lazily indexed Dataset, with its metadata and coordinates checked (one clear line if damaged).

    A finalized store should have consolidated metadata; without it (deleted, or a copy that
    dropped it) the store is read directly, with a warning.
    """
    import logging

    import numpy as np
    import xarray as xr

    from ..atlas.schema import DIMS
    from ..atlas.stores import METADATA_ADVICE, check_label_dtype, ignoring_build_files, reading_store
    from ..kernels.errors import BasinAtlasError

    with ignoring_build_files(), reading_store(store, "its metadata"):
        try:
            dataset = xr.open_zarr(store, consolidated=finalized, chunks=None)
        except (KeyError, ValueError) as error:
            if not finalized or "consolidated" not in str(error).lower():
                raise
            logging.getLogger(__name__).warning("store %s is finalized but has no consolidated metadata; reading it "
                                                "directly (basin-atlas verify reports it)", store)
            dataset = xr.open_zarr(store, consolidated=False, chunks=None)
    if "label" not in dataset.data_vars:
        raise BasinAtlasError(f"store={store!r} has no 'label' variable; it is not a complete atlas: "
                              + METADATA_ADVICE.format(store=store))
    check_label_dtype(dataset["label"].dtype, store)
    for dim in DIMS:
        with reading_store(store, f"the {dim!r} coordinate"):
            values = dataset[dim].values
        if not np.all(np.isfinite(values)):
            raise BasinAtlasError(f"store={store!r}: the {dim!r} coordinate has non-finite values: its chunk "
                                  f"({dim}/c/0) is missing or damaged: " + METADATA_ADVICE.format(store=store))
    return dataset


@click.command("info")
@store_argument
@json_option
def command(store: str, as_json: bool) -> None:
    """Summarize the atlas in STORE (a local directory or an fsspec URL)."""
    info = summary(store)
    if as_json:
        echo_json(info)
        return
    click.echo(f"store: {info['store']}")
    click.echo(f"title: {info['title']}")
    click.echo(f"spec hash: {info['spec_hash']}  (basin-atlas {info['basin_atlas_version']})")
    click.echo("dimensions: " + ", ".join(f"{dim}={size}" for dim, size in info["dimensions"].items()))
    click.echo("parameters:")
    for dim, coordinate in info["coordinates"].items():
        values = coordinate["values"]
        shown = (f"{values[0]:g} .. {values[-1]:g} ({len(values)} points)" if dim in ("x", "v")
                 else ", ".join(f"{value:g}" for value in values))
        click.echo(f"  {dim} [{coordinate['units']}]: {shown}")
    total, present = info["tiles_total"], info["tiles_present"]
    state = "finalized" if info["finalized"] else "not finalized (build incomplete or interrupted)"
    click.echo(f"completeness: {present}/{total} tiles ({100 * present / total:.1f}%), {state}")
    unwritten = info["unwritten_points"]
    click.echo("label fractions" + (f" (of written points; {unwritten} points unwritten)" if unwritten else "") + ":")
    for name, fraction in info["label_fractions"].items():
        click.echo(f"  {name:<10} {fraction:.4f}")
