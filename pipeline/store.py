"""The store of a build: where it is, the build-file names, the checks, key listings and digests.

The store is a local directory or an fsspec URL (object storage), always passed as an
:class:`atlas.stores.StoreLocation` (a resolved absolute path, or a URL with its storage options)
so that every worker opens the same store. The ledger, the lock and the tile-hash manifest live
inside the store next to the zarr metadata (zarr ignores them); see :mod:`pipeline.ledger` for
their object-store form.

The store's I/O lives in one module per job:
:mod:`pipeline.metadata` (the template, the margin array, root attributes, consolidation),
:mod:`pipeline.chunks` (tile, plane and region reads and writes) and :mod:`pipeline.objects`
(whole objects and build files).
"""

from __future__ import annotations

import hashlib
import logging
import os
import socket
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import zarr

from ..atlas.stores import StoreLocation, store_error
from ..kernels.errors import BasinAtlasError
from .chunks import TILE_VARIABLES
from .objects import read_store_file
from .plan import Tile

__all__ = [
    "DIGEST_ALGORITHM",
    "LEDGER_NAME",
    "LEDGER_PREFIX",
    "LOCK_NAME",
    "TILE_HASHES_NAME",
    "UNDECODABLE",
    "check_reachable",
    "check_store_exists",
    "check_worker_sees_store",
    "chunk_etags",
    "configure_process",
    "digest",
    "label_counts",
    "location",
    "missing_tiles",
    "remove_partial_files",
    "stored_chunk_keys",
    "tile_hashes_document",
]

logger = logging.getLogger(__name__)

LEDGER_NAME = "build-ledger.jsonl"
#: On object stores the ledger is a prefix of immutable segment objects (pipeline.ledger.SegmentLedger).
LEDGER_PREFIX = "build-ledger"
LOCK_NAME = "build.lock"
TILE_HASHES_NAME = "tile_hashes.json"
#: zarr's own I/O concurrency per process; dask already runs several tiles at once.
ZARR_ASYNC_CONCURRENCY = 4


def location(store) -> StoreLocation:
    """``store`` (path, URL or :class:`StoreLocation`) as a resolved :class:`StoreLocation`."""
    return StoreLocation.of(store)


def check_worker_sees_store(store) -> None:
    """Raise a one-line error naming the path and this host when a local store is not visible here.

    A worker of an external scheduler on another machine (or in another container) does not share
    the driver's disk; it must fail its task clearly instead of writing somewhere else.
    """
    where = location(store)
    if not where.remote and not os.path.isfile(os.path.join(where.url, "zarr.json")):
        raise BasinAtlasError(
            f"worker on host {socket.gethostname()!r} cannot see the store {where.url!r} (no zarr.json there); "
            "a local --store must be on a filesystem every worker mounts at the same path, or use an object "
            "store URL (s3://...)"
        )


def configure_process() -> None:
    """Settings every process that computes tiles needs (the driver and each dask worker).

    One numba thread (dask supplies the parallelism; MODEL/ARCHITECTURE "Numba and threads") and
    a cap on zarr's async concurrency.
    """
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    zarr.config.set({"async.concurrency": ZARR_ASYNC_CONCURRENCY})


def chunk_etags(store, name: str) -> dict[str, str | None]:
    """Chunk key ("c/0/.../1") -> its object's MD5 per the store's listing (an S3 ETag), for array ``name``.

    One listing (a page per 1000 keys) instead of one GET per chunk. The value is None where the
    listing gives no plain MD5 (a multipart or encrypted upload, a store without ETags), and the
    chunk must then be read to be checked. Object stores only.
    """
    where = location(store)
    objects = where.object_store()
    if objects is not None:
        import obstore

        etags = {}
        for batch in obstore.list(objects, prefix=f"{name}/c/"):
            for entry in batch:
                tag = str(entry.get("e_tag") or "").strip('"').lower()
                etags[entry["path"][len(name) + 1:]] = tag if _is_md5(tag) else None
        return etags
    filesystem, root = where.filesystem()
    prefix = f"{root}/{name}/"
    try:
        found = filesystem.find(f"{prefix}c", detail=True)
    except FileNotFoundError:
        return {}
    etags = {}
    for path, info in found.items():
        key = path[len(prefix):] if path.startswith(prefix) else path.split(f"/{name}/", 1)[-1]
        tag = str(info.get("ETag") or info.get("etag") or "").strip('"').lower()
        etags[key] = tag if _is_md5(tag) else None
    return etags


def _is_md5(tag: str) -> bool:
    return len(tag) == 32 and all(c in "0123456789abcdef" for c in tag)


def digest(*blocks: np.ndarray) -> str:
    """SHA-256 (hex) of decoded blocks: each one's dtype, shape and little-endian bytes, in order.

    A tile's digest is ``digest(label, steps)``; it is what the ledger and the manifest record.
    """
    hasher = hashlib.sha256()
    for block in blocks:
        little = np.ascontiguousarray(block, dtype=block.dtype.newbyteorder("<"))
        hasher.update(f"{little.dtype.str}{little.shape}".encode())
        hasher.update(little.reshape(-1).view(np.uint8).data)  # the bytes themselves, not a copy
    return hasher.hexdigest()


#: The digest recorded for a block that cannot be decoded (a damaged chunk or shard), alone or as
#: the prefix of ``"undecodable: <why>"``; it never equals a :func:`digest`.
UNDECODABLE = "undecodable"

#: How the tile-hash manifest's digests are computed (recorded in it beside them).
DIGEST_ALGORITHM = "pipeline.store.digest: sha256 over dtype, shape and little-endian bytes of label then steps"


