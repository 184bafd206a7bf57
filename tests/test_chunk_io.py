"""Every fast path of the store I/O writes the bytes public zarr writes, locally and on S3 (moto).

Each test writes the same thing into two stores, once through the fast path (pipeline.chunks,
pipeline.metadata) and once through public zarr only, then compares every stored object byte for
byte and the decoded arrays. Last, the one open of a store's dataset (atlas.stores.open_store_dataset).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import uuid
import warnings

import numpy as np
import pytest
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec

from basin_atlas.atlas.stores import StoreLocation, open_store_dataset
from basin_atlas.kernels import orbit_catalogue
from basin_atlas.pipeline import TilePlan
from basin_atlas.pipeline.chunks import chunk_codec, read_plane, read_tile, write_plane, write_tile
from basin_atlas.pipeline.metadata import (
    consolidate,
    consolidate_through_zarr,
    create_template,
    initialize_store,
    read_root_attrs,
    template_contents,
    write_template,
)
from basin_atlas.pipeline.store import stored_chunk_keys

from conftest import REPOSITORY

#: Arrays as the build store lays them out (x 37 and v 21 points: edge chunks on both axes), and
#: two layouts the fast path declines (sharded, an extra checksum codec), which go through zarr.
ARRAYS = {
    "label": {"shape": (2, 1, 37, 21), "chunks": (1, 1, 16, 16), "dtype": "int8", "fill_value": -2},
    "steps": {"shape": (2, 1, 37, 21), "chunks": (1, 1, 16, 16), "dtype": "int16", "fill_value": -1},
    "margin": {"shape": (7, 2, 1, 37, 21), "chunks": (1, 1, 1, 37, 21), "dtype": "int8", "fill_value": -1},
    "sharded": {"shape": (2, 1, 37, 21), "chunks": (1, 1, 16, 16), "shards": (1, 1, 64, 32), "dtype": "int8",
                "fill_value": -2},
    "checksummed": {"shape": (2, 1, 37, 21), "chunks": (1, 1, 16, 16), "dtype": "int16", "fill_value": -1,
                    "compressors": (ZstdCodec(level=3), Crc32cCodec())},
}
FAST = {"label", "steps", "margin"}


@pytest.fixture(params=["local", "s3"])
def two_stores(request, tmp_path):
    """Two empty store locations of one kind: (fast, public)."""
    if request.param == "local":
        return StoreLocation.of(tmp_path / "fast.zarr"), StoreLocation.of(tmp_path / "public.zarr")
    endpoint = request.getfixturevalue("s3_endpoint")
    options = {"key": "testing", "secret": "testing", "endpoint_url": endpoint}
    bucket = f"chunk-io-{uuid.uuid4().hex[:10]}"
    StoreLocation(f"s3://{bucket}", options).filesystem()[0].mkdir(bucket)
    return StoreLocation(f"s3://{bucket}/fast.zarr", options), StoreLocation(f"s3://{bucket}/public.zarr", options)


def stored_objects(where: StoreLocation) -> dict[str, bytes]:
    """Every object of the store (store-relative key -> bytes)."""
    filesystem, root = where.filesystem()
    root = root.rstrip("/")
    paths = filesystem.find(root)
    return {path[len(root) + 1:]: filesystem.cat_file(path) for path in sorted(paths)}


def create_arrays(where: StoreLocation) -> None:
    group = zarr.create_group(store=where.zarr_store(), zarr_format=3)
    for name, arguments in ARRAYS.items():
        group.create_array(name, **{"compressors": (ZstdCodec(level=3),), **arguments})


def public_array(where: StoreLocation, name: str) -> zarr.Array:
    return zarr.open_array(where.zarr_store(), path=name, mode="r+").with_config({"write_empty_chunks": True})


def test_chunk_writes_and_reads_are_what_public_zarr_writes_and_reads(two_stores):
    """Whole tiles, edge tiles, a plane of several chunks, a block equal to the fill value, on
    unsharded arrays (the fast path) and on arrays it declines (sharded, an extra codec)."""
    fast, public = two_stores
    for where in two_stores:
        create_arrays(where)
    assert {name for name in ARRAYS if chunk_codec(fast, name) is not None} == FAST
    rng = np.random.default_rng(1)
    writes = []  # (name, leading chunk coords, origin chunk coords (x, v), block)
    for name in ("label", "steps", "sharded", "checksummed"):
        dtype = np.dtype(ARRAYS[name]["dtype"])
        writes += [
            (name, (0, 0), (0, 0), rng.integers(-1, 11, (16, 16)).astype(dtype)),  # a whole chunk
            (name, (1, 0), (2, 1), rng.integers(-1, 11, (5, 5)).astype(dtype)),  # the corner edge chunk
            (name, (1, 0), (0, 0), rng.integers(-1, 11, (32, 21)).astype(dtype)),  # a plane of 2 x 2 chunks
            (name, (0, 0), (1, 0), np.full((16, 16), ARRAYS[name]["fill_value"], dtype=dtype)),  # all fill value
        ]
    writes += [("margin", (position, 1, 0), (0, 0), rng.integers(0, 40, (37, 21)).astype(np.int8))
               for position in (0, 6)]
    digests = {}  # each chunk is written once
    for name, leading, origin, block in writes:
        written = write_plane(fast, name, leading, block, origin=origin)
        chunk = ARRAYS[name]["chunks"][-2:]
        start = [o * n for o, n in zip(origin, chunk)]
        region = (*(slice(c, c + 1) for c in leading), *(slice(s, s + m) for s, m in zip(start, block.shape)))
        public_array(public, name)[region] = block.reshape((1,) * len(leading) + block.shape)
        assert (written is not None) == (name in FAST)
        digests.update(written or {})
    fast_objects, public_objects = stored_objects(fast), stored_objects(public)
    # The MD5 of each object written, as an object store's ETag gives it.
    assert {key: hashlib.md5(fast_objects[key]).hexdigest() for key in digests} == digests
    assert fast_objects.keys() == public_objects.keys()
    assert [key for key in fast_objects if fast_objects[key] != public_objects[key]] == []
    for name, leading, origin, block in writes:
        np.testing.assert_array_equal(read_plane(fast, name, leading, block.shape, origin=origin), block)
    for name in ARRAYS:
        np.testing.assert_array_equal(public_array(fast, name)[...], public_array(public, name)[...])
    # A plane that spans present and missing chunks reads the fill value where zarr does.
    full = public_array(public, "label")[0, 0]
    np.testing.assert_array_equal(read_plane(fast, "label", (0, 0), (37, 21)), full)
    assert stored_chunk_keys(fast, "label") == stored_chunk_keys(public, "label") == {
        "c/0/0/0/0", "c/0/0/1/0", "c/1/0/2/1", "c/1/0/0/0", "c/1/0/0/1", "c/1/0/1/0", "c/1/0/1/1"}


def test_tile_write_and_read_of_a_build_store(small_spec, two_stores):
    """write_tile / read_tile on the template a build writes: the bytes of zarr's slicing writes."""
    fast, public = two_stores
    plan = TilePlan.from_spec(small_spec)
    catalogues = {index: orbit_catalogue(small_spec.parameters_at(index), small_spec.settings)
                  for index in small_spec.parameter_indices()}
    contents = template_contents(small_spec, plan, catalogues)
    for where in two_stores:
        write_template(where, contents)
    rng = np.random.default_rng(2)
    for tile in plan.tiles[:3]:
        shape = (tile.x_stop - tile.x_start, tile.v_stop - tile.v_start)
        label, steps = rng.integers(-1, 11, shape).astype(np.int8), rng.integers(0, 99, shape).astype(np.int16)
        assert write_tile(fast, tile, label, steps) is not None
        for name, block in (("label", label), ("steps", steps)):
            public_array(public, name)[tile.region] = block.reshape((1,) * (len(tile.region) - 2) + shape)
        for got, expected in zip(read_tile(fast, tile), (label, steps)):
            np.testing.assert_array_equal(got, expected)
    fast_objects, public_objects = stored_objects(fast), stored_objects(public)
    assert fast_objects.keys() == public_objects.keys()
    assert [key for key in fast_objects if fast_objects[key] != public_objects[key]] == []


