"""Store I/O of a build: the template, tile region writes and reads, key listing, digests.

Only plain zarr (v3) is used for tiles, from inside the task that owns them; xarray writes the
template once. The store is a local directory or an fsspec URL (object storage), always passed as
an :class:`atlas.stores.StoreLocation` (a resolved absolute path, or a URL with its storage
options) so that every worker opens the same store. The ledger, the lock and the tile-hash
manifest live inside the store next to the zarr metadata (zarr ignores them); see
:mod:`pipeline.ledger` for their object-store form.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import hashlib
import json
import logging
import os
import threading
import uuid
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.core.sync import sync as _zarr_sync

from ..atlas.schema import catalogue_variables, global_attributes, margin_array, template_arrays
from ..atlas.stores import StoreLocation, ignoring_build_files, is_url, store_error
from ..kernels.errors import BasinAtlasError
from .plan import Tile, TilePlan
from .spec import AtlasSpec

__all__ = [
    "LEDGER_NAME",
    "LEDGER_PREFIX",
    "StoreLocation",
    "check_worker_sees_store",
    "location",
    "write_store_file",
    "add_margin_array",
    "append_history",
    "label_counts",
    "missing_tiles",
    "read_slice",
    "write_slice",
    "ChunkCodec",
    "chunk_codec",
    "read_plane",
    "write_plane",
    "chunk_etags",
    "LOCK_NAME",
    "TILE_HASHES_NAME",
    "TILE_VARIABLES",
    "check_reachable",
    "check_store_exists",
    "configure_process",
    "is_url",
    "read_store_file",
    "consolidate",
    "initialize_store",
    "read_root_attrs",
    "open_group",
    "read_tile",
    "remove_partial_files",
    "stored_chunk_keys",
    "digest",
    "write_json_atomically",
    "write_manifest",
    "write_text_atomically",
    "write_tile",
]

logger = logging.getLogger(__name__)

#: The variables a tile task writes, one chunk each per tile.
TILE_VARIABLES = ("label", "steps")
LEDGER_NAME = "build-ledger.jsonl"
#: On object stores the ledger is a prefix of immutable segment objects (pipeline.ledger.SegmentLedger).
LEDGER_PREFIX = "build-ledger"
LOCK_NAME = "build.lock"
TILE_HASHES_NAME = "tile_hashes.json"
#: zarr's own I/O concurrency per process; dask already runs several tiles at once.
ZARR_ASYNC_CONCURRENCY = 4
#: Concurrent whole-object PUTs and GETs of one batch (a template, a margin slice, a row re-read) through obstore.
REMOTE_PUT_THREADS = 8
#: The driver's concurrency for its own metadata passes over an object store (latency-bound, not CPU-bound).
REMOTE_ASYNC_CONCURRENCY = 32


def location(store) -> StoreLocation:
    """``store`` (path, URL or :class:`StoreLocation`) as a resolved :class:`StoreLocation`."""
    return StoreLocation.of(store)


def _zarr(store):
    """The zarr store object of ``store``."""
    return location(store).zarr_store()


def check_worker_sees_store(store) -> None:
    """Raise a one-line error naming the path and this host when a local store is not visible here.

    A worker of an external scheduler on another machine (or in another container) does not share
    the driver's disk; it must fail its task clearly instead of writing somewhere else.
    """
    where = location(store)
    if not where.remote and not os.path.isfile(os.path.join(where.url, "zarr.json")):
        import socket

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


def initialize_store(store, spec: AtlasSpec, plan: TilePlan, catalogues: dict, certificates: dict | None = None, *,
                     beside_build_files: bool = False, margin: bool = True) -> dict[str, dict]:
    """Write the atlas template once (``mode="w-"``): coordinates, catalogue, attributes, encodings.

    ``certificates``: parameter index -> ``kernels.orbit_certificates(...)`` (classification
    "certified"), stored in the ``orbit_certificate_*`` variables; None stores "not certified".
    ``beside_build_files``: an object store that already holds this build's lock and ledger
    marker, and nothing else (checked by the driver under the lock).

    zarr encodes every array's metadata and the coordinate and catalogue chunks into memory in
    one pass over its I/O loop; the files are then written with plain file writes (about 50
    small files). One synchronous zarr call per array, each hopping to zarr's loop and its file
    threads, cost several times as much. With ``margin`` the (empty) derived ``margin`` array is
    created too, so finalize need not add it.

    Returns:
        array name -> its metadata (the parsed ``zarr.json``), for :func:`consolidate`.

    Raises:
        zarr.errors.ContainsGroupError: if an atlas already exists there; it is never overwritten.
    """
    where = location(store)
    if read_store_file(where, "zarr.json") is not None:
        raise zarr.errors.ContainsGroupError(f"a zarr group already exists at {where.url!r}; it is never overwritten")
    coords = {**spec.parameter_axes(), "phase": spec.phases, "x": spec.x(), "v": spec.v()}
    attrs = global_attributes(title=spec.title, spec_toml=spec.to_toml(), spec_hash=spec.spec_hash,
                              classification=spec.settings.classification)
    catalogue = catalogue_variables(catalogues, plan.shape[:5], certificates)
    template = template_arrays(coords, plan.chunks, catalogue)
    arrays = [array.create_arguments() for array in template]
    data = {array.name: array.data for array in template if array.data is not None}
    if margin:
        arrays.append(margin_array(plan.shape, plan.chunks))
    encoded = _encode_template_directly(attrs, arrays, data)
    if encoded is None:
        encoded = {}
        _zarr_sync(_encode_template(encoded, attrs, arrays, data))
    if where.remote:
        # One concurrent batch of small objects; the driver's template ledger record, written after
        # this returns, is what says the template is complete.
        _put_chunks(where, {key: _as_bytes(buffer) for key, buffer in encoded.items()})
    else:
        directories = set()
        for key, buffer in encoded.items():
            path = Path(where.url) / key
            if path.parent not in directories:
                path.parent.mkdir(parents=True, exist_ok=True)
                directories.add(path.parent)
            path.write_bytes(_as_bytes(buffer))
    logger.info("initialized atlas template %s (spec hash %s)", where.url, spec.spec_hash[:12])
    return {key[:-len("/zarr.json")]: json.loads(_as_bytes(buffer)) for key, buffer in encoded.items()
            if key.endswith("/zarr.json") and key.count("/") == 1}


def _as_bytes(buffer) -> bytes:
    return buffer if isinstance(buffer, bytes) else buffer.to_bytes()


def _encode_template_directly(attrs: dict, arrays: list[dict], data: dict[str, np.ndarray]) -> dict[str, bytes] | None:
    """The template's files (key -> bytes) from zarr's metadata classes, in this thread; None: not possible here.

    zarr's ``create_array`` round trip through its I/O loop cost 0.6 ms per array (27 arrays,
    17 ms, plus 12 ms writing their data), a tenth of a 512 x 512 build. The metadata here is
    zarr's own (``ArrayV3Metadata`` as ``init_array`` builds it, serialized by zarr), and each
    array's one data chunk is encoded by :class:`ChunkCodec` from that metadata. These are
    zarr internals, so any failure (another zarr version) returns None and the caller takes
    the public path; tests/test_build_overhead.py checks the bytes against xarray's store.
    """
    try:
        from zarr.core.array import AsyncArray, _parse_chunk_encoding_v3
        from zarr.core.buffer import default_buffer_prototype
        from zarr.core.dtype import parse_dtype
        from zarr.core.group import GroupMetadata

        prototype = default_buffer_prototype()
        encoded = {"zarr.json": GroupMetadata(attributes=attrs).to_buffer_dict(prototype)["zarr.json"].to_bytes()}
        dtypes: dict = {}  # zarr's dtype registry lookup costs 0.3 ms; the template has three dtypes
        for arguments in arrays:
            native = np.dtype(arguments["dtype"])
            dtype = dtypes.get(native) or dtypes.setdefault(native, parse_dtype(native, zarr_format=3))
            filters, serializer, compressors = _parse_chunk_encoding_v3(
                compressors=arguments.get("compressors", "auto"), filters="auto", serializer="auto", dtype=dtype)
            metadata = AsyncArray._create_metadata_v3(
                shape=tuple(arguments["shape"]), dtype=dtype, fill_value=arguments["fill_value"],
                chunk_shape=tuple(arguments["chunks"]), chunk_key_encoding={"name": "default", "separator": "/"},
                codecs=(*filters, serializer, *compressors), dimension_names=arguments.get("dimension_names"),
                attributes=arguments.get("attributes"))
            name = arguments["name"]
            document = metadata.to_buffer_dict(prototype)["zarr.json"].to_bytes()
            encoded[f"{name}/zarr.json"] = document
            if name in data:
                values = np.asarray(data[name])
                codec = ChunkCodec.from_metadata(name, json.loads(document), single_chunk=True)
                if codec is None or tuple(arguments["chunks"]) != values.shape:
                    return None
                encoded[f"{name}/{codec.key((0,) * values.ndim)}"] = codec.encode_whole(values)
        return encoded
    except Exception as error:  # noqa: BLE001 - zarr internals changed: the public path gives the same store
        logger.debug("template through zarr's public API (%s: %s)", type(error).__name__, error)
        return None


async def _encode_template(encoded: dict, attrs: dict, arrays: list[dict], data: dict[str, np.ndarray]) -> None:
    """Create the template's group and arrays in a ``MemoryStore`` over ``encoded`` (key -> zarr buffer)."""
    import asyncio

    from zarr.api.asynchronous import create_group
    from zarr.storage import MemoryStore

    group = await create_group(store=MemoryStore(encoded), overwrite=False, attributes=attrs, zarr_format=3)
    # Every chunk lands, even one equal to the fill value (an all-NaN certificate), as xarray wrote them.
    created = await asyncio.gather(*(group.create_array(**arguments, config={"write_empty_chunks": True})
                                     for arguments in arrays))
    await asyncio.gather(*(array.setitem(Ellipsis, data[array.basename]) for array in created if array.basename in data))


