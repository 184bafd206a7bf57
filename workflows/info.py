"""``basin-atlas info STORE``: dimensions, parameter values, completeness and label fractions."""

from __future__ import annotations

import click
import dask.array
import numpy as np
import xarray as xr

from ..atlas.schema import DIMS, LABEL_FILL
from ..kernels.labels import LABEL_NAMES
from ..pipeline import store_status

__all__ = ["command", "label_fractions"]


def label_fractions(label: xr.DataArray) -> tuple[dict[str, float], int]:
    """Fraction of each label among the written grid points, and how many points are unwritten.

    Unwritten points (tiles not built yet) hold the fill value and are left out of the fractions.
    """
    counts = dask.array.bincount(label.data.ravel().astype(np.int16) - LABEL_FILL, minlength=256).compute()
    unwritten = int(counts[0])
    written = counts.sum() - unwritten
    fractions = {name: float(counts[code - LABEL_FILL]) / written if written else 0.0 for code, name in LABEL_NAMES.items()}
    return fractions, unwritten


@click.command("info")
@click.argument("store", type=click.Path(exists=True, file_okay=False))
def command(store: str) -> None:
    """Summarize the atlas in STORE."""
    try:
        status = store_status(store)
    except ValueError as error:
        raise click.ClickException(str(error)) from None
    dataset = xr.open_zarr(store, consolidated=status.finalized)
    click.echo(f"store: {store}")
    click.echo(f"title: {dataset.attrs.get('title')}")
    click.echo(f"spec hash: {dataset.attrs.get('spec_hash')}  (basin-atlas {dataset.attrs.get('basin_atlas_version')})")
    click.echo("dimensions: " + ", ".join(f"{dim}={size}" for dim, size in dataset.sizes.items()))
    click.echo("parameters:")
    for dim in DIMS:
        coord = dataset[dim]
        units = coord.attrs.get("units", "")
        values = coord.values
        shown = (f"{values[0]:g} .. {values[-1]:g} ({len(values)} points)" if dim in ("x", "v")
                 else ", ".join(f"{value:g}" for value in values))
        click.echo(f"  {dim} [{units}]: {shown}")
    total = len(status.plan.tiles)
    present = total - len(status.missing)
    state = "finalized" if status.finalized else "not finalized (build incomplete or interrupted)"
    click.echo(f"completeness: {present}/{total} tiles ({100 * status.complete_fraction:.1f}%), {state}")
    fractions, unwritten = label_fractions(dataset.label)
    click.echo("label fractions" + (f" (of written points; {unwritten} points unwritten)" if unwritten else "") + ":")
    for name, fraction in fractions.items():
        click.echo(f"  {name:<10} {fraction:.4f}")