def test_template_is_what_public_zarr_creates(small_spec, two_stores):
    """write_template (zarr's metadata classes, whole files) against create_template (zarr.create_group,
    create_array, slicing writes): the same objects, the same returned metadata."""
    fast, public = two_stores
    plan = TilePlan.from_spec(small_spec)
    catalogues = {index: orbit_catalogue(small_spec.parameters_at(index), small_spec.settings)
                  for index in small_spec.parameter_indices()}
    contents = template_contents(small_spec, plan, catalogues)
    fast_members, public_members = write_template(fast, contents), create_template(public, contents)
    fast_objects, public_objects = stored_objects(fast), stored_objects(public)
    assert len(fast_objects) > 20 and "margin/zarr.json" in fast_objects
    assert fast_objects.keys() == public_objects.keys()
    assert [key for key in fast_objects if fast_objects[key] != public_objects[key]] == []
    assert fast_members == public_members and "label" in fast_members and "zarr.json" not in fast_members


def test_consolidation_is_what_zarr_consolidate_metadata_writes(small_spec, two_stores):
    """consolidate (from the arrays' documents, or the template's returned metadata on an object
    store) against consolidate_through_zarr: the same root document; the history line is appended."""
    fast, public = two_stores
    plan = TilePlan.from_spec(small_spec)
    catalogues = {index: orbit_catalogue(small_spec.parameters_at(index), small_spec.settings)
                  for index in small_spec.parameter_indices()}
    contents = template_contents(small_spec, plan, catalogues)
    members = {}
    for where in two_stores:
        members = write_template(where, contents)
    consolidate(fast, members=members if fast.remote else None)
    consolidate_through_zarr(public)
    assert stored_objects(fast)["zarr.json"] == stored_objects(public)["zarr.json"]
    consolidate(fast, history="a test line", members=members if fast.remote else None)
    assert read_root_attrs(fast)["history"].splitlines()[-1].endswith("a test line")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        assert zarr.open_group(fast.zarr_store(read_only=True), mode="r").attrs["history"] == read_root_attrs(fast)["history"]