def add_margin_array(store: str | Path, plan: TilePlan) -> None:
    """Add the (empty) derived ``margin`` array to an initialized store, unless it is there already."""
    group = zarr.open_group(_zarr(store), mode="r+", use_consolidated=False)
    if "margin" not in group:
        group.create_array(**margin_array(plan.shape, plan.chunks))


#: Opened arrays of the running build (keyed by its location's token): on an object store each
#: open is one or two requests, as many as the chunk write itself.
_ARRAYS: collections.OrderedDict = collections.OrderedDict()
_ARRAYS_LOCK = threading.Lock()
_ARRAYS_SIZE = 32


def _array(store: str | Path, name: str, mode: str = "r") -> zarr.Array:
    where = location(store)
    if where.token is None:
        return _open_array(where, name, mode)
    key = (where.token, where.url, name, mode)
    with _ARRAYS_LOCK:
        array = _ARRAYS.get(key)
        if array is not None:
            _ARRAYS.move_to_end(key)
            return array
    array = _open_array(where, name, mode)
    with _ARRAYS_LOCK:
        _ARRAYS[key] = array
        while len(_ARRAYS) > _ARRAYS_SIZE:
            _ARRAYS.popitem(last=False)
    return array


def _open_array(store: StoreLocation, name: str, mode: str) -> zarr.Array:
    array = zarr.open_array(store.zarr_store(), path=name, mode=mode, zarr_format=3)
    # write_empty_chunks is a runtime setting, not stored metadata; every chunk must land, so a
    # tile whose values equal the fill value is still a key that finalize can list.
    return array.with_config({"write_empty_chunks": True})


