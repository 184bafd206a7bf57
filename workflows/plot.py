"""``basin-atlas plot STORE --out FILE.png``: basins of one (parameters, phase) slice, like thesis Fig. 3.3."""

from __future__ import annotations

import click

from ._options import store_argument

__all__ = ["command", "select_slice"]


def select_slice(label, selection: dict[str, float | None]):
    """The 2-D (x, v) slice of ``label`` at the given values; an axis of length 1 needs no value.

    Selection follows :func:`basin_atlas.atlas.schema.selection_index`, the rule of every query.
    """
    from ..atlas.schema import DIMS, selection_index

    return label.isel({dim: selection_index(dim, label[dim].values, selection.get(dim)) for dim in DIMS[:6]})


@click.command("plot")
@store_argument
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
    """Plot the basins of one slice of STORE (a local directory or an fsspec URL) into --out.

    An axis with one value needs no option; a swept axis needs its value.
    """
    from ..atlas.plots import plot_basins
    from ._options import open_store

    dataset = open_store(store).dataset
    basin = select_slice(dataset.label, selection).load()
    figure = plot_basins(basin, layout=layout)
    figure.savefig(out, dpi=150)
    click.echo(f"wrote {out}")

