"""Chunk I/O of the build's arrays: a tile's chunks, a plane of chunks, any region.

Public zarr (``zarr.open_array`` and array slicing, :func:`write_slice` and :func:`read_slice`)
is the reference path for every read and write. The one faster path is :class:`ChunkCodec`: for
an array whose layout it encodes exactly (a regular grid, one chunk over the non-grid axes, the
``bytes`` + ``zstd`` chain, no sharding), :func:`write_plane` and :func:`read_plane` encode and
decode whole chunks in the calling thread and move each as one object (:mod:`pipeline.objects`),
skipping zarr's hop to its I/O loop per call. :func:`chunk_codec` returns ``None`` for any other
layout, and the same functions then go through public zarr. tests/test_chunk_io.py proves the
bytes identical to what public zarr writes; benchmarks/chunk_io.py times both paths.
"""

from __future__ import annotations

import collections
import hashlib
import json
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import zarr
from numcodecs import Zstd

from ..atlas.stores import StoreLocation
from ..kernels.errors import BasinAtlasError
from .objects import get_objects, put_objects, read_store_file
from .plan import Tile

__all__ = [
    "TILE_VARIABLES",
    "ChunkCodec",
    "chunk_codec",
    "read_plane",
    "read_slice",
    "read_tile",
    "write_plane",
    "write_slice",
    "write_tile",
]

#: The variables a tile task writes, one chunk each per tile.
TILE_VARIABLES = ("label", "steps")

#: Opened arrays of the running build (keyed by its location's token): on an object store each
#: open is one or two requests, as many as the chunk write itself.
_ARRAYS: collections.OrderedDict = collections.OrderedDict()
_ARRAYS_LOCK = threading.Lock()
_CACHE_SIZE = 32


def _array(store, name: str, mode: str = "r") -> zarr.Array:
    """Array ``name`` of ``store`` opened through public zarr, cached for the build run (the location's token)."""
    where = StoreLocation.of(store)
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
        while len(_ARRAYS) > _CACHE_SIZE:
            _ARRAYS.popitem(last=False)
    return array


def _open_array(store: StoreLocation, name: str, mode: str) -> zarr.Array:
    array = zarr.open_array(store.zarr_store(), path=name, mode=mode, zarr_format=3)
    # write_empty_chunks is a runtime setting, not stored metadata; every chunk must land, so a
    # tile whose values equal the fill value is still a key that finalize can list.
    return array.with_config({"write_empty_chunks": True})


def write_slice(store, name: str, region: tuple[slice, ...], block: np.ndarray) -> None:
    """Write ``block`` into ``region`` of array ``name`` through public zarr (e.g. one margin slice)."""
    _array(store, name, mode="r+")[region] = block


def read_slice(store, name: str, region: tuple[slice, ...]) -> np.ndarray:
    """Read ``region`` of array ``name`` through public zarr."""
    return _array(store, name)[region]


class ChunkCodec:
    """Whole-chunk encoding of one build array, done in the calling thread: the bytes zarr writes.

    The build's tile, re-hash and margin tasks move whole chunks only, and the template gives
    every such array one codec chain: ``bytes`` (little-endian) then ``zstd``, whose zarr codec is
    numcodecs' ``Zstd``. :meth:`from_metadata` returns ``None`` for any other layout (an older
    store, a hand-made one, a sharded array), and the caller then goes through public zarr.
    """

    __slots__ = ("name", "dtype", "chunk_shape", "fill_value", "compressor", "separator")

    def __init__(self, name: str, dtype: np.dtype, chunk_shape: tuple[int, ...], fill_value, compressor,
                 separator: str):
        self.name, self.dtype, self.chunk_shape = name, dtype, chunk_shape
        self.fill_value, self.compressor, self.separator = fill_value, compressor, separator

    @classmethod
    def from_metadata(cls, name: str, metadata: dict, *, single_chunk: bool = False) -> ChunkCodec | None:
        """The codec of array ``name`` from its parsed ``zarr.json``; None where public zarr must do the I/O.

        ``single_chunk``: any shape and numeric dtype (a template array of one chunk, written by
        :meth:`encode_whole`) instead of the tile and margin layout.
        """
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


#: Per build run (location token) and array name: its :class:`ChunkCodec`, or None (public zarr does the I/O).
_CODECS: dict[tuple, ChunkCodec | None] = {}


def chunk_codec(store, name: str) -> ChunkCodec | None:
    """The :class:`ChunkCodec` of array ``name``, cached for the build run; None where public zarr does the I/O."""
    where = StoreLocation.of(store)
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
            while len(_CODECS) > _CACHE_SIZE:
                _CODECS.pop(next(iter(_CODECS)))
    return codec


