"""Verify a publication: every file against ``MANIFEST.sha256``, files the manifest lacks, and every tile's digest.

The manifest alone does not prove the values: a consistently rewritten manifest would hide an
edited shard. So every tile and margin slice of the read copy is decoded too and compared with
the copy's ``tile_hashes.json``, the build's digests. Over HTTP, which has no listing, only the
manifest's files and the tiles are checked.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np
import zarr

from ..atlas.stores import StoreLocation, ignoring_build_files, is_url
from ..pipeline import store as atlas_store
from ..pipeline.objects import read_store_file
from ..pipeline.plan import TilePlan
from ..pipeline.spec import parse_spec
from ..pipeline.verify import IntegrityReport, check_contents, meaning_problems
from .layout import MANIFEST_NAME, ZARR_NAME, ZIP_NAME, publication_filesystem
from .manifest import confined, parse_checksum_manifest, sha256_of
from .read_copy import shard_file, stored_digests

__all__ = ["PublicationVerifyReport", "verify_publication"]


@dataclasses.dataclass(frozen=True)
class PublicationVerifyReport(IntegrityReport):
    """Result of :func:`verify_publication`: the fields of ``pipeline.verify.VerifyReport``, plus files.

    ``missing``, ``altered`` and ``problems`` name files (``"file README.md"``), tiles
    (``"tile 0.0.0.0.0.0.1.0"``) and margin slices (``"margin P11/0.0.0.0.0.0"``) themselves;
    ``extra`` lists the files that the manifest does not; ``files_total`` counts the manifest's lines.
    """

    store: str
    tiles_total: int
    reference: str
    files_total: int = 0
    missing: tuple[str, ...] = ()
    altered: dict[str, str] = dataclasses.field(default_factory=dict)
    extra: tuple[str, ...] = ()
    problems: tuple[str, ...] = ()
    item_prefix = ""


def verify_publication(location: str | Path, storage_options: dict | None = None, *,
                       source: str | Path | None = None) -> PublicationVerifyReport:
    """Check a publication (directory or URL): every manifest line, files missing from or extra to it, every tile.

    Besides the manifest: every tile and margin slice of the read copy against its digests; every
    other array of the read copy (coordinates against the stored spec, the orbit catalogue and
    certificates against what the kernels compute from it, every chunk present) and the attributes
    that give the labels their meaning (``pipeline.verify.check_contents``); every member of
    ``atlas.zarr.zip`` against the file of the read copy it copies; manifest paths confined to the
    publication; and with ``source``, the read copy's digests against the build store's own.

    Args:
        location: the publication directory, or its ``s3://`` / ``https://`` URL.
        storage_options: fsspec options for a URL (endpoint, credentials; or the environment).
        source: the build store the publication was made from (optional).
    """
    filesystem, root = publication_filesystem(location, storage_options)
    missing, extra, problems, altered = [], [], [], {}
    manifest_path = f"{root}/{MANIFEST_NAME}"
    listed: dict[str, str] = {}
    if not filesystem.exists(manifest_path):
        problems.append(f"{MANIFEST_NAME} is missing: this is no complete publication (an interrupted publish "
                        "writes it last)")
    else:
        raw = filesystem.cat_file(manifest_path)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            problems.append(f"{MANIFEST_NAME} is not UTF-8 text (byte {error.start}): the manifest was edited")
            text = raw.decode("utf-8", errors="replace")
        listed, malformed = parse_checksum_manifest(text)
        problems += malformed
    try:
        present = sorted(path[len(root) + 1:] for path in filesystem.find(root) if path != manifest_path)
    except Exception:  # noqa: BLE001 - HTTP has no listing (403, 404): only the manifest's files are checked
        present = None

    def check(name: str) -> tuple[str, str | None]:
        path = f"{root}/{name}"
        if not filesystem.exists(path):
            return name, "missing"
        with filesystem.open(path, "rb") as handle:
            found = sha256_of(handle)
        return name, None if found == listed[name] else f"sha256 differs from {MANIFEST_NAME}"

    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        for name, why in pool.map(check, sorted(listed)):
            if why == "missing":
                missing.append(f"file {name}")
            elif why:
                altered[f"file {name}"] = why
    if present is not None:
        extra = [f"file {name}" for name in present if name not in listed and not name.endswith("/")]
    tiles_total = 0
    zarr_root = f"{root}/{ZARR_NAME}"
    if filesystem.exists(f"{zarr_root}/zarr.json"):
        tiles_total = _verify_tiles(location, zarr_root, filesystem, storage_options, altered, problems)
        problems += _verify_contents(location, zarr_root, storage_options)
    else:
        problems.append(f"{ZARR_NAME}/zarr.json is missing: no read copy")
    if filesystem.exists(f"{root}/{ZIP_NAME}"):
        _verify_zip(filesystem, root, altered, problems)
    if source is not None:
        problems += _against_source(filesystem, zarr_root, source, storage_options)
    return PublicationVerifyReport(
        str(location), tiles_total, f"{MANIFEST_NAME} and {ZARR_NAME}/{atlas_store.TILE_HASHES_NAME}",
        files_total=len(listed), missing=tuple(missing), altered=altered, extra=tuple(extra), problems=tuple(problems))


def _verify_tiles(location, zarr_root: str, filesystem, storage_options, altered: dict[str, str],
                  problems: list[str]) -> int:
    """Compare every tile and margin slice of the read copy with its recorded digest; return the tile count.

    Findings go into ``altered`` and ``problems``.
    """
    try:
        attrs = json.loads(filesystem.cat_file(f"{zarr_root}/zarr.json"))["attributes"]
        spec = parse_spec(attrs["spec_toml"], source=f"{location} spec_toml attribute")
        hashes = json.loads(filesystem.cat_file(f"{zarr_root}/{atlas_store.TILE_HASHES_NAME}"))
    except Exception as error:  # noqa: BLE001 - an edited or missing metadata file is a finding, not a crash
        problems.append(f"the read copy's metadata cannot be read ({type(error).__name__}: {error})")
        return 0
    if attrs.get("spec_hash") != spec.spec_hash or hashes.get("spec_hash") != spec.spec_hash:
        problems.append("the read copy's spec_hash, spec_toml and tile hashes disagree: the attributes were edited")
    plan = TilePlan.from_spec(spec)
    if is_url(location):
        found_tiles, found_margins = stored_digests(f"{str(location).rstrip('/')}/{ZARR_NAME}", plan, storage_options)
    else:
        found_tiles, found_margins = stored_digests(zarr_root, plan)
    for tile_id, found in sorted(found_tiles.items()):
        if found != hashes["tiles"].get(tile_id):
            why = found if found.startswith(atlas_store.UNDECODABLE) else "hash differs"
            altered[f"tile {tile_id}"] = f"{why} (in {shard_file('label', tile_id)} or {shard_file('steps', tile_id)})"
    for margin_id, found in sorted(found_margins.items()):
        if found != (hashes.get("margin") or {}).get(margin_id):
            altered[f"margin {margin_id}"] = "hash differs"
    return len(plan.tiles)


def _verify_contents(location, zarr_root: str, storage_options) -> list[str]:
    """The read copy's coordinates, catalogue, chunks and meaning attributes (what no tile digest covers)."""
    try:
        where = StoreLocation.of(f"{str(location).rstrip('/')}/{ZARR_NAME}" if is_url(location) else zarr_root,
                                 storage_options)
        filesystem, root = where.filesystem()
        attrs = json.loads(filesystem.cat_file(f"{root}/zarr.json"))["attributes"]
        spec = parse_spec(attrs["spec_toml"], source=f"{location} spec_toml attribute")
    except Exception:  # noqa: BLE001 - reported by _verify_tiles already
        return []
    target = where.zarr_store(read_only=True) if where.remote else where.url
    problems = []
    try:
        with ignoring_build_files():
            # Through the consolidated metadata: HTTP has no listing to find the arrays with.
            group = zarr.open_group(target, mode="r")
            expected = spec.coordinates()
            for dim, values in expected.items():
                try:
                    found = np.asarray(group[dim][...], dtype=np.float64)
                except Exception as error:  # noqa: BLE001 - missing or undecodable: a finding
                    problems.append(f"the {dim!r} coordinate of the read copy cannot be read ({type(error).__name__})")
                    continue
                if found.shape != np.shape(values) or not np.array_equal(found, np.asarray(values)):
                    problems.append(f"the {dim!r} coordinate of the read copy does not hold the stored spec's values "
                                    f"({ZARR_NAME}/{dim} is altered)")
            # The read copy leaves all-fill chunks unwritten (the manifest lists every file it has), so
            # chunks are not listed here: their values are compared instead.
            problems += [f"read copy: {problem}" for problem in
                         check_contents(where, group, spec, attrs, list_chunks=False)]
    except Exception as error:  # noqa: BLE001 - an unreadable read copy is a finding, not a crash
        problems.append(f"the read copy cannot be opened ({type(error).__name__}: {error})")
    return problems


