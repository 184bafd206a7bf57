"""``basin-atlas verify STORE``: recompute every tile's hash; name each missing or altered tile.

STORE may be a build store (``pipeline.verify_store``) or a publication directory
(``publication.verify_publication``); this command decides which, and prints either report the same way.
"""

from __future__ import annotations

# The command imports the pipeline and the publication inside its function, so that `basin-atlas verify --help` loads no
# xarray, zarr, numba or matplotlib; these are layers below the CLI, and none dodges a cycle.
import dataclasses

import click

from ..atlas.stores import parse_storage_options
from ..kernels.errors import BasinAtlasError
from ._options import echo_json, json_option, storage_option, store_argument

__all__ = ["command"]


@click.command("verify")
@store_argument
@storage_option
@click.option("--against", "source", default=None, metavar="STORE",
              help="For a publication: also compare its digests with those of the build store it was made from.")
@json_option
def command(store: str, storage_options: tuple[str, ...], source: str | None, as_json: bool) -> None:
    """Check that every tile of STORE is present and matches its recorded hash (exit 1 if not).

    STORE is a local directory or an fsspec URL: a build store, or a publication directory
    (basin-atlas publish), whose MANIFEST.sha256 and per-tile hashes are checked, naming every
    altered, missing or extra file.
    """
    from ..pipeline import verify_store
    from ..publication import is_publication, verify_publication

    options = parse_storage_options(storage_options) or None
    if is_publication(store, options):
        report = verify_publication(store, options, source=source)
    elif source is not None:
        raise BasinAtlasError(f"--against {source!r} compares a publication with its source store, but {store!r} is "
                              "a build store; verify the build store alone")
    else:
        report = verify_store(store, storage_options=options)
    if as_json:
        echo_json({**dataclasses.asdict(report), "ok": report.ok})
    else:
        for line in report.findings():
            click.echo(line)
        click.echo(report.summary())
    if not report.ok:
        raise SystemExit(1)
