"""``basin-atlas evaluate STORE``: the single-ball reliability study (thesis Table 3.1, Fig. 3.9)."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
from pathlib import Path

import click

from ._options import (
    check_output_folder,
    open_store,
    overwrite_option,
    parameter_options,
    seed_option,
    selected,
    store_argument,
)
from .outputs import echo_figures

__all__ = ["command"]


def _floats(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise click.BadParameter(f"{text!r} is not a comma-separated list of numbers", param_hint="--noise") from None


@click.command("evaluate")
@store_argument
@click.option("--trials", default=100, show_default=True, type=click.IntRange(min=1),
              help="Seeded single-ball trials per orbit and method.")
@seed_option("Seed of the trials' initial states and noise draws; every method sees the same trials.")
@click.option("--noise", default="0,1e-3,1e-2", show_default=True,
              help="Measurement-noise standard deviations [m and m/s], comma-separated.")
@click.option("--methods", default="nna,waa,ca,ra,direct", show_default=True,
              help="Decision methods to compare, comma-separated (nna, waa, ca, ra, margin, thesis, direct).")
@click.option("--give-up", default=300.0, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="Seconds of chaos before a trial fails.")
@click.option("--out", "out_dir", default="evaluation", show_default=True, type=click.Path(file_okay=False),
              help="Folder for table.md, table.csv and the reliability figures.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over the trials.")
@click.option("--restitution-spread", default=0.0, show_default=True, type=click.FloatRange(min=0),
              help="Each trial ball's own e ~ N(--restitution, spread^2), looked up on the nearest slice "
                   "(an atlas over the ball's restitution, e.g. the built-in 'planner').")
@overwrite_option
@parameter_options
def command(store, trials, seed, noise, methods, give_up, out_dir, progress, restitution_spread, overwrite,
            **parameters):
    """Reliability and switching time of each interpolation method, per orbit (Table 3.1), written to --out."""
    from ..atlas.evaluation import reliability_study
    from ..atlas.report import write_result

    noise_levels = _floats(noise)
    # What write_result puts into --out (atlas.evaluation's outputs): an existing one needs --overwrite.
    outputs = ("table.md", "table.csv", *(f"reliability_noise_{sigma:g}.png" for sigma in noise_levels))
    check_output_folder(out_dir, "--out", outputs=outputs, overwrite=overwrite)

    study = reliability_study(
        open_store(store), trials=trials, seed=seed, noise_levels=noise_levels,
        methods=[m.strip() for m in methods.split(",")], give_up=give_up, progress=progress,
        restitution_spread=restitution_spread, **selected(parameters),
    )  # fmt: skip
    out = Path(out_dir)
    written = write_result(study, out)
    click.echo(study.markdown())
    click.echo(f"wrote {out / 'table.md'} and {out / 'table.csv'} in {study.wall_time:.1f} s")
    echo_figures(written.values())
