"""What a publication directory holds: its file names, the filesystem that reaches it, and whether a location is one.

A publication directory (``basin-atlas publish``) holds exactly::

    atlas.zarr/            read copy: each variable of one (parameters, phase) slice is one shard,
                           crc32c on every chunk and on the shard index, consolidated metadata,
                           tile_hashes.json (the per-tile digests of the build), no lock or ledger
    atlas.zarr.zip         the same copy as one zip (``publish(..., zip_copy=True)``)
    README.md              the data card; figures/ holds its basin figures
    MANIFEST.sha256        ``sha256sum -c`` lines for every other file, paths relative to the directory
    datacite.json          DataCite Metadata Schema 4.5 (JSON representation)
    stac/collection.json   STAC Collection with the datacube extension
"""

from __future__ import annotations

from pathlib import Path

from ..atlas.stores import MANIFEST_NAME, PUBLICATION_ZARR_NAME, StoreLocation, is_publication_location, is_url

__all__ = [
    "CARD_NAME",
    "DATACITE_NAME",
    "FIGURES_DIR",
    "MANIFEST_NAME",
    "STAC_NAME",
    "ZARR_NAME",
    "ZIP_NAME",
    "files_below",
    "is_publication",
    "publication_filesystem",
]

ZARR_NAME = PUBLICATION_ZARR_NAME
ZIP_NAME = f"{ZARR_NAME}.zip"
CARD_NAME = "README.md"
DATACITE_NAME = "datacite.json"
STAC_NAME = "stac/collection.json"
FIGURES_DIR = "figures"


def publication_filesystem(location: str | Path, storage_options: dict | None = None):
    """``(fsspec filesystem, root path)`` of a publication directory or URL; the local filesystem for a path.

    A local path is resolved, symlinks too, so that it can be compared with a store's resolved path.
    """
    return StoreLocation.of(location if is_url(location) else Path(location).resolve(), storage_options).filesystem()


def is_publication(location: str | Path, storage_options: dict | None = None) -> bool:
    """Whether ``location`` is a publication directory: a manifest or ``atlas.zarr/`` and no root ``zarr.json``.

    The rule is :func:`atlas.stores.is_publication_location`'s (the layer below the build and publication).

    Args:
        location: a local path or an fsspec URL.
        storage_options: fsspec options for a URL (endpoint, credentials; default: the environment).
    """
    return is_publication_location(location, storage_options)


def files_below(root: Path) -> list[str]:
    """Every file below the local directory ``root``, as sorted POSIX paths relative to it."""
    return sorted(path.relative_to(root).as_posix() for path in root.rglob("*") if path.is_file())