def test_initialize_store_refuses_an_existing_group(small_spec, tmp_path):
    plan = TilePlan.from_spec(small_spec)
    catalogues = {index: orbit_catalogue(small_spec.parameters_at(index), small_spec.settings)
                  for index in small_spec.parameter_indices()}
    initialize_store(tmp_path / "a.zarr", small_spec, plan, catalogues)
    with pytest.raises(zarr.errors.ContainsGroupError):
        initialize_store(tmp_path / "a.zarr", small_spec, plan, catalogues)


def test_open_store_dataset_reads_consolidated_metadata_else_the_store_directly(small_store, tmp_path):
    """One open for every reader: consolidated metadata where present; without it (deleted), or
    with damaged consolidated metadata over intact arrays, the store is read directly; with
    ``missing_only`` the damage is raised instead."""
    dataset, consolidated = open_store_dataset(str(small_store))
    assert consolidated and "label" in dataset.data_vars
    assert open_store_dataset(str(small_store), consolidated=False)[1] is False
    stores = {}
    for name, edit in (("deleted", lambda root: root.pop("consolidated_metadata")),
                       ("damaged", lambda root: root["consolidated_metadata"]["metadata"]["label"].update(
                           data_type="not a type"))):
        stores[name] = tmp_path / f"{name}.zarr"
        shutil.copytree(small_store, stores[name])
        root = json.loads((stores[name] / "zarr.json").read_text())
        edit(root)
        (stores[name] / "zarr.json").write_text(json.dumps(root))
    for name in ("deleted", "damaged"):
        dataset, consolidated = open_store_dataset(str(stores[name]))
        assert not consolidated
        np.testing.assert_array_equal(dataset["label"].values, open_store_dataset(str(small_store))[0]["label"].values)
    assert open_store_dataset(str(stores["deleted"]), missing_only=True)[1] is False
    with pytest.raises(ValueError, match="not a type"):
        open_store_dataset(str(stores["damaged"]), missing_only=True)


def test_chunk_io_benchmark_runs_and_prints_every_job():
    """benchmarks/chunk_io.py (tiny settings) prints a row per job with both paths' times."""
    result = subprocess.run([sys.executable, "-m", "benchmarks.chunk_io", "--runs", "1", "--build-runs", "0",
                             "--tile", "128"], cwd=REPOSITORY, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    rows = [row for row in (line.split("|") for line in result.stdout.splitlines()) if len(row) > 3
            and row[2].strip() == "local"]
    assert [row[1].strip() for row in rows] == ["template", "tile write + read (label, steps)",
                                                "margin plane write (one orbit)", "re-hash row read (label, steps)",
                                                "consolidation"]
    assert all(float(row[3]) > 0 and float(row[4]) > 0 for row in rows)
