"""The read copy of a finished atlas (``atlas.zarr`` of a publication) and the digests of what it stores.

The build store is laid out for writing: one chunk per tile. The read copy is laid out for
reading: each variable of one (parameters, phase) slice is one shard, so a reader fetches one
object per slice; every chunk and the shard index carry a crc32c checksum, so a damaged byte is a
codec error that names its tile rather than a silently wrong label. The digests are those of
``pipeline.store.digest``, the ones the build recorded, so the copy is checked against the
build tile by tile.
"""

from __future__ import annotations

import concurrent.futures
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec

from ..atlas import schema
from ..atlas.stores import ignoring_build_files
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import ORBIT_NAMES
from ..pipeline import store as atlas_store
from ..pipeline.objects import write_json_atomically
from ..pipeline.plan import GridSlice, Tile, TilePlan
from .layout import ZARR_NAME, files_below

__all__ = [
    "SLICE_VARIABLES",
    "check_read_copy",
    "shard_file",
    "stored_digests",
    "write_digests",
    "write_read_copy",
    "write_zip_copy",
]

#: The tile variables and the per-orbit derived one, sharded per slice in the read copy.
SLICE_VARIABLES = ("label", "steps", "margin")


def _tile_digests(label: np.ndarray, steps: np.ndarray, tiles: Sequence[Tile]) -> dict[str, str]:
    """Tile id -> digest of its label and steps blocks, cut from one slice's (x, v) planes."""
    return {tile.tile_id: atlas_store.digest(label[tile.x_start:tile.x_stop, tile.v_start:tile.v_stop],
                                             steps[tile.x_start:tile.x_stop, tile.v_start:tile.v_stop])
            for tile in tiles}


def _margin_digests(margin: np.ndarray, slice_name: str, orbits: Sequence[str] = ORBIT_NAMES) -> dict[str, str]:
    """Margin id (``schema.margin_id``) -> digest, from one slice's (orbit, x, v) margin block.

    ``orbits``: the names of the atlas's ``orbit`` dimension (``TilePlan.orbits``; an [excitation] atlas's own).
    """
    return {schema.margin_id(orbit, slice_name): atlas_store.digest(margin[position])
            for position, orbit in enumerate(orbits)}


def _copy_array_attrs(array: zarr.Array, dims: Sequence[str] = schema.DIMS) -> dict[str, Any]:
    attrs = dict(array.attrs)
    # The builder's xarray encoding leaves a _FillValue attribute on coordinates; CF forbids it there.
    if array.metadata.dimension_names in ((name,) for name in (*dims, "orbit")):
        attrs.pop("_FillValue", None)
    return attrs


def _codecs():
    return (ZstdCodec(level=3), Crc32cCodec())


def write_read_copy(store: str | Path, target: Path, plan: TilePlan, attrs: dict[str, Any],
                    threads: int = 4) -> tuple[dict[str, str], dict[str, str], dict[str, list[int]]]:
    """Write the read copy of ``store`` into ``target`` and return what it holds, from the data copied.

    Args:
        store: the finished build store (only read).
        target: the new read copy's directory (must not exist).
        plan: the store's tile plan.
        attrs: the copy's global attributes.
        threads: slices copied at once; memory holds one slice per thread.

    Returns:
        (tile id -> digest of label and steps, margin id -> digest, slice id -> label counts -1..10)

    Raises:
        BasinAtlasError: a slice holds never-written fill values.
    """
    with ignoring_build_files():
        source = zarr.open_group(str(store), mode="r", use_consolidated=False)
        names = sorted(source.array_keys())
    group = zarr.open_group(str(target), mode="w-", zarr_format=3, attributes=attrs)
    inner = plan.chunks[-2:]
    orbit_names = [name for name, _ in plan.orbits]
    created = {}
    for name in names:
        array = source[name]
        dims = tuple(array.metadata.dimension_names)
        if name in SLICE_VARIABLES:
            lead = array.ndim - 2
            created[name] = group.create_array(
                name, shape=array.shape, dtype=array.dtype, fill_value=array.fill_value,
                shards=(1,) * lead + array.shape[-2:], chunks=(1,) * lead + tuple(inner),
                compressors=_codecs(), dimension_names=dims, attributes=_copy_array_attrs(array, plan.dims))
            continue
        data, attributes, fill = array[...], _copy_array_attrs(array, plan.dims), array.fill_value
        if name == "orbit" and plan.dims == schema.DIMS:  # integer codes with flags, also for a store built with the orbit names as strings
            data, attributes, fill = np.array(schema.ORBIT_CODES, dtype=np.int8), dict(schema.ORBIT_ATTRS), 0
        copy = group.create_array(name, shape=array.shape, dtype=data.dtype, fill_value=fill, chunks=array.shape,
                                  compressors=_codecs(), dimension_names=dims, attributes=attributes)
        copy[...] = data
    by_slice = plan.tiles_by_slice()

    def copy_slice(grid_slice: GridSlice):
        index, slice_id = grid_slice.index, grid_slice.slice_id
        blocks = {}
        for name in SLICE_VARIABLES:
            if name not in created:
                continue
            key = (slice(None), *index) if name == "margin" else index
            block = source[name].with_config({"write_empty_chunks": True})[key]
            created[name].with_config({"write_empty_chunks": True})[key] = block
            blocks[name] = block
        label, steps = blocks["label"], blocks["steps"]
        margins = _margin_digests(blocks["margin"], slice_id, orbit_names) if "margin" in blocks else {}
        if (label == schema.LABEL_FILL).any() or (steps == schema.STEPS_FILL).any():
            raise BasinAtlasError(f"slice {slice_id} of {str(store)!r} holds never-written fill values; nothing was "
                                  "published")
        return _tile_digests(label, steps, by_slice[grid_slice]), margins, slice_id, atlas_store.label_counts(label)

    tile_digests, margin_digests, counts = {}, {}, {}
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for tiles, margins, slice_id, slice_counts in pool.map(copy_slice, by_slice):
            tile_digests.update(tiles)
            margin_digests.update(margins)
            counts[slice_id] = slice_counts
    return tile_digests, margin_digests, counts


