"""``basin-atlas plot STORE --out FILE.png``: basins of one (parameters, phase) slice, like thesis Fig. 3.3."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
from pathlib import Path

import click

from ..kernels.errors import BasinAtlasError
from ._options import check_output_file, open_store, overwrite_option, parameter_options, selected, store_argument
from .outputs import IMAGE_SUFFIXES, file_description

__all__ = ["command", "echo_figure"]


@click.command("plot")
@store_argument
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output image (.png, .pdf, .svg).")
@click.option("--layout", type=click.Choice(["map", "panels"]), default="map", show_default=True,
              help="One categorical map, or one panel per orbit as in thesis Fig. 3.3.")
@click.option("--show", is_flag=True, default=False,
              help="Also open the figure in a window (needs a display and an interactive matplotlib backend).")
@click.option("--phase", type=float, help="Switching phase (fraction of the chaos period; an [excitation] atlas's: "
                                         "the paddle phase of the initial state).")
@overwrite_option
@parameter_options
def command(store: str, out: str, layout: str, show: bool, overwrite: bool, **selection: float | None) -> None:
    """Plot the basins of one slice of STORE (a local directory or an fsspec URL) into --out.

    An axis with one value needs no option; a swept axis needs its value. Prints the file's path and size.
    """
    from ..atlas.plots import basin_figure
    from ..atlas.schema import LABEL_FILL, select_slice

    check_output_file(out, "--out", suffixes=IMAGE_SUFFIXES, overwrite=overwrite, what="image")
    dataset = open_store(store).dataset
    basin = select_slice(dataset.label, selected(selection)).load()
    unwritten = int((basin.values == LABEL_FILL).sum())
    if unwritten:
        raise BasinAtlasError(f"the selected slice of {store!r} has {unwritten} points never written (the build is "
                              "incomplete); resume it with basin-atlas build, then plot")
    figure = basin_figure(basin, layout=layout)
    formats = figure.canvas.get_supported_filetypes()
    suffix = Path(out).suffix.lstrip(".").lower()
    if suffix not in formats:
        raise BasinAtlasError(f"--out {out!r}: {suffix or 'no suffix'!r} is not an image format; valid suffixes are "
                              f"{sorted(formats)}")
    figure.savefig(out, dpi=150)
    echo_figure(out)
    if show:
        show_figure(basin, layout)


def echo_figure(path) -> None:
    """Print ``wrote PATH (SIZE)`` for a written figure."""
    click.echo(f"wrote {file_description(path)}")


def show_figure(basin, layout: str) -> None:
    """Open the basins in a pyplot window; a headless session gets one line, not a silent no-op."""
    import matplotlib
    import matplotlib.pyplot as plt

    from ..atlas.plots import plot_basins

    backend = matplotlib.get_backend()
    if backend.lower() in {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"}:
        click.echo(f"--show: matplotlib's backend is {backend!r} (no display); open the file instead", err=True)
        return
    plot_basins(basin, layout=layout)
    plt.show()