def _verify_zip(filesystem, root: str, altered: dict[str, str], problems: list[str]) -> None:
    """Every member of atlas.zarr.zip against the read-copy file it copies; members and files must match one to one."""
    try:
        with filesystem.open(f"{root}/{ZIP_NAME}", "rb") as handle, zipfile.ZipFile(handle) as archive:
            members = {info.filename: info for info in archive.infolist() if not info.is_dir()}
            for name, info in sorted(members.items()):
                if not confined(name):
                    problems.append(f"{ZIP_NAME} has a member {name[:80]!r} outside the archive's root")
                    continue
                path = f"{root}/{ZARR_NAME}/{name}"
                if not filesystem.exists(path):
                    altered[f"file {ZIP_NAME}"] = f"member {name!r} is not a file of {ZARR_NAME}/"
                    continue
                with archive.open(info) as member:
                    inside = sha256_of(member)
                with filesystem.open(path, "rb") as copy:
                    if inside != sha256_of(copy):
                        altered[f"file {ZIP_NAME}"] = f"member {name!r} differs from {ZARR_NAME}/{name}"
            try:
                files = {path[len(root) + len(ZARR_NAME) + 2:] for path in filesystem.find(f"{root}/{ZARR_NAME}")}
            except Exception:  # noqa: BLE001 - no listing (HTTP): members are checked one way only
                files = set(members)
            lacking = sorted(files - set(members))
            if lacking:
                altered[f"file {ZIP_NAME}"] = f"lacks {len(lacking)} file(s) of {ZARR_NAME}/, e.g. {lacking[0]!r}"
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as error:
        altered[f"file {ZIP_NAME}"] = f"not a readable zip ({type(error).__name__}: {error})"


