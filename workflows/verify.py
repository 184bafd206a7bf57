"""``basin-atlas verify STORE``: recompute every tile's hash; name each missing or altered tile."""

from __future__ import annotations

import dataclasses

import click

from ._options import echo_json, json_option, storage_option, store_argument

__all__ = ["command"]


@click.command("verify")
@store_argument
@storage_option
@json_option
def command(store: str, storage_options: tuple[str, ...], as_json: bool) -> None:
    """Check that every tile of STORE is present and matches its recorded hash (exit 1 if not).

    STORE is a local directory or an fsspec URL: a build store, or a publication directory
    (basin-atlas publish), whose MANIFEST.sha256 and per-tile hashes are checked, naming every
    altered, missing or extra file.
    """
    from ..atlas.stores import parse_storage_options
    from ..pipeline import verify_store

    report = verify_store(store, storage_options=parse_storage_options(storage_options) or None)
    if as_json:
        echo_json({**dataclasses.asdict(report), "ok": report.ok})
    else:
        kind = getattr(report, "item_prefix", "tile ")  # a publication's report names files and tiles itself
        for tile_id in report.missing:
            click.echo(f"MISSING {kind}{tile_id}")
        for tile_id, why in report.altered.items():
            click.echo(f"ALTERED {kind}{tile_id}: {why}")
        for name in getattr(report, "extra", ()):
            click.echo(f"EXTRA {name}: not in the manifest")
        for problem in report.problems:
            click.echo(f"PROBLEM {problem}")
        verdict = "OK" if report.ok else "FAILED"
        click.echo(f"{verdict}: {report.tiles_total} tiles checked against {report.reference}, "
                   f"{len(report.missing)} missing, {len(report.altered)} altered, {len(report.problems)} other problems")
    if not report.ok:
        raise SystemExit(1)
