"""Store I/O of a build: the template, tile region writes and reads, key listing, digests.

Only plain zarr (v3) is used for tiles, from inside the task that owns them; xarray writes the
template once. The store is a local directory: the ledger, the lock and the tile-hash manifest
are plain files next to the zarr metadata inside it (zarr ignores them).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.core.sync import sync as _zarr_sync

from ..atlas.schema import catalogue_variables, global_attributes, margin_array, template_arrays
from ..atlas.stores import ignoring_build_files, is_url, store_error
from ..kernels.errors import BasinAtlasError
from .plan import Tile, TilePlan
from .spec import AtlasSpec

__all__ = [
    "LEDGER_NAME",
    "add_margin_array",
    "label_counts",
    "missing_tiles",
    "read_slice",
    "write_slice",
    "LOCK_NAME",
    "TILE_HASHES_NAME",
    "TILE_VARIABLES",
    "check_store_exists",
    "configure_process",
    "is_url",
    "read_store_file",
    "consolidate",
    "initialize_store",
    "read_root_attrs",
    "read_tile",
    "remove_partial_files",
    "stored_chunk_keys",
    "digest",
    "write_json_atomically",
    "write_tile",
]

logger = logging.getLogger(__name__)

#: The variables a tile task writes, one chunk each per tile.
TILE_VARIABLES = ("label", "steps")
LEDGER_NAME = "build-ledger.jsonl"
LOCK_NAME = "build.lock"
TILE_HASHES_NAME = "tile_hashes.json"
#: zarr's own I/O concurrency per process; dask already runs several tiles at once.
ZARR_ASYNC_CONCURRENCY = 4


def configure_process() -> None:
    """Settings every process that computes tiles needs (the driver and each dask worker).

    One numba thread (dask supplies the parallelism; MODEL/ARCHITECTURE "Numba and threads") and
    a cap on zarr's async concurrency.
    """
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    zarr.config.set({"async.concurrency": ZARR_ASYNC_CONCURRENCY})


def initialize_store(store: str | Path, spec: AtlasSpec, plan: TilePlan, catalogues: dict,
                     certificates: dict | None = None, *, margin: bool = True) -> None:
    """Write the atlas template once (``mode="w-"``): coordinates, catalogue, attributes, encodings.

    ``certificates``: parameter index -> ``kernels.orbit_certificates(...)`` (classification
    "certified"), stored in the ``orbit_certificate_*`` variables; None stores "not certified".

    zarr encodes every array's metadata and the coordinate and catalogue chunks into memory in
    one pass over its I/O loop; the files are then written with plain file writes (about 50
    small files). One synchronous zarr call per array, each hopping to zarr's loop and its file
    threads, cost several times as much. With ``margin`` the (empty) derived ``margin`` array is
    created too, so finalize need not add it.

    Raises:
        zarr.errors.ContainsGroupError: if an atlas already exists there; it is never overwritten.
    """
    store = Path(store)
    if (store / "zarr.json").exists():
        raise zarr.errors.ContainsGroupError(f"a zarr group already exists at {str(store)!r}; it is never overwritten")
    coords = {**spec.parameter_axes(), "phase": spec.phases, "x": spec.x(), "v": spec.v()}
    attrs = global_attributes(title=spec.title, spec_toml=spec.to_toml(), spec_hash=spec.spec_hash,
                              classification=spec.settings.classification)
    catalogue = catalogue_variables(catalogues, plan.shape[:5], certificates)
    template = template_arrays(coords, plan.chunks, catalogue)
    arrays = [array.create_arguments() for array in template]
    data = {array.name: array.data for array in template if array.data is not None}
    if margin:
        arrays.append(margin_array(plan.shape, plan.chunks))
    encoded: dict = {}
    _zarr_sync(_encode_template(encoded, attrs, arrays, data))
    directories = set()
    for key, buffer in encoded.items():
        path = store / key
        if path.parent not in directories:
            path.parent.mkdir(parents=True, exist_ok=True)
            directories.add(path.parent)
        path.write_bytes(buffer.to_bytes())
    logger.info("initialized atlas template %s (spec hash %s)", store, spec.spec_hash[:12])


async def _encode_template(encoded: dict, attrs: dict, arrays: list[dict], data: dict[str, np.ndarray]) -> None:
    """Create the template's group and arrays in a ``MemoryStore`` over ``encoded`` (key -> zarr buffer)."""
    import asyncio

    from zarr.api.asynchronous import create_group
    from zarr.storage import MemoryStore

    group = await create_group(store=MemoryStore(encoded), overwrite=False, attributes=attrs, zarr_format=3)
    with warnings.catch_warnings():
        # The orbit names: zarr's variable-length strings, as xarray stores them (no v3 spec yet).
        warnings.filterwarnings("ignore", "The data type .* does not have a Zarr V3 specification")
        # Every chunk lands, even one equal to the fill value (an all-NaN certificate), as xarray wrote them.
        created = await asyncio.gather(*(group.create_array(**arguments, config={"write_empty_chunks": True})
                                         for arguments in arrays))
    await asyncio.gather(*(array.setitem(Ellipsis, data[array.basename]) for array in created if array.basename in data))


def add_margin_array(store: str | Path, plan: TilePlan) -> None:
    """Add the (empty) derived ``margin`` array to an initialized store, unless it is there already."""
    group = zarr.open_group(str(store), mode="r+", use_consolidated=False)
    if "margin" not in group:
        group.create_array(**margin_array(plan.shape, plan.chunks))


def _array(store: str | Path, name: str, mode: str = "r") -> zarr.Array:
    array = zarr.open_array(str(store), path=name, mode=mode, zarr_format=3)
    # write_empty_chunks is a runtime setting, not stored metadata; every chunk must land, so a
    # tile whose values equal the fill value is still a key that finalize can list.
    return array.with_config({"write_empty_chunks": True})