def tile_hashes_document(spec_hash: str, tiles: dict[str, str], margin: dict[str, str] | None) -> dict:
    """The tile-hash manifest (:data:`TILE_HASHES_NAME`) of a build store or a read copy.

    Args:
        spec_hash: the atlas's spec hash.
        tiles: tile id -> :func:`digest` of its label and steps.
        margin: margin id (``atlas.schema.margin_id``) -> digest of that margin block, or None.
    """
    return {"spec_hash": spec_hash, "algorithm": DIGEST_ALGORITHM, "tiles": tiles, "margin": margin}


def label_counts(label: np.ndarray) -> list[int]:
    """How many points carry each label code -1..10 (12 counts, code order), or -1..c for the
    highest code c > 10 present (an [excitation] atlas's own orbit codes 11..127, MODEL.md 10)."""
    # Codes viewed as uint8 (-1 is 255): no int64 copy of the tile.
    counts = np.bincount(np.ascontiguousarray(label, dtype=np.int8).reshape(-1).view(np.uint8), minlength=256)
    if counts[128:255].any():
        raise BasinAtlasError(f"labels outside the codes -1..127: {sorted(set(np.unique(label).tolist()) - set(range(-1, 128)))}")
    highest = max(10, int(np.flatnonzero(counts[:128]).max(initial=0)))
    return [int(counts[255]), *map(int, counts[:highest + 1])]


def stored_chunk_keys(store: str | Path, name: str) -> set[str]:
    """The chunk keys (``"c/0/.../1"``) of array ``name`` that exist in the store, by listing it.

    zarr 3.1 reads a missing chunk as the fill value without complaint (``read_missing_chunks`` is
    accepted and ignored), so completeness is decided by listing keys, never by reading.
    """
    where = location(store)
    if not where.remote:
        # A directory walk, skipping the leftovers of a killed writer.
        base = os.path.join(where.url, name)
        keys = set()
        for directory, _, files in os.walk(os.path.join(base, "c")):
            prefix = os.path.relpath(directory, base).replace(os.sep, "/")
            keys.update(f"{prefix}/{file}" for file in files if not file.endswith(".partial"))
        return keys
    # An object store: the listing of chunk_etags (obstore's or the filesystem's); nothing is partial there.
    return set(chunk_etags(where, name))


def check_store_exists(store) -> None:
    """Raise a one-line error naming ``store`` when it is not an atlas there (no ``zarr.json``)."""
    if read_store_file(store, "zarr.json") is None:
        where = location(store)
        what = "does not exist" if not where.remote and not Path(where.url).exists() else "holds no zarr group (no zarr.json)"
        raise BasinAtlasError(f"store {str(store)!r} {what}; give the path or URL of an atlas built by basin-atlas")


def remove_partial_files(store: str | Path) -> list[Path]:
    """Delete the ``*.partial`` files a killed writer left (zarr writes ``<key>.<uuid>.partial`` then renames)."""
    where = location(store)
    if where.remote:
        return []  # an object PUT is atomic: nothing partial is ever visible
    removed = sorted(Path(where.url).rglob("*.partial"))
    for path in removed:
        path.unlink(missing_ok=True)
    if removed:
        logger.warning("removed %d partial chunk file(s) left by an interrupted writer", len(removed))
    return removed


def missing_tiles(store: str | Path, tiles: Iterable[Tile]) -> list[Tile]:
    """The tiles whose chunk is absent from the store in any of :data:`TILE_VARIABLES`."""
    present = [stored_chunk_keys(store, name) for name in TILE_VARIABLES]
    return [tile for tile in tiles if any(tile.chunk_key not in keys for keys in present)]


def check_reachable(store) -> None:
    """Fail fast, in one line, when an object store cannot be used: missing bucket, refused credentials, no endpoint.

    One request (``HeadBucket`` on S3, a listing elsewhere), under the bounded timeouts and retries
    of :meth:`StoreLocation.fsspec_options`. A local store needs no check.
    """
    where = location(store)
    if not where.remote:
        return
    filesystem, root = where.filesystem()
    bucket = root.split("/", 1)[0]
    endpoint = (where.storage_options.get("endpoint_url")
                or (where.storage_options.get("client_kwargs") or {}).get("endpoint_url")
                or os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL") or "the default endpoint")
    try:
        if where.protocol in ("s3", "s3a"):
            filesystem.call_s3("head_bucket", Bucket=bucket)
        else:
            filesystem.ls(bucket, detail=False)
    except FileNotFoundError:
        raise BasinAtlasError(f"store={where.url!r}: the bucket {bucket!r} does not exist at {endpoint}; create it "
                              "first (basin-atlas never creates buckets)") from None
    except PermissionError as error:
        raise BasinAtlasError(f"store={where.url!r}: {endpoint} refused the credentials for bucket {bucket!r} "
                              f"({error}); check AWS_ACCESS_KEY_ID/AWS_SECRET_ACCESS_KEY or --storage-option "
                              "key=... secret=...") from None
    except Exception as error:  # noqa: BLE001 - botocore's connection and credential errors share no base we can import lazily
        name = type(error).__name__
        if "Credential" in name:
            what = ("found no credentials; set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY (or AWS_PROFILE), "
                    "or pass --storage-option key=... secret=..., or anon=true for a public bucket")
        elif "Connect" in name or "Timeout" in name or isinstance(error, OSError):
            what = f"cannot reach the endpoint {endpoint} ({name}: {error}); check AWS_ENDPOINT_URL or --storage-option endpoint_url=..."
        else:
            translated = store_error(where.url, error)
            if translated is not None:
                raise translated from None
            what = f"{name}: {error}"
        raise BasinAtlasError(f"store={where.url!r}: {what}") from None
