"""``basin-atlas build SPEC --store PATH``: build an atlas, or resume it when the store already holds it."""

from __future__ import annotations

import dataclasses

import click

from ._options import echo_json, json_option

__all__ = ["command"]


@click.command("build")
@click.argument("spec_name", metavar="SPEC")
@click.option("--store", required=True, type=click.Path(file_okay=False),
              help="Atlas directory: created if new; a rerun with the same spec resumes it.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Tiles computed at once on the local cluster (default: one per core); "
                   "with a [cluster] kind = \"slurm\" spec, the number of SLURM jobs.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Use an existing dask scheduler, e.g. tcp://host:8786.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over finished tiles.")
@json_option
def command(spec_name: str, store: str, workers: int | None, scheduler: str | None, progress: bool,
            as_json: bool) -> None:
    """Build the atlas of SPEC into --store, or resume it.

    SPEC is a built-in spec name (reference, attractor) or the path of a TOML spec file
    (format: workflows/specs/reference.toml).
    """
    from ..pipeline import build
    from .spec_catalog import load_spec

    spec = load_spec(spec_name)
    report = build(spec, store, workers=workers, scheduler=scheduler, progress=progress and not as_json)
    if as_json:
        echo_json(dataclasses.asdict(report))
        return
    click.echo(f"atlas {report.store}: {report.tiles_total} tiles "
               f"({report.tiles_computed} computed, {report.tiles_resumed} resumed) in {report.seconds:.1f} s")
    click.echo(f"spec hash {report.spec_hash}")
    click.echo("label fractions: " + ", ".join(
        f"{name} {fraction:.4f}" for name, fraction in report.label_fractions.items() if fraction))
