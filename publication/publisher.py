"""``publish(store, out, ...)``: a finished, verified build store as a citable, verifiable publication.

It never changes ``store``. Everything is written into a staging directory beside ``out`` (or a
temporary directory, for an ``s3://`` target) and moved into place last; ``MANIFEST.sha256`` is
the last file written, so an interrupted publish leaves nothing that ``verify_publication``
accepts. The files it writes are those of :mod:`.layout`.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..atlas.schema import DATA_LICENSE
from ..atlas.stores import is_url
from ..kernels.errors import BasinAtlasError
from ..pipeline import store as atlas_store
from ..pipeline.metadata import consolidate_through_zarr, read_root_attrs
from ..pipeline.verify import StoreStatus, store_status, verify_store
from .card import basin_figures, data_card
from .datacite import datacite_record, validate_datacite
from .layout import (
    CARD_NAME,
    DATACITE_NAME,
    FIGURES_DIR,
    MANIFEST_NAME,
    STAC_NAME,
    ZARR_NAME,
    ZIP_NAME,
    files_below,
    publication_filesystem,
)
from .manifest import write_checksum_manifest
from .metadata import Creator, PublicationInfo, check_license, check_version, parse_creators, publication_info
from .read_copy import (
    check_read_copy,
    write_digests,
    write_read_copy,
    write_zip_copy,
)
from .stac import stac_collection, validate_stac

__all__ = ["PublishReport", "publish"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PublishReport:
    """What :func:`publish` wrote.

    Attributes:
        out: the publication directory or URL.
        files: every file of the publication, relative to ``out`` (as in the manifest, plus it).
        tiles: tiles whose values were checked identical to the store.
        seconds: wall time in all; ``figure_seconds`` of it went into the card's figures.
    """

    out: str
    files: tuple[str, ...]
    tiles: int
    seconds: float
    figure_seconds: float


def publish(store: str | Path, out: str | Path, *, zip_copy: bool = False, version: str = "1.0.0",
            license: str = DATA_LICENSE, creators: Iterable[str | Creator] = (), overwrite: bool = False,
            figures: bool = True, storage_options: dict | None = None) -> PublishReport:
    """Publish the finished, verified atlas ``store`` into ``out`` (a directory or an ``s3://`` URL).

    Args:
        store: a finalized build store (local directory).
        out: the publication directory (new or empty unless ``overwrite``) or an fsspec URL.
        zip_copy: also write ``atlas.zarr.zip``.
        version: the dataset version label.
        license: SPDX id of the data licence (``publication.DATA_LICENSES``).
        creators: at least one ``"Name <ORCID or e-mail>"`` (or :class:`Creator`).
        overwrite: replace a non-empty ``out``.
        figures: draw the card's basin figures (matplotlib).
        storage_options: fsspec options for a URL ``out`` (endpoint, credentials; or the environment).

    Raises:
        BasinAtlasError: bad licence, creator or version; an incomplete, unfinalized or altered store;
            a non-empty ``out`` without ``overwrite``.
    """
    started = time.perf_counter()
    # Bad arguments are refused before anything is read or written.
    license_id, version, creators = check_license(license), check_version(version), parse_creators(creators)
    filesystem, root = publication_filesystem(out, storage_options)
    _check_out(filesystem, root, str(out), overwrite, str(store))
    status = _check_store(store)
    issued = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    info = publication_info(read_root_attrs(store), version=version, license_id=license_id,
                            creators=creators, issued=issued)
    if is_url(out):
        staging = Path(tempfile.mkdtemp(prefix="basin-atlas-publish-"))
    else:
        Path(root).parent.mkdir(parents=True, exist_ok=True)
        staging = Path(root).with_name(f".{Path(root).name}.{uuid.uuid4().hex[:8]}.publishing")
        staging.mkdir()
    try:
        figure_seconds = _stage(store, staging, status, info, zip_copy=zip_copy, figures=figures)
        files = _install(staging, filesystem, root, str(out), overwrite)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    seconds = time.perf_counter() - started
    logger.info("published %s into %s in %.2f s (%.2f s of figures)", store, out, seconds, figure_seconds)
    return PublishReport(str(out), tuple(files), len(status.plan.tiles), seconds, figure_seconds)


def _check_out(filesystem, root: str, out: str, overwrite: bool, store: str) -> None:
    """Refuse an ``out`` that overlaps the store, is a file, or is not empty (unless ``overwrite``)."""
    if not is_url(out):
        resolved, store_root = Path(root), Path(store).resolve()
        if resolved == store_root or store_root in resolved.parents or resolved in store_root.parents:
            raise BasinAtlasError(f"--out {out!r} overlaps the store {store!r}; a publication never changes its store. "
                                  "Choose a directory outside it")
        if resolved.exists() and not resolved.is_dir():
            raise BasinAtlasError(f"--out {out!r} is a file; give a directory (new or empty, or --overwrite)")
    if filesystem.exists(root) and filesystem.ls(root, detail=False):
        if not overwrite:
            raise BasinAtlasError(f"--out {out!r} is not empty; choose a new or empty directory, or pass --overwrite "
                                  "to replace what it holds")


def _check_store(store: str | Path) -> StoreStatus:
    """The store's status, once it is known complete, finalized and verified: only such a store is published."""
    status = store_status(store)
    if status.missing or not status.finalized:
        raise BasinAtlasError(f"store {str(store)!r} is incomplete ({len(status.missing)} of {len(status.plan.tiles)} "
                              f"tiles missing{', not finalized' if not status.finalized else ''}); finish it with "
                              "basin-atlas build, then publish")
    report = verify_store(store)
    if not report.ok:
        raise BasinAtlasError(f"store {str(store)!r} does not verify ({len(report.missing)} missing, "
                              f"{len(report.altered)} altered tiles, problems: {list(report.problems)[:3]}); "
                              "run basin-atlas verify on it; only a store that verifies is published")
    return status


def _validation_checks(tiles: int, margins: int) -> list[str]:
    """The data card's "How it was validated": one sentence per check a publish makes before it writes the manifest."""
    return [
        f"`basin-atlas verify` of the build store: all {tiles} tiles present and equal to their recorded "
        "SHA-256 digests (label and steps), every margin slice equal to its recorded digest.",
        f"The read copy decodes to the same values: the digests of all {tiles} tiles and "
        f"{margins} margin slices, recomputed from the copy, equal those of the store "
        f"(`{ZARR_NAME}/{atlas_store.TILE_HASHES_NAME}`).",
        "No grid point holds a never-written fill value.",
        "Every chunk and every shard index carries a crc32c checksum; the metadata are consolidated.",
        f"`{DATACITE_NAME}` validates against the DataCite 4.5 JSON schema and `{STAC_NAME}` against the STAC 1.1 "
        "collection and datacube 2.2 schemas (offline).",
    ]


def _stage(store, staging: Path, status: StoreStatus, info: PublicationInfo, *, zip_copy: bool,
           figures: bool) -> float:
    """Write the whole publication into ``staging``; the manifest last. Returns the seconds spent on figures."""
    plan, spec = status.plan, status.spec
    zarr_root = staging / ZARR_NAME
    tiles, margins, counts = write_read_copy(store, zarr_root, plan, info.attrs)
    write_digests(zarr_root, spec.spec_hash, tiles, margins)
    consolidate_through_zarr(zarr_root)
    check_read_copy(zarr_root, plan, tiles, margins)
    figure_started = time.perf_counter()
    drawn = basin_figures(zarr_root, plan, staging / FIGURES_DIR) if figures else []
    figure_seconds = time.perf_counter() - figure_started
    if zip_copy:
        write_zip_copy(zarr_root, staging / ZIP_NAME)
    sizes = [f"{sum(p.stat().st_size for p in zarr_root.rglob('*') if p.is_file())} bytes ({ZARR_NAME})",
             f"{int(np.prod(plan.shape))} grid points"]
    record = datacite_record(info, sizes)
    validate_datacite(record)
    (staging / DATACITE_NAME).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    coords = spec.coordinates()
    collection = stac_collection(info, coords, has_zip=zip_copy, orbits=None if spec.excitation is None else plan.orbits)
    validate_stac(collection)
    (staging / STAC_NAME).parent.mkdir()
    (staging / STAC_NAME).write_text(json.dumps(collection, indent=2) + "\n", encoding="utf-8")
    card = data_card(info, spec, plan, coords=coords, counts=counts, figures=drawn,
                     checks=_validation_checks(len(plan.tiles), len(margins)), has_zip=zip_copy)
    (staging / CARD_NAME).write_text(card, encoding="utf-8")
    write_checksum_manifest(staging)
    return figure_seconds


def _install(staging: Path, filesystem, root: str, out: str, overwrite: bool) -> list[str]:
    """Move the staged publication into place; the manifest arrives last. Returns its files."""
    files = files_below(staging)
    if not is_url(out):
        target = Path(root)
        old = None
        if target.exists() and any(target.iterdir()):
            old = target.with_name(f".{target.name}.{uuid.uuid4().hex[:8]}.replaced")
            os.rename(target, old)
        elif target.exists():
            target.rmdir()
        os.rename(staging, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return files
    if overwrite and filesystem.exists(root):
        filesystem.rm(root, recursive=True)
    for name in files:
        if name != MANIFEST_NAME:
            filesystem.put_file(str(staging / name), f"{root}/{name}")
    filesystem.put_file(str(staging / MANIFEST_NAME), f"{root}/{MANIFEST_NAME}")
    return files
