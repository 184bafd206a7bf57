"""``basin-atlas publish STORE --out DIR``: a finished atlas as a citable, verifiable, read-optimised dataset."""

from __future__ import annotations

# The command imports the publication inside its function, so that `basin-atlas publish --help` loads no
# xarray, zarr, numba or matplotlib; these are layers below the CLI, and none dodges a cycle.
from pathlib import Path

import click

from ..atlas.schema import DATA_LICENSE  # numpy only: the --license default has one home
from ._options import check_publication_target, store_argument
from .outputs import echo_figures

__all__ = ["command"]


@click.command("publish")
@store_argument
@click.option("--out", required=True, help="Publication directory (new or empty) or an s3:// URL.")
@click.option("--zip", "zip_copy", is_flag=True, default=False, help="Also write atlas.zarr.zip, the copy as one zip.")
@click.option("--version", "version", default="1.0.0", show_default=True, help="Version label of the dataset.")
@click.option("--license", "license_id", default=DATA_LICENSE, show_default=True,
              help="SPDX id of the data licence (CC-BY-4.0, CC0-1.0, ODbL-1.0, ...).")
@click.option("--creator", "creators", multiple=True, required=True,
              help='A creator: "Name <ORCID>" (a person), "Lab (organisation) <e-mail>" or '
                   '"Lab <https://ror.org/ROR-ID>" (an organisation), or "Name <e-mail>" (kind left unstated); '
                   'repeat for several.')
@click.option("--overwrite", is_flag=True, default=False, help="Replace what a non-empty --out holds.")
@click.option("--no-figures", is_flag=True, default=False, help="Leave the basin figures out of the data card.")
def command(store: str, out: str, zip_copy: bool, version: str, license_id: str, creators: tuple[str, ...],
            overwrite: bool, no_figures: bool) -> None:
    """Publish the finished, verified atlas STORE into --out; STORE is never changed.

    --out then holds atlas.zarr/ (one shard per variable and slice, crc32c checksums, consolidated
    metadata), atlas.zarr.zip with --zip, README.md (the data card, with figures/), MANIFEST.sha256,
    datacite.json and stac/collection.json. Check it with basin-atlas verify DIR.
    """
    from ..publication import publish

    check_publication_target(out, store)
    report = publish(store, out, zip_copy=zip_copy, version=version, license=license_id, creators=creators,
                     overwrite=overwrite, figures=not no_figures)
    click.echo(f"published {store} into {report.out}: {len(report.files)} files, {report.tiles} tiles identical "
               f"to the store, in {report.seconds:.1f} s")
    if "://" not in report.out:  # a local publication: say where the card's figures are, and how big
        echo_figures(Path(report.out) / name for name in report.files)
