"""``basin-atlas plot STORE --out FILE.png``: basins of one (parameters, phase) slice, like thesis Fig. 3.3."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
from pathlib import Path

import click

from ..kernels.errors import BasinAtlasError
from ._options import check_output_file, open_store, parameter_options, store_argument

__all__ = ["command"]


@click.command("plot")
@store_argument
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output image (.png, .pdf, .svg).")
@click.option("--layout", type=click.Choice(["map", "panels"]), default="map", show_default=True,
              help="One categorical map, or one panel per orbit as in thesis Fig. 3.3.")
@click.option("--phase", type=float, help="Switching phase (fraction of the chaos period).")
@parameter_options
def command(store: str, out: str, layout: str, **selection: float | None) -> None:
    """Plot the basins of one slice of STORE (a local directory or an fsspec URL) into --out.

    An axis with one value needs no option; a swept axis needs its value.
    """
    from ..atlas.plots import plot_basins
    from ..atlas.schema import LABEL_FILL, select_slice

    check_output_file(out, "--out")
    dataset = open_store(store).dataset
    basin = select_slice(dataset.label, selection).load()
    unwritten = int((basin.values == LABEL_FILL).sum())
    if unwritten:
        raise BasinAtlasError(f"the selected slice of {store!r} has {unwritten} points never written (the build is "
                              "incomplete); resume it with basin-atlas build, then plot")
    figure = plot_basins(basin, layout=layout)
    formats = figure.canvas.get_supported_filetypes()
    suffix = Path(out).suffix.lstrip(".").lower()
    if suffix not in formats:
        raise BasinAtlasError(f"--out {out!r}: {suffix or 'no suffix'!r} is not an image format; valid suffixes are "
                              f"{sorted(formats)}")
    figure.savefig(out, dpi=150)
    click.echo(f"wrote {out}")