def write_tile(store: str | Path, tile: Tile, label: np.ndarray, steps: np.ndarray) -> dict[str, str] | None:
    """Write one tile's 2-D ``label`` (int8) and ``steps`` (int16) blocks into its chunks.

    Returns:
        variable -> hex MD5 of its chunk's bytes, or None where zarr wrote them.
    """
    written = {}
    for name, block in zip(TILE_VARIABLES, (label, steps)):
        md5 = write_plane(store, name, tile.chunk_coords[:-2], block, origin=tile.chunk_coords[-2:])
        written[name] = None if md5 is None else next(iter(md5.values()))
    return None if None in written.values() else written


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


def read_tile(store: str | Path, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
    """The decoded 2-D ``label`` and ``steps`` blocks of one tile."""
    shape = (tile.x_stop - tile.x_start, tile.v_stop - tile.v_start)
    label, steps = (read_plane(store, name, tile.chunk_coords[:-2], shape, origin=tile.chunk_coords[-2:])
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
        hasher.update(little.reshape(-1).view(np.uint8).data)  # the bytes themselves, not a copy
    return hasher.hexdigest()


def label_counts(label: np.ndarray) -> list[int]:
    """How many points carry each label code -1..10 (12 counts, code order)."""
    # Codes -1..10 viewed as uint8 (-1 is 255): no int64 copy of the tile.
    counts = np.bincount(np.ascontiguousarray(label, dtype=np.int8).reshape(-1).view(np.uint8), minlength=256)
    if counts[11:255].any():
        raise BasinAtlasError(f"labels outside the codes -1..10: {sorted(set(np.unique(label).tolist()) - set(range(-1, 11)))}")
    return [int(counts[255]), *map(int, counts[:11])]


class ChunkCodec:
    """Whole-chunk encoding of one build array, done in the calling thread: the bytes zarr writes.

    The build's tile, re-hash and margin tasks move whole chunks only, and the template gives
    every such array one codec chain: ``bytes`` (little-endian) then ``zstd``, whose zarr codec is
    numcodecs' ``Zstd``. Encoding the chunk here and writing it as one file (or one PUT) skips
    zarr's per-call hop to its I/O loop and back, which cost about three times the compression
    itself per 256 x 256 tile. :meth:`from_metadata` returns ``None`` for any other layout (an
    older store, a hand-made one), and the caller then goes through zarr. The byte-for-byte
    equality with zarr's own writes is tested (tests/test_build_overhead.py).
    """

    __slots__ = ("name", "dtype", "chunk_shape", "fill_value", "compressor", "separator")

    def __init__(self, name: str, dtype: np.dtype, chunk_shape: tuple[int, ...], fill_value, compressor,
                 separator: str):
        self.name, self.dtype, self.chunk_shape = name, dtype, chunk_shape
        self.fill_value, self.compressor, self.separator = fill_value, compressor, separator

    @classmethod
    def from_metadata(cls, name: str, metadata: dict, *, single_chunk: bool = False) -> ChunkCodec | None:
        """The codec of array ``name`` from its parsed ``zarr.json``; None where zarr must do the I/O.

        ``single_chunk``: any shape and numeric dtype (a template array of one chunk, written by
        :meth:`encode_whole`) instead of the tile and margin layout.
        """
        from numcodecs import Zstd

        try:
            dtype = np.dtype(metadata["data_type"]).newbyteorder("<")
            chunk_shape = tuple(int(n) for n in metadata["chunk_grid"]["configuration"]["chunk_shape"])
            key_encoding = metadata["chunk_key_encoding"]
            codecs = metadata["codecs"]
            supported = (
                metadata.get("zarr_format") == 3 and metadata.get("node_type") == "array"
                and metadata["chunk_grid"].get("name") == "regular"
                and not metadata.get("storage_transformers")
                and key_encoding.get("name") == "default"
                and (dtype.kind in "iubf" if single_chunk else dtype.kind == "i")
                and (single_chunk or (len(chunk_shape) >= 2 and all(n == 1 for n in chunk_shape[:-2])))
                and len(codecs) == 2 and codecs[0].get("name") == "bytes"
                and (codecs[0].get("configuration") or {}).get("endian", "little") == "little"
                and codecs[1].get("name") == "zstd"
            )
            if not supported:
                return None
            separator = (key_encoding.get("configuration") or {}).get("separator", "/")
            zstd = codecs[1].get("configuration") or {}
            compressor = Zstd(level=int(zstd.get("level", 0)), checksum=bool(zstd.get("checksum", False)))
            fill_value = None if single_chunk else dtype.type(metadata["fill_value"])
            return cls(name, dtype, chunk_shape, fill_value, compressor, separator)
        except (KeyError, TypeError, ValueError, AttributeError):
            return None

    def key(self, coords: Iterable[int]) -> str:
        """The chunk's key inside the array ("c/0/.../1")."""
        return "c" + self.separator + self.separator.join(map(str, coords))

    def encode(self, block: np.ndarray) -> bytes:
        """One chunk's bytes from its 2-D ``block``; an edge block is padded with the fill value, as zarr does."""
        rows, columns = self.chunk_shape[-2:]
        if block.shape != (rows, columns):
            padded = np.full((rows, columns), self.fill_value, dtype=self.dtype)
            padded[:block.shape[0], :block.shape[1]] = block
            block = padded
        return self.compressor.encode(np.ascontiguousarray(block, dtype=self.dtype))

    def encode_whole(self, values: np.ndarray) -> bytes:
        """The bytes of the one chunk of an array whose chunk is the whole array (``values``)."""
        return self.compressor.encode(np.ascontiguousarray(values, dtype=self.dtype))

    def decode(self, data: bytes, shape: tuple[int, int]) -> np.ndarray:
        """The 2-D block of ``shape`` (an edge chunk's part on the grid) from one chunk's bytes.

        Raises:
            BasinAtlasError: the bytes do not decode to a chunk of this array (damaged).
        """
        rows, columns = self.chunk_shape[-2:]
        try:
            decoded = np.frombuffer(self.compressor.decode(data), dtype=self.dtype)
        except Exception as error:  # noqa: BLE001 - numcodecs raises RuntimeError, ValueError... for damaged input
            raise BasinAtlasError(f"chunk of {self.name!r} does not decode ({error})") from None
        if decoded.size != rows * columns:
            raise BasinAtlasError(f"chunk of {self.name!r} decodes to {decoded.size} values, not {rows * columns}")
        return decoded.reshape(rows, columns)[:shape[0], :shape[1]]

    def fill(self, shape: tuple[int, int]) -> np.ndarray:
        """What zarr reads for a missing chunk: the fill value."""
        return np.full(shape, self.fill_value, dtype=self.dtype)


#: Per build run (location token) and array name: its :class:`ChunkCodec`, or None (zarr does the I/O).
_CODECS: dict[tuple, ChunkCodec | None] = {}


def chunk_codec(store, name: str) -> ChunkCodec | None:
    """The :class:`ChunkCodec` of array ``name``, cached for the build run; None where zarr does the I/O."""
    where = location(store)
    key = (where.token, where.url, name)
    if where.token is not None and key in _CODECS:
        return _CODECS[key]
    text = read_store_file(where, f"{name}/zarr.json")
    codec = None
    if text is not None:
        try:
            codec = ChunkCodec.from_metadata(name, json.loads(text))
        except ValueError:
            codec = None
    if where.token is not None:
        with _ARRAYS_LOCK:
            _CODECS[key] = codec
            while len(_CODECS) > _ARRAYS_SIZE:
                _CODECS.pop(next(iter(_CODECS)))
    return codec


def _put_chunks(where: StoreLocation, items: dict[str, bytes]) -> None:
    """Write whole chunk objects (store-relative key -> bytes), each atomically.

    A local chunk goes to ``<key>.<uuid>.partial`` and is renamed over the key (zarr's own
    ``LocalStore`` protocol, so :func:`remove_partial_files` and the listings know the leftovers
    of a killed writer); an object-store PUT is atomic, and a batch goes out concurrently.
    """
    if where.remote:
        objects = where.object_store()
        if objects is None:
            filesystem, root = where.filesystem()
            filesystem.pipe({f"{root}/{key}": data for key, data in items.items()})
            return
        import obstore

        def put(item: tuple[str, bytes]) -> None:
            with _obstore_errors(where, item[0]):
                obstore.put(objects, *item)

        if len(items) <= 2:
            for item in items.items():
                put(item)
            return
        # obstore releases the GIL: a batch (a template, a margin slice) goes out concurrently.
        with concurrent.futures.ThreadPoolExecutor(REMOTE_PUT_THREADS) as pool:
            list(pool.map(put, items.items()))
        return
    for key, data in items.items():
        path = os.path.join(where.url, key)
        temporary = f"{path}.{uuid.uuid4().hex}.partial"
        try:
            handle = open(temporary, "wb")
        except FileNotFoundError:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            handle = open(temporary, "wb")
        try:
            with handle:
                handle.write(data)
            os.replace(temporary, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
            raise


@contextlib.contextmanager
def _obstore_errors(where: StoreLocation, key: str):
    """obstore's errors as the OSError subclasses s3fs raises (FileNotFoundError, PermissionError, OSError), naming the object."""
    from obstore import exceptions

    try:
        yield
    except exceptions.NotFoundError:
        raise FileNotFoundError(f"{where.url}/{key}") from None
    except (exceptions.PermissionDeniedError, exceptions.UnauthenticatedError) as error:
        raise PermissionError(f"{where.url}/{key}: {error}".splitlines()[0]) from None
    except exceptions.BaseError as error:
        raise OSError(f"{where.url}/{key}: {type(error).__name__}: {error}".splitlines()[0]) from None


def _get_chunks(where: StoreLocation, keys: list[str]) -> list[bytes | None]:
    """The bytes of whole chunk objects (store-relative keys); None for an absent one."""
    objects = where.object_store() if where.remote else None
    if objects is not None:
        import obstore

        def fetch(key: str) -> bytes | None:
            try:
                with _obstore_errors(where, key):
                    return obstore.get(objects, key).bytes().to_bytes()
            except FileNotFoundError:
                return None

        if len(keys) <= 2:
            return [fetch(key) for key in keys]
        with concurrent.futures.ThreadPoolExecutor(REMOTE_PUT_THREADS) as pool:
            return list(pool.map(fetch, keys))
    if where.remote:
        filesystem, root = where.filesystem()
        paths = [f"{root}/{key}" for key in keys]
        found = filesystem.cat(paths, on_error="return")
        chunks = []
        for path in paths:
            value = found.get(path, None)
            if isinstance(value, BaseException) and not isinstance(value, FileNotFoundError):
                raise value
            chunks.append(value if isinstance(value, bytes) else None)
        return chunks
    chunks = []
    for key in keys:
        try:
            with open(os.path.join(where.url, key), "rb") as handle:
                chunks.append(handle.read())
        except FileNotFoundError:
            chunks.append(None)
    return chunks


def _spatial_chunks(where: StoreLocation, name: str, codec: ChunkCodec | None) -> tuple[int, int]:
    return codec.chunk_shape[-2:] if codec is not None else tuple(_array(where, name).chunks[-2:])


def _plane_chunks(chunk: tuple[int, int], shape: tuple[int, int]):
    """(block coords, slices) of the chunks covering a 2-D plane of ``shape`` with chunks of ``chunk``."""
    for i in range(0, shape[0], chunk[0]):
        for j in range(0, shape[1], chunk[1]):
            yield (i // chunk[0], j // chunk[1]), (slice(i, min(i + chunk[0], shape[0])), slice(j, min(j + chunk[1], shape[1])))


def write_plane(store, name: str, leading: tuple[int, ...], plane: np.ndarray, origin: tuple[int, int] = (0, 0)
                ) -> dict[str, str] | None:
    """Write the 2-D ``plane`` into array ``name`` at chunk coords ``leading`` over the non-grid dims.

    ``origin``: the chunk coords of the plane's first block over (x, v); the plane's shape must
    cover whole chunks (or end at the grid's edge). One tile is a plane of one chunk.

    Returns:
        store-relative chunk key -> hex MD5 of the bytes written (an object store's ETag of a
        single PUT, see :func:`chunk_etags`); None where zarr wrote the chunks.
    """
    where = location(store)
    codec = chunk_codec(where, name)
    chunk = _spatial_chunks(where, name, codec)
    blocks = [((*leading, origin[0] + i, origin[1] + j), plane[rows, columns])
              for (i, j), (rows, columns) in _plane_chunks(chunk, plane.shape)]
    if codec is None:
        array = _array(where, name, mode="r+")
        for coords, block in blocks:
            region = (*(slice(c, c + 1) for c in coords[:-2]),
                      *(slice(c * n, c * n + m) for c, n, m in zip(coords[-2:], chunk, block.shape)))
            array[region] = block.reshape((1,) * len(leading) + block.shape)
        return None
    items = {f"{name}/{codec.key(coords)}": codec.encode(block) for coords, block in blocks}
    _put_chunks(where, items)
    return {key: hashlib.md5(data, usedforsecurity=False).hexdigest() for key, data in items.items()}


def read_plane(store, name: str, leading: tuple[int, ...], shape: tuple[int, int], origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The 2-D plane of ``shape`` of array ``name`` at chunk coords ``leading``, from chunk ``origin`` (x, v).

    A missing chunk reads as the fill value, as zarr reads it (completeness is decided by listing
    keys: :func:`missing_tiles`).

    Raises:
        BasinAtlasError: a chunk is damaged (does not decode), naming its key.
    """
    where = location(store)
    codec = chunk_codec(where, name)
    chunk = _spatial_chunks(where, name, codec)
    pieces = list(_plane_chunks(chunk, shape))
    if codec is None:
        start = [o * n for o, n in zip(origin, chunk)]
        region = (*(slice(c, c + 1) for c in leading), *(slice(s, s + m) for s, m in zip(start, shape)))
        return _array(where, name)[region].reshape(shape)
    keys = [f"{name}/{codec.key((*leading, origin[0] + i, origin[1] + j))}" for (i, j), _ in pieces]
    plane = None
    for key, data, (_, (rows, columns)) in zip(keys, _get_chunks(where, keys), pieces):
        block_shape = (rows.stop - rows.start, columns.stop - columns.start)
        try:
            block = codec.fill(block_shape) if data is None else codec.decode(data, block_shape)
        except BasinAtlasError as error:
            raise BasinAtlasError(f"{where.url}/{key}: {error}; run basin-atlas verify") from None
        if len(pieces) == 1:
            return block
        if plane is None:
            plane = np.empty(shape, dtype=codec.dtype)
        plane[rows, columns] = block
    return plane


def stored_chunk_keys(store: str | Path, name: str) -> set[str]:
    """The chunk keys (``"c/0/.../1"``) of array ``name`` that exist in the store, by listing it.

    zarr 3.1 reads a missing chunk as the fill value without complaint (``read_missing_chunks`` is
    accepted and ignored), so completeness is decided by listing keys, never by reading.
    """
    where = location(store)
    if not where.remote:
        # A directory walk: zarr's listing goes through its I/O loop and opens the group first.
        base = os.path.join(where.url, name)
        keys = set()
        for directory, _, files in os.walk(os.path.join(base, "c")):
            prefix = os.path.relpath(directory, base).replace(os.sep, "/")
            keys.update(f"{prefix}/{file}" for file in files if not file.endswith(".partial"))
        return keys
    group = zarr.open_group(_zarr(store), mode="r")

    async def listing() -> set[str]:
        prefix = f"{name}/c/"
        return {key[len(name) + 1:] async for key in group.store.list_prefix(prefix) if not key.endswith(".partial")}

    # zarr's own sync bridge runs the coroutine on zarr's I/O loop thread, so this also works
    # where the caller's thread already runs an event loop (Jupyter); asyncio.run would raise there.
    return _zarr_sync(listing())


def read_store_file(store, name: str) -> str | None:
    """The text of the build file ``name`` (manifest, ledger) inside a local or fsspec store; None if absent."""
    where = location(store)
    try:
        if not where.remote:
            path = Path(where.url) / name
            return path.read_text(encoding="utf-8") if path.is_file() else None
        data = _get_chunks(where, [name])[0] if where.object_store() is not None else _cat_or_none(where, name)
        return None if data is None else data.decode("utf-8")
    except UnicodeDecodeError as error:  # a damaged build file: name it, never a codec traceback
        path = str(Path(where.url) / name) if not where.remote else f"{where.url.rstrip('/')}/{name}"
        raise BasinAtlasError(
            f"{path!r} is damaged (not UTF-8 text: {error.reason} at byte {error.start}); "
            "run basin-atlas verify, and rebuild (or re-publish) the store if it stays damaged"
        ) from None


def _cat_or_none(where: StoreLocation, name: str) -> bytes | None:
    filesystem, _ = where.filesystem()
    try:
        return filesystem.cat_file(where.key(name))
    except FileNotFoundError:
        return None


def write_store_file(store, name: str, text: str) -> None:
    """Write the build file ``name`` whole: a fsynced temporary and a rename locally, one PUT on object stores."""
    where = location(store)
    if not where.remote:
        write_text_atomically(Path(where.url) / name, text)
        return
    _put_chunks(where, {name: text.encode("utf-8")})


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


def open_group(store):
    """The store's root group as readers open it (consolidated metadata when present)."""
    with ignoring_build_files():
        return zarr.open_group(_zarr(store), mode="r")


def read_root_attrs(store: str | Path) -> dict[str, Any]:
    """The store's global attributes, read from the root group's own metadata (not the consolidated copy)."""
    return dict(zarr.open_group(_zarr(store), mode="r", use_consolidated=False).attrs)


def append_history(store: str | Path, what: str) -> None:
    """Append one line to the store's ``history`` attribute (:func:`atlas.schema.append_history`)."""
    from ..atlas.schema import append_history as history_line

    group = zarr.open_group(_zarr(store), mode="r+", use_consolidated=False)
    group.attrs.update({"history": history_line(group.attrs.get("history"), what)})


def consolidate(store: str | Path, history: str | None = None, *, members: dict[str, dict] | None = None) -> None:
    """Consolidate the metadata, first appending ``history`` (one line) if given; the last write of a build.

    The consolidated root ``zarr.json`` is assembled from the arrays' own metadata and written
    once: the same bytes as ``zarr.consolidate_metadata`` (tested), without opening ~60 arrays
    through zarr's I/O loop. A directory store reads its arrays' ``zarr.json`` files (through a
    fsynced temporary and a rename); an object store uses ``members`` (array name -> metadata,
    what :func:`initialize_store` returned when this run wrote the template) and so costs one
    GET and one PUT instead of a GET per array, else it goes through zarr.
    """
    where = location(store)
    if not where.remote:
        root = Path(where.url)
        found = {}
        for child in sorted(os.scandir(root), key=lambda entry: entry.name):
            member = os.path.join(child.path, "zarr.json")
            if child.is_dir() and os.path.isfile(member):
                with open(member, encoding="utf-8") as handle:
                    found[child.name] = json.load(handle)
        metadata = json.loads((root / "zarr.json").read_text(encoding="utf-8"))
        write_text_atomically(root / "zarr.json", _consolidated_document(metadata, history, found))
        return
    if members is not None:
        metadata = json.loads(read_store_file(where, "zarr.json"))
        write_store_file(where, "zarr.json", _consolidated_document(metadata, history, dict(sorted(members.items()))))
        return
    if history is not None:
        append_history(where, history)
    with ignoring_build_files(), warnings.catch_warnings():
        # Deliberate: consolidated v3 metadata is a zarr-python extension that xarray reads.
        warnings.filterwarnings("ignore", "Consolidated metadata is currently not part", UserWarning)
        with zarr.config.set({"async.concurrency": REMOTE_ASYNC_CONCURRENCY}):
            zarr.consolidate_metadata(_zarr(store), zarr_format=3)


def _consolidated_document(metadata: dict, history: str | None, members: dict[str, dict]) -> str:
    """The consolidated root ``zarr.json`` text: zarr's own layout (GroupMetadata.to_dict), its JSON indent."""
    from ..atlas.schema import append_history as history_line

    attributes = dict(metadata.get("attributes") or {})
    if history is not None:
        attributes["history"] = history_line(attributes.get("history"), history)
    consolidated = {"attributes": attributes, "zarr_format": 3,
                    "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": members},
                    "node_type": "group"}
    return json.dumps(consolidated, indent=zarr.config.get("json_indent"), allow_nan=True)


def write_json_atomically(path: Path, payload: Any) -> None:
    """Write JSON to ``path`` through a fsynced temporary file and a rename, so readers never see half of it."""
    write_text_atomically(path, json.dumps(payload, indent=1, sort_keys=True))


def write_text_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a fsynced temporary file and a rename."""
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)


def write_manifest(store, payload: Any) -> None:
    """Write the tile-hash manifest (:data:`TILE_HASHES_NAME`) whole."""
    write_store_file(store, TILE_HASHES_NAME, json.dumps(payload, indent=1, sort_keys=True))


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