def _spatial_chunks(where: StoreLocation, name: str, codec: ChunkCodec | None) -> tuple[int, int]:
    return codec.chunk_shape[-2:] if codec is not None else tuple(_array(where, name).chunks[-2:])


def _plane_chunks(chunk: tuple[int, int], shape: tuple[int, int]) -> Iterator[tuple[tuple[int, int], tuple[slice, slice]]]:
    """(block coords, slices) of the chunks covering a 2-D plane of ``shape`` with chunks of ``chunk``."""
    for i in range(0, shape[0], chunk[0]):
        for j in range(0, shape[1], chunk[1]):
            yield (i // chunk[0], j // chunk[1]), (slice(i, min(i + chunk[0], shape[0])), slice(j, min(j + chunk[1], shape[1])))


def _plane_region(leading: tuple[int, ...], start: tuple[int, int], shape: tuple[int, int]) -> tuple[slice, ...]:
    """The array region of a 2-D block of ``shape`` at grid point ``start``, chunk coords ``leading`` before it."""
    return (*(slice(c, c + 1) for c in leading), *(slice(s, s + m) for s, m in zip(start, shape)))


def write_plane(store, name: str, leading: tuple[int, ...], plane: np.ndarray, origin: tuple[int, int] = (0, 0)
                ) -> dict[str, str] | None:
    """Write the 2-D ``plane`` into array ``name`` at chunk coords ``leading`` over the non-grid dims.

    ``origin``: the chunk coords of the plane's first block over (x, v); the plane's shape must
    cover whole chunks (or end at the grid's edge). One tile is a plane of one chunk.

    Returns:
        store-relative chunk key -> hex MD5 of the bytes written (an object store's ETag of a
        single PUT, see :func:`pipeline.store.chunk_etags`); None where public zarr wrote the chunks.
    """
    where = StoreLocation.of(store)
    codec = chunk_codec(where, name)
    chunk = _spatial_chunks(where, name, codec)
    blocks = [((*leading, origin[0] + i, origin[1] + j), plane[rows, columns])
              for (i, j), (rows, columns) in _plane_chunks(chunk, plane.shape)]
    if codec is None:
        for coords, block in blocks:
            region = _plane_region(coords[:-2], tuple(c * n for c, n in zip(coords[-2:], chunk)), block.shape)
            write_slice(where, name, region, block.reshape((1,) * len(leading) + block.shape))
        return None
    items = {f"{name}/{codec.key(coords)}": codec.encode(block) for coords, block in blocks}
    put_objects(where, items)
    return {key: hashlib.md5(data, usedforsecurity=False).hexdigest() for key, data in items.items()}


def read_plane(store, name: str, leading: tuple[int, ...], shape: tuple[int, int], origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The 2-D plane of ``shape`` of array ``name`` at chunk coords ``leading``, from chunk ``origin`` (x, v).

    A missing chunk reads as the fill value, as zarr reads it (completeness is decided by listing
    keys: :func:`pipeline.store.missing_tiles`).

    Raises:
        BasinAtlasError: a chunk is damaged (does not decode), naming its key.
    """
    where = StoreLocation.of(store)
    codec = chunk_codec(where, name)
    chunk = _spatial_chunks(where, name, codec)
    if codec is None:
        start = tuple(o * n for o, n in zip(origin, chunk))
        return read_slice(where, name, _plane_region(leading, start, shape)).reshape(shape)
    pieces = list(_plane_chunks(chunk, shape))
    keys = [f"{name}/{codec.key((*leading, origin[0] + i, origin[1] + j))}" for (i, j), _ in pieces]
    plane = None
    for key, data, (_, (rows, columns)) in zip(keys, get_objects(where, keys), pieces):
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


def write_tile(store: str | Path, tile: Tile, label: np.ndarray, steps: np.ndarray) -> dict[str, str] | None:
    """Write one tile's 2-D ``label`` (int8) and ``steps`` (int16) blocks into its chunks.

    Returns:
        variable -> hex MD5 of its chunk's bytes, or None where public zarr wrote them.
    """
    written = {}
    for name, block in zip(TILE_VARIABLES, (label, steps)):
        md5 = write_plane(store, name, tile.chunk_coords[:-2], block, origin=tile.chunk_coords[-2:])
        written[name] = None if md5 is None else next(iter(md5.values()))
    return None if None in written.values() else written


def read_tile(store: str | Path, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
    """The decoded 2-D ``label`` and ``steps`` blocks of one tile."""
    shape = (tile.x_stop - tile.x_start, tile.v_stop - tile.v_start)
    label, steps = (read_plane(store, name, tile.chunk_coords[:-2], shape, origin=tile.chunk_coords[-2:])
                    for name in TILE_VARIABLES)
    return label, steps