def _against_source(filesystem, zarr_root: str, source, storage_options) -> list[str]:
    """The read copy's tile and margin digests against those the build store recorded."""
    try:
        copy = json.loads(filesystem.cat_file(f"{zarr_root}/{atlas_store.TILE_HASHES_NAME}"))
        text = read_store_file(StoreLocation.of(source, storage_options), atlas_store.TILE_HASHES_NAME)
        if text is None:
            return [f"the source store {str(source)!r} has no {atlas_store.TILE_HASHES_NAME} (not finalized)"]
        original = json.loads(text)
    except Exception as error:  # noqa: BLE001 - a finding
        return [f"the digests of the source store {str(source)!r} cannot be compared ({type(error).__name__}: {error})"]
    problems = []
    for part in ("spec_hash", "tiles", "margin"):
        if copy.get(part) != original.get(part):
            problems.append(f"the read copy's {part} differ from those of the source store {str(source)!r}: the "
                            "publication is not a copy of it")
    try:  # the attributes that give the labels their meaning, against those the source's finalize recorded
        attrs = json.loads(filesystem.cat_file(f"{zarr_root}/zarr.json")).get("attributes") or {}
    except Exception as error:  # noqa: BLE001 - a finding
        return [*problems, f"the read copy's root metadata ({ZARR_NAME}/zarr.json) cannot be read "
                           f"({type(error).__name__}: {error})"]
    return problems + meaning_problems(attrs, original, f"the read copy's ({ZARR_NAME}/zarr.json) root attribute")
