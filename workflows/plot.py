"""``basin-atlas plot STORE --out FILE.png``: basins of one (parameters, phase) slice, like thesis Fig. 3.3."""

from __future__ import annotations

import click
import numpy as np
import xarray as xr

from ..atlas.plots import plot_basins
from ..atlas.schema import DIMS

__all__ = ["command", "select_slice"]

_SELECTABLE = DIMS[:6]  # every dimension but x and v


def select_slice(label: xr.DataArray, selection: dict[str, float | None]) -> xr.DataArray:
    """The 2-D (x, v) slice of ``label`` at the given values; an axis of length 1 needs no value.

    Raises:
        click.BadParameter: a value is not on its axis, or a swept axis was not given one.
    """
    chosen = {}
    for dim in _SELECTABLE:
        values = label[dim].values
        value = selection.get(dim)
        option = "--" + dim.replace("_", "-")
        if value is None:
            if len(values) > 1:
                raise click.BadParameter(f"{dim} has {len(values)} values {values.tolist()}; choose one", param_hint=option)
            value = values[0]
        matches = np.flatnonzero(np.isclose(values, value, rtol=1e-9, atol=1e-12))
        if not len(matches):
            raise click.BadParameter(f"{value!r} is not on the {dim} axis; valid values are {values.tolist()}",
                                     param_hint=option)
        chosen[dim] = matches[0]
    return label.isel(chosen)


@click.command("plot")
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output image (.png, .pdf, .svg).")
@click.option("--layout", type=click.Choice(["map", "panels"]), default="map", show_default=True,
              help="One categorical map, or one panel per orbit as in thesis Fig. 3.3.")
@click.option("--phase", type=float, help="Switching phase (fraction of the chaos period).")
@click.option("--restitution", type=float, help="Coefficient of restitution.")
@click.option("--apex-height", type=float, help="Apex height h1 [m].")
@click.option("--impact-acceleration", type=float, help="Paddle acceleration on the impact piece [m/s^2].")
@click.option("--stroke", type=float, help="Chaos stroke A [m].")
@click.option("--chaos-acceleration", type=float, help="Chaos paddle acceleration [m/s^2].")
def command(store: str, out: str, layout: str, **selection: float | None) -> None:
    """Plot the basins of one slice of STORE into --out."""
    dataset = xr.open_zarr(store, consolidated=None)
    basin = select_slice(dataset.label, selection).load()
    figure = plot_basins(basin, layout=layout)
    figure.savefig(out, dpi=150)
    click.echo(f"wrote {out}")
