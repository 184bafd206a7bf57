"""``basin-atlas bifurcation SPEC --axis gamma --range 1:5 --out DIR``: the vibrated ball's bifurcation diagram.

A thin command around :mod:`atlas.bifurcation`: SPEC is a vibrated-ball spec (the built-in name
``vibrated`` or a TOML file with an ``[excitation]`` section, MODEL.md 10).  It writes
``DIR/bifurcation.png`` (impact phase or velocity against the parameter from many initial states,
the catalogue's branches stable solid and unstable dashed, period doublings marked),
``DIR/bifurcation.npz`` and ``DIR/branches.md``; with ``--basins`` also the basins of the spec's
(Gamma, e) sweep with their metrics (``basins.npz``, ``metrics.csv``, ``orbits.md``, a figure per slice).
"""

from __future__ import annotations

# The command imports the atlas inside its function, so that `basin-atlas --help` loads no numba or
# matplotlib; it is a layer below the CLI, and the import dodges no cycle.
from pathlib import Path

import click

from ..kernels.errors import BasinAtlasError
from ._options import check_output_folder, overwrite_option
from .outputs import echo_figures

__all__ = ["command", "parse_range"]

#: What the command writes into --out.
OUTPUTS = ("bifurcation.png", "bifurcation.npz", "branches.md")


def parse_range(text: str) -> tuple[float, float]:
    """``"LOW:HIGH"`` -> (low, high) with low < high, both finite; a BasinAtlasError naming --range otherwise."""
    parts = text.split(":")
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise BasinAtlasError(f"--range={text!r} is not LOW:HIGH (two numbers, e.g. 1:5)") from None
    if not (low < high) or any(v != v or v in (float("inf"), float("-inf")) for v in (low, high)):
        raise BasinAtlasError(f"--range={text!r} must be finite with LOW < HIGH")
    return low, high


def _spec_text(spec: str) -> tuple[str, str]:
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise BasinAtlasError(f"SPEC={spec!r} is not a file")
        return path.read_text(encoding="utf-8"), str(path)
    builtin = Path(__file__).parent / "specs" / f"{spec}.toml"
    if spec != "vibrated" or not builtin.is_file():
        raise BasinAtlasError(f"SPEC={spec!r} is neither a TOML file nor the built-in vibrated-ball spec 'vibrated'")
    return builtin.read_text(encoding="utf-8"), f"built-in spec {spec!r}"


@click.command("bifurcation")
@click.argument("spec", metavar="SPEC")
@click.option("--axis", type=click.Choice(["gamma", "restitution"]), default="gamma", show_default=True,
              help="The parameter along the diagram's horizontal axis.")
@click.option("--range", "value_range", default="1:5", show_default=True, help="LOW:HIGH of the parameter.")
@click.option("--values", type=click.IntRange(2, 100_000), default=1000, show_default=True, help="Parameter values.")
@click.option("--states", type=click.IntRange(1, 100_000), default=100, show_default=True,
              help="Initial states per value (balls dropped from rest at spread heights).")
@click.option("--transient", type=click.IntRange(0), default=200, show_default=True, help="Impacts dropped per ball.")
@click.option("--recorded", type=click.IntRange(1, 10_000), default=16, show_default=True, help="Impacts kept per ball.")
@click.option("--variable", type=click.Choice(["phase", "velocity"]), default="phase", show_default=True,
              help="Impact phase (t mod T)/T or post-impact velocity on the vertical axis.")
@click.option("--branches/--no-branches", default=True, show_default=True,
              help="Overlay the orbit branches found by Newton and continuation, with period doublings.")
@click.option("--basins", is_flag=True, default=False,
              help="Also compute the basins and metrics of the spec's (Gamma, e) sweep ([sweep], [grid]).")
@click.option("--workers", type=click.IntRange(1, 256), default=2, show_default=True, help="Threads.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@overwrite_option
def command(spec: str, axis: str, value_range: str, values: int, states: int, transient: int, recorded: int,
            variable: str, branches: bool, basins: bool, workers: int, out: str, overwrite: bool) -> None:
    """Bifurcation diagram of the vibrated ball of SPEC along --axis over --range (MODEL.md 10)."""
    import numpy as np

    from ..atlas.bifurcation import (
        bifurcation_diagram,
        parse_vibrated_spec,
        sweep_basins,
        sweep_figure_name,
        write_bifurcation,
        write_sweep,
    )
    from ..kernels.excitation import Harmonics

    low, high = parse_range(value_range)
    text, source = _spec_text(spec)
    vibrated = parse_vibrated_spec(text, source)
    if basins and not isinstance(vibrated.excitation, Harmonics):
        raise BasinAtlasError(f"{source}: --basins needs kind 'sinusoid' or 'harmonics'; got {vibrated.excitation!r} "
                              "(build the atlas of explicit pieces with basin-atlas build)")  # fmt: skip
    check_output_folder(out, "--out", outputs=OUTPUTS, overwrite=overwrite)
    diagram = bifurcation_diagram(vibrated.excitation, vibrated.restitution, axis=axis,
                                  values=np.linspace(low, high, values), states=states, transient=transient,
                                  recorded=recorded, rest_interval=vibrated.settings.rest_interval, branches=branches,
                                  workers=workers)  # fmt: skip
    write_bifurcation(diagram, out, variable)
    click.echo(f"{values} values x {states} states x {transient + recorded} impacts in {diagram.seconds:.2f} s "
               f"({workers} threads)")  # fmt: skip
    for name, value in diagram.flips:
        click.echo(f"period doubling of {name} at {axis} = {value:.12f}")
    if basins:
        result = sweep_basins(vibrated.excitation, vibrated.gammas, vibrated.restitutions, nx=vibrated.nx,
                              nv=vibrated.nv, settings=vibrated.settings, workers=workers)  # fmt: skip
        write_sweep(result, out)
        click.echo(f"basins of {len(vibrated.gammas)} x {len(vibrated.restitutions)} (Gamma, e) slices: "
                   f"orbits {result.orbits}")  # fmt: skip
    click.echo(f"wrote {Path(out) / 'bifurcation.npz'} and {Path(out) / 'branches.md'}")
    figures = [Path(out) / "bifurcation.png"]
    if basins:
        figures += [Path(out) / sweep_figure_name(result, i, j) for i, j in sorted(result.fractions)]
    echo_figures(figures)
