"""``basin-atlas info STORE``: dimensions, parameter values, completeness and label fractions."""

from __future__ import annotations

import click

from ._options import echo_json, json_option, store_argument

__all__ = ["command", "label_fractions"]


def label_fractions(label) -> tuple[dict[str, float], int]:
    """Fraction of each label among the written grid points, and how many points are unwritten.

    Unwritten points (tiles not built yet) hold the fill value and are left out of the fractions.
    ``label`` is read one (x, v) slice at a time, so memory stays at one slice; with a lazily
    indexed (non-dask) variable this also keeps dask, and with it distributed, unimported.
    """
    import itertools

    import numpy as np

    from ..atlas.schema import LABEL_FILL
    from ..kernels.labels import LABEL_NAMES

    counts = np.zeros(256, dtype=np.int64)
    outer = [dim for dim in label.dims if dim not in ("x", "v")]
    for index in itertools.product(*(range(label.sizes[dim]) for dim in outer)):
        block = np.asarray(label.isel(dict(zip(outer, index))).values)
        counts += np.bincount(block.ravel().astype(np.int16) - LABEL_FILL, minlength=256)
    unwritten = int(counts[0])
    written = counts.sum() - unwritten
    fractions = {name: float(counts[code - LABEL_FILL]) / written if written else 0.0 for code, name in LABEL_NAMES.items()}
    return fractions, unwritten


def summary(store: str) -> dict:
    """Everything ``info`` reports, as plain data (the ``--json`` document)."""
    import xarray as xr

    from ..atlas.schema import DIMS
    from ..atlas.stores import ignoring_build_files
    from ..pipeline.verify import store_status

    status = store_status(store)
    with ignoring_build_files():
        dataset = xr.open_zarr(store, consolidated=status.finalized, chunks=None)
    fractions, unwritten = label_fractions(dataset.label)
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
