"""``basin-atlas verify STORE``: recompute every tile's hash; name each missing or altered tile."""

from __future__ import annotations

import click

from ..pipeline import verify_store

__all__ = ["command"]


@click.command("verify")
@click.argument("store", type=click.Path(exists=True, file_okay=False))
def command(store: str) -> None:
    """Check that every tile of STORE is present and matches its recorded hash (exit 1 if not)."""
    try:
        report = verify_store(store)
    except ValueError as error:
        raise click.ClickException(str(error)) from None
    for tile_id in report.missing:
        click.echo(f"MISSING tile {tile_id}")
    for tile_id, why in report.altered.items():
        click.echo(f"ALTERED tile {tile_id}: {why}")
    for problem in report.problems:
        click.echo(f"PROBLEM {problem}")
    verdict = "OK" if report.ok else "FAILED"
    click.echo(f"{verdict}: {report.tiles_total} tiles checked against {report.reference}, "
               f"{len(report.missing)} missing, {len(report.altered)} altered, {len(report.problems)} other problems")
    if not report.ok:
        raise SystemExit(1)