def write_tile(store: str | Path, tile: Tile, label: np.ndarray, steps: np.ndarray) -> None:
    """Write one tile's 2-D ``label`` (int8) and ``steps`` (int16) blocks into its region."""
    for name, block in zip(TILE_VARIABLES, (label, steps)):
        array = _array(store, name, mode="r+")
        array[tile.region] = block.reshape((1,) * 6 + block.shape)


def read_tile(store: str | Path, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
    """The decoded 2-D ``label`` and ``steps`` blocks of one tile."""
    label, steps = (_array(store, name)[tile.region].reshape(tile.x_stop - tile.x_start, tile.v_stop - tile.v_start)
                    for name in TILE_VARIABLES)
    return label, steps


def write_slice(store: str | Path, name: str, region: tuple[slice, ...], block: np.ndarray) -> None:
    """Write ``block`` into ``region`` of array ``name`` (e.g. one (parameters, phase) margin slice)."""
    _array(store, name, mode="r+")[region] = block


def read_slice(store: str | Path, name: str, region: tuple[slice, ...]) -> np.ndarray:
    """Read ``region`` of array ``name``."""
    return _array(store, name)[region]


def digest(*blocks: np.ndarray) -> str:
    """SHA-256 (hex) of decoded blocks: each one's dtype, shape and little-endian bytes, in order.

    A tile's digest is ``digest(label, steps)``; it is what the ledger and the manifest record.
    """
    hasher = hashlib.sha256()
    for block in blocks:
        little = np.ascontiguousarray(block, dtype=block.dtype.newbyteorder("<"))
        hasher.update(f"{little.dtype.str}{little.shape}".encode())
        hasher.update(little.tobytes())
    return hasher.hexdigest()


def label_counts(label: np.ndarray) -> list[int]:
    """How many points carry each label code -1..10 (12 counts, code order)."""
    return np.bincount(label.ravel().astype(np.int64) + 1, minlength=12).tolist()


def stored_chunk_keys(store: str | Path, name: str) -> set[str]:
    """The chunk keys (``"c/0/.../1"``) of array ``name`` that exist in the store, by listing it.

    zarr 3.1 reads a missing chunk as the fill value without complaint (``read_missing_chunks`` is
    accepted and ignored), so completeness is decided by listing keys, never by reading.
    """
    group = zarr.open_group(str(store), mode="r")

    async def listing() -> set[str]:
        prefix = f"{name}/c/"
        return {key[len(name) + 1:] async for key in group.store.list_prefix(prefix) if not key.endswith(".partial")}

    # zarr's own sync bridge runs the coroutine on zarr's I/O loop thread, so this also works
    # where the caller's thread already runs an event loop (Jupyter); asyncio.run would raise there.
    return _zarr_sync(listing())


def read_store_file(store: str | Path, name: str) -> str | None:
    """The text of the build file ``name`` (manifest, ledger) inside a local or fsspec store; None if absent."""
    if is_url(store):
        import fsspec

        try:
            filesystem, root = fsspec.core.url_to_fs(str(store))
        except (ImportError, ValueError) as error:
            raise store_error(str(store), error) from None
        path = f"{root.rstrip('/')}/{name}"
        return filesystem.cat_file(path).decode("utf-8") if filesystem.exists(path) else None
    path = Path(store) / name
    return path.read_text(encoding="utf-8") if path.is_file() else None


def check_store_exists(store: str | Path) -> None:
    """Raise a one-line error naming ``store`` when it is not an atlas there (no ``zarr.json``)."""
    if read_store_file(store, "zarr.json") is None:
        what = "does not exist" if not is_url(store) and not Path(store).exists() else "holds no zarr group (no zarr.json)"
        raise BasinAtlasError(f"store {str(store)!r} {what}; give the path or URL of an atlas built by basin-atlas")


def remove_partial_files(store: str | Path) -> list[Path]:
    """Delete the ``*.partial`` files a killed writer left (zarr writes ``<key>.<uuid>.partial`` then renames)."""
    removed = sorted(Path(store).rglob("*.partial"))
    for path in removed:
        path.unlink(missing_ok=True)
    if removed:
        logger.warning("removed %d partial chunk file(s) left by an interrupted writer", len(removed))
    return removed


def read_root_attrs(store: str | Path) -> dict[str, Any]:
    """The store's global attributes, read from the root group's own metadata (not the consolidated copy)."""
    return dict(zarr.open_group(str(store), mode="r", use_consolidated=False).attrs)


def consolidate(store: str | Path) -> None:
    """Consolidate the metadata; the last write of a build."""
    with ignoring_build_files(), warnings.catch_warnings():
        # Deliberate: consolidated v3 metadata is a zarr-python extension that xarray reads.
        warnings.filterwarnings("ignore", "Consolidated metadata is currently not part", UserWarning)
        zarr.consolidate_metadata(str(store), zarr_format=3)


def write_json_atomically(path: Path, payload: Any) -> None:
    """Write JSON to ``path`` through a fsynced temporary file and a rename, so readers never see half of it."""
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "w", encoding="utf-8") as handle:
        json.dump(payload, handle, indent=1, sort_keys=True)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)


def missing_tiles(store: str | Path, tiles: Iterable[Tile]) -> list[Tile]:
    """The tiles whose chunk is absent from the store in any of :data:`TILE_VARIABLES`."""
    present = [stored_chunk_keys(store, name) for name in TILE_VARIABLES]
    return [tile for tile in tiles if any(tile.chunk_key not in keys for keys in present)]
