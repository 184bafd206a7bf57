"""``basin-atlas patterns STORE``: success rate and time to pattern of all 125 patterns of 1-4 balls."""

from __future__ import annotations

from pathlib import Path

import click
from tqdm import tqdm

__all__ = ["command"]


@click.command("patterns")
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--seeds", default=20, show_default=True, type=click.IntRange(min=1))
@click.option("--method", default="ra", show_default=True, type=click.Choice(["nna", "waa", "ca", "ra", "margin", "thesis", "direct"], case_sensitive=False))
@click.option("--give-up", default=300.0, show_default=True, type=float, help="Reasonable time [s] (thesis: 5 minutes).")
@click.option("--out", "out_dir", default="patterns", show_default=True, type=click.Path(file_okay=False))
def command(store, seeds, method, give_up, out_dir):
    """Plan every multiset of 1-4 orbits with SEEDS seeds; write a table and a heatmap to --out."""
    from .. import atlas
    from ..atlas.figures import patterns_figure
    from ..atlas.patterns import all_patterns, pattern_study

    patterns = all_patterns()
    with tqdm(total=len(patterns), unit="pattern", desc="patterns") as bar:
        try:
            study = pattern_study(atlas.open(store), seeds=seeds, method=method, give_up=give_up, progress=lambda _: bar.update())
        except ValueError as error:
            raise click.ClickException(str(error)) from None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = study.to_markdown()
    (out / "patterns.md").write_text(f"# All patterns, method {method.upper()}, {seeds} seeds, give up {give_up:g} s\n\n{table}\n")
    (out / "patterns.csv").write_text(study.to_csv())
    patterns_figure(study, out / "patterns.png")
    click.echo(table)
    click.echo(f"wrote {out}/patterns.md, patterns.csv and patterns.png in {study.wall_time:.1f} s")
