"""``basin-atlas patterns STORE``: success rate and time to pattern of all 125 patterns of 1-4 balls."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
from pathlib import Path

import click

from ._options import check_output_folder, open_store, overwrite_option, parameter_options, selected, store_argument
from .outputs import echo_figures
from .plan import planner_method_option

__all__ = ["command"]

#: What the command writes into --out (atlas.patterns' outputs and report); an existing one needs --overwrite.
OUTPUTS = ("patterns.md", "patterns.csv", "patterns.png")


@click.command("patterns")
@store_argument
@click.option("--seeds", default=20, show_default=True, type=click.IntRange(min=1),
              help="Planner runs (seeds 0..SEEDS-1) per pattern.")
@planner_method_option
@click.option("--ideal", is_flag=True, help="The ideal planner (true states and restitutions, first matching instant).")
@click.option("--processes", default=1, show_default=True, type=click.IntRange(1, 256),
              help="Plan the seeds in a pool of this many processes.")
@click.option("--give-up", default=300.0, show_default=True, type=float, help="Reasonable time [s] (thesis: 5 minutes).")
@click.option("--out", "out_dir", default="patterns", show_default=True, type=click.Path(file_okay=False),
              help="Folder for patterns.md, patterns.csv and the heatmap patterns.png.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over the patterns.")
@overwrite_option
@parameter_options
def command(store, seeds, method, ideal, processes, give_up, out_dir, progress, overwrite, **parameters):
    """Plan every multiset of 1-4 orbits with SEEDS seeds; write a table and a heatmap to --out."""
    from ..atlas.patterns import pattern_study
    from ..atlas.report import write_result

    check_output_folder(out_dir, "--out", outputs=OUTPUTS, overwrite=overwrite)

    study = pattern_study(open_store(store), seeds=seeds, method=method, give_up=give_up, progress=progress,
                          processes=processes, **({"ideal": True} if ideal else {}), **selected(parameters))
    out = Path(out_dir)
    written = write_result(study, out)
    click.echo(study.to_markdown())
    click.echo(f"wrote {out}/patterns.md and patterns.csv in {study.wall_time:.1f} s")
    echo_figures(written.values())
