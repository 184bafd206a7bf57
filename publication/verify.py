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
from pathlib import Path

from ..atlas.stores import is_url
from ..pipeline import store as atlas_store
from ..pipeline.plan import TilePlan
from ..pipeline.spec import parse_spec
from ..pipeline.verify import IntegrityReport
from .layout import MANIFEST_NAME, ZARR_NAME, publication_filesystem
from .manifest import parse_checksum_manifest, sha256_of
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


def verify_publication(location: str | Path, storage_options: dict | None = None) -> PublicationVerifyReport:
    """Check a publication (directory or URL): every manifest line, files missing from or extra to it, every tile.

    Args:
        location: the publication directory, or its ``s3://`` / ``https://`` URL.
        storage_options: fsspec options for a URL (endpoint, credentials; or the environment).
    """
    filesystem, root = publication_filesystem(location, storage_options)
    missing, extra, problems, altered = [], [], [], {}
    manifest_path = f"{root}/{MANIFEST_NAME}"
    listed: dict[str, str] = {}
    if not filesystem.exists(manifest_path):
        problems.append(f"{MANIFEST_NAME} is missing: this is no complete publication (an interrupted publish "
                        "writes it last)")
    else:
        listed, malformed = parse_checksum_manifest(filesystem.cat_file(manifest_path).decode("utf-8"))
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
    else:
        problems.append(f"{ZARR_NAME}/zarr.json is missing: no read copy")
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