def write_digests(zarr_root: Path, spec_hash: str, tiles: dict[str, str], margins: dict[str, str]) -> None:
    """Write the copy's ``tile_hashes.json``: the digests every tile and margin slice must decode to."""
    write_json_atomically(zarr_root / atlas_store.TILE_HASHES_NAME,
                          atlas_store.tile_hashes_document(spec_hash, tiles, margins or None))


def stored_digests(zarr_root: str, plan: TilePlan, storage_options: dict | None = None,
                   threads: int = 4) -> tuple[dict[str, str], dict[str, str]]:
    """Digests of every tile (label + steps) and margin slice decoded from a read copy, one shard per read.

    A shard that fails to decode (its crc32c) gives ``"undecodable: ..."`` (:data:`pipeline.store.UNDECODABLE`)
    for each of its tiles instead of an error, so that a verify names every damaged tile.
    """
    group = zarr.open_group(zarr_root, mode="r", storage_options=storage_options)
    by_slice = plan.tiles_by_slice()
    orbit_names = [name for name, _ in plan.orbits]

    def one(grid_slice: GridSlice):
        index, slice_id = grid_slice.index, grid_slice.slice_id
        tiles, margins = {}, {}
        try:
            tiles = _tile_digests(group["label"][index], group["steps"][index], by_slice[grid_slice])
        except Exception as error:  # a corrupted shard fails in the codec (crc32c): name it, do not stop
            tiles = {tile.tile_id: f"{atlas_store.UNDECODABLE}: {type(error).__name__}: {error}" for tile in by_slice[grid_slice]}
        if "margin" in group:
            try:
                margins = _margin_digests(group["margin"][(slice(None), *index)], slice_id, orbit_names)
            except Exception as error:  # noqa: BLE001
                margins = {schema.margin_id(orbit, slice_id): f"{atlas_store.UNDECODABLE}: {error}" for orbit in orbit_names}
        return tiles, margins

    tiles, margins = {}, {}
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for slice_tiles, slice_margins in pool.map(one, by_slice):
            tiles.update(slice_tiles)
            margins.update(slice_margins)
    return tiles, margins


def check_read_copy(zarr_root: Path, plan: TilePlan, tiles: dict[str, str], margins: dict[str, str]) -> None:
    """Decode the finished read copy again and compare every tile and margin slice with the store's digests.

    Raises:
        BasinAtlasError: naming the first tiles or margin slices that differ.
    """
    found_tiles, found_margins = stored_digests(str(zarr_root), plan)
    if found_tiles != tiles or found_margins != margins:
        expected, found = {**tiles, **margins}, {**found_tiles, **found_margins}
        bad = sorted(key for key in expected if found.get(key) != expected[key])
        raise BasinAtlasError(f"the read copy differs from the store in {bad[:5]}; nothing was published")


def shard_file(variable: str, tile_id: str) -> str:
    """The file of the read copy (relative to the publication) that holds ``tile_id`` of ``variable``."""
    return f"{ZARR_NAME}/{variable}/c/" + "/".join([*tile_id.split(".")[:6], "0", "0"])


def write_zip_copy(source: Path, target: Path) -> None:
    """Write the directory ``source`` as the zip ``target``, its members stored (not deflated).

    The chunks are already compressed, and a stored member can be range-read over HTTP.
    """
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name in files_below(source):
            archive.write(source / name, name)
