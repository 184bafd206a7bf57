"""The build's fixed costs: the template without xarray, the in-process pool, checks overlapped with the last tiles."""

from __future__ import annotations

import datetime
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from basin_atlas import BasinAtlasError
from basin_atlas.kernels import orbit_catalogue
from basin_atlas.pipeline import TilePlan, build, parse_spec, schedule, tasks
from basin_atlas.pipeline import chunks as store_chunks
from basin_atlas.pipeline import metadata as store_metadata
from basin_atlas.pipeline import store as atlas_store
from basin_atlas.pipeline.errors import TaskFailedError
from basin_atlas.pipeline.finalize import Digests, NoProgressBar, check_tiles_and_margin
from basin_atlas.pipeline.initialize import initialize_atomically
from basin_atlas.pipeline.inprocess import InProcessAsCompleted, InProcessClient
from basin_atlas.pipeline.ledger import Ledger
from basin_atlas.pipeline.run import BuildRun
from test_pipeline import assert_same_atlas

from conftest import SMALL_SPEC

CREATED = datetime.datetime(2026, 1, 2, 3, 4, 5, tzinfo=datetime.UTC)


def _xarray_template(store: Path, spec, plan, catalogues) -> None:
    """The template as the pipeline wrote it before: an xarray Dataset with dask placeholders, ``to_zarr``."""
    import dask.array
    import xarray as xr
    from zarr.codecs import ZstdCodec

    from basin_atlas.atlas import schema

    coords = spec.coordinates()
    attrs = schema.global_attributes(title=spec.title, spec_toml=spec.to_toml(), spec_hash=spec.spec_hash,
                                     classification=spec.settings.classification, created=CREATED)
    catalogue = schema.catalogue_variables(catalogues, plan.shape[:5])
    shape = tuple(len(coords[dim]) for dim in schema.DIMS)
    data = {
        "label": xr.Variable(schema.DIMS, dask.array.zeros(shape, dtype=np.int8, chunks=plan.chunks), schema.LABEL_ATTRS),
        "steps": xr.Variable(schema.DIMS, dask.array.zeros(shape, dtype=np.int16, chunks=plan.chunks), schema.STEPS_ATTRS),
        **{name: xr.Variable(dims, values, attributes) for name, (dims, values, attributes) in catalogue.items()},
    }
    coordinates = {dim: xr.Variable((dim,), np.asarray(coords[dim], dtype=np.float64), schema.COORDINATE_ATTRS[dim])
                   for dim in schema.DIMS}
    coordinates["orbit"] = xr.Variable(("orbit",), np.array(schema.ORBIT_CODES, dtype=np.int8), schema.ORBIT_ATTRS)
    compressors = (ZstdCodec(level=3),)
    encoding = {"label": {"chunks": plan.chunks, "compressors": compressors, "fill_value": schema.LABEL_FILL},
                "steps": {"chunks": plan.chunks, "compressors": compressors, "fill_value": schema.STEPS_FILL},
                # CF: no _FillValue on coordinate variables (xarray would otherwise record NaN for floats).
                **{dim: {"_FillValue": None} for dim in (*schema.DIMS, "orbit")}}
    xr.Dataset(data, coords=coordinates, attrs=attrs).to_zarr(
        str(store), mode="w-", compute=False, zarr_format=3, consolidated=False, write_empty_chunks=True,
        encoding=encoding)


def _files(store: Path) -> dict[str, bytes]:
    return {str(path.relative_to(store)): path.read_bytes() for path in sorted(store.rglob("*")) if path.is_file()}


@pytest.mark.parametrize("path", ["direct", "zarr-api"])
def test_template_is_byte_for_byte_what_xarray_wrote(path, small_spec, tmp_path, monkeypatch):
    """The template equals xarray's ``to_zarr`` of the same dataset, file by file: written from
    zarr's metadata classes in the driver's thread ("direct"), and through zarr's public API
    (the fallback, "zarr-api")."""
    from basin_atlas.atlas import schema

    direct = store_metadata.encode_template
    calls = []
    monkeypatch.setattr(store_metadata, "encode_template",
                        lambda *a: calls.append(a) or (direct(*a) if path == "direct" else None))

    global_attributes = schema.global_attributes
    monkeypatch.setattr(store_metadata, "global_attributes", lambda **kw: global_attributes(**kw, created=CREATED))
    plan = TilePlan.from_spec(small_spec)
    catalogues = {index: orbit_catalogue(small_spec.parameters_at(index), small_spec.settings)
                  for index in small_spec.parameter_indices()}
    ours, theirs = tmp_path / "ours.zarr", tmp_path / "xarray.zarr"
    store_metadata.initialize_store(ours, small_spec, plan, catalogues, margin=False)
    _xarray_template(theirs, small_spec, plan, catalogues)
    ours_files, their_files = _files(ours), _files(theirs)
    assert len(their_files) > 20 and "orbit_apex_height/zarr.json" in their_files
    assert ours_files.keys() == their_files.keys()
    for name in their_files:
        assert ours_files[name] == their_files[name], name
    assert calls and (path == "zarr-api" or direct(*calls[0]) is not None)  # the direct path really ran
    with pytest.raises(Exception, match="exists|contains"):  # mode="w-": never overwritten
        store_metadata.initialize_store(ours, small_spec, plan, catalogues)


def test_the_rule_for_the_in_process_pool(monkeypatch):
    small = parse_spec(SMALL_SPEC)
    plan = TilePlan.from_spec(small)  # 2 x 32 x 32 points
    assert schedule.runs_in_process(small, plan, workers=1)  # the rule takes no store: directories and object stores alike
    assert not schedule.runs_in_process(small, plan, workers=1, scheduler="tcp://127.0.0.1:8786")
    assert not schedule.runs_in_process(parse_spec(SMALL_SPEC + "[cluster]\nkind = 'slurm'\n"), plan)
    assert not schedule.runs_in_process(parse_spec(SMALL_SPEC + "[cluster]\nscheduler = 'tcp://h:1'\n"), plan)
    assert not schedule.runs_in_process(small, plan, workers=1, executor="dask")  # asked for: always dask
    with pytest.raises(BasinAtlasError, match=r"executor='threads' is not one of \('auto', 'dask'\)"):
        schedule.runs_in_process(small, plan, workers=1, executor="threads")
    monkeypatch.setattr(schedule, "IN_PROCESS_POINTS_PER_THREAD", 1024)  # per thread: 2048 points need 2
    assert not schedule.runs_in_process(small, plan, workers=1)
    assert schedule.runs_in_process(small, plan, workers=2)
    large = parse_spec("[grid]\nx = { n = 4096 }\nv = { n = 4096 }\n")
    monkeypatch.undo()
    assert not schedule.runs_in_process(large, TilePlan.from_spec(large), workers=2)
    assert schedule.runs_in_process(large, TilePlan.from_spec(large), workers=4)


def test_local_cluster_and_in_process_pool_build_the_same_atlas(small_spec, small_store, tmp_path, monkeypatch):
    """Above the size rule a build starts a LocalCluster (on its own thread, beside the template): same atlas."""
    started = []
    dask_client = schedule.dask_client

    def recording_dask_client(*args, **kwargs):
        started.append(threading.current_thread().name)
        return dask_client(*args, **kwargs)

    monkeypatch.setattr(schedule, "IN_PROCESS_POINTS_PER_THREAD", 0)
    monkeypatch.setattr(schedule, "dask_client", recording_dask_client)
    store = tmp_path / "local-cluster.zarr"
    report = build(small_spec, store, workers=2, progress=False)
    assert started == ["basin-atlas-cluster"]
    assert (report.tiles_computed, report.tiles_resumed) == (8, 0)
    assert_same_atlas(small_store, store)


def test_a_cluster_that_cannot_start_is_one_clear_error(small_spec, tmp_path):
    with pytest.raises(BasinAtlasError, match="scheduler='not a scheduler'"):
        build(small_spec, tmp_path / "atlas.zarr", scheduler="not a scheduler", progress=False)


def test_in_process_pool_retries_like_dask_then_gives_up():
    attempts = []

    def flaky(fail_times):
        attempts.append(fail_times)
        if len(attempts) <= fail_times:
            raise OSError("transient")
        return len(attempts)

    with InProcessClient(2) as client:
        assert client.submit(flaky, 2, retries=2).result() == 3
        attempts.clear()
        with pytest.raises(OSError, match="transient"):
            client.submit(flaky, 5, retries=2).result()
        assert len(attempts) == 3
        first, second = client.submit(pow, 2, 3), client.submit(pow, 2, 4)
        assert first.key != second.key
        assert sorted(future.result() for future in InProcessAsCompleted([first, second])) == [8, 16]


def test_a_failing_task_cancels_the_rest(small_spec, tmp_path):
    ran = []

    def task(number):
        ran.append(number)
        if number == 1:
            raise RuntimeError("tile 1 failed")
        return number

    calls = ((task, (number,), lambda result: None) for number in range(50))
    with InProcessClient(1) as client, pytest.raises(TaskFailedError, match="tile 1 failed"):
        schedule.run_tasks(client, calls, window=4, retries=0)
    assert len(ran) < 10  # the window, not all 50


class _RecordingClient(InProcessClient):
    """A one-thread pool that records when each task is submitted and when it finishes, in order."""

    def __init__(self):
        super().__init__(1)
        self.events: list[tuple[str, str, str]] = []

    def submit(self, function, *args, **kwargs):
        name = self._describe(function, args)
        self.events.append(("submit", *name))

        def recorded(*call_args):
            result = function(*call_args)
            self.events.append(("done", *name))
            return result

        recorded.__name__ = function.__name__
        return super().submit(recorded, *args, **kwargs)

    @staticmethod
    def _describe(function, args) -> tuple[str, str]:
        if function is tasks.tile_task:
            return "tile", args[1].tile_id
        if function is tasks.margin_task:
            return "margin", args[1].slice_id
        return "rehash", ",".join(tile.tile_id for tile in args[1])


def test_margin_and_rehash_start_beside_the_last_tiles(small_spec, tmp_path):
    """A slice's margin is submitted as soon as its tiles are done, while tiles of the other slice still run."""
    store = tmp_path / "atlas.zarr"
    plan = TilePlan.from_spec(small_spec)
    assert initialize_atomically(small_spec, plan, store)
    ledger = Ledger(store / atlas_store.LEDGER_NAME)
    state = ledger.state(plan)
    client = _RecordingClient()
    append = ledger.append

    def recorded_append(record):  # the driver's own order: results are ledgered on its thread
        client.events.append(("ledgered", record["event"], record.get("tile", "")))
        append(record)

    ledger.append = recorded_append
    digests = Digests()
    hashes, margin_hashes = digests.tiles, digests.margin
    run = BuildRun(spec=small_spec, plan=plan, location=atlas_store.location(store), ledger=ledger, state=state,
                   client=client, window=2, retries=0)
    with client:
        bad = check_tiles_and_margin(run, list(plan.tiles), list(plan.tiles), digests, NoProgressBar())
    ledger.close()
    assert bad == {}
    events = client.events
    tiles_done = [index for index, event in enumerate(events) if event[:2] == ("ledgered", "tile")]
    margins = [index for index, event in enumerate(events) if event[:2] == ("submit", "margin")]
    rehashes = [index for index, event in enumerate(events) if event[:2] == ("submit", "rehash")]
    assert len(tiles_done) == 8 and len(margins) == 2 and len(rehashes) == 4
    assert margins[0] < tiles_done[-1], events  # the first slice's margin is under way before the last tile is in
    assert set(hashes) == {tile.tile_id for tile in plan.tiles}
    ledgered = ledger.tiles()
    assert all(hashes[tile_id] == record["hash"] for tile_id, record in ledgered.items())
    assert sorted(margin_hashes) == sorted(f"{orbit}/{s.slice_id}" for s in plan.slices()
                                           for orbit in ("P11", "P12A", "P12B", "P13A", "P13B", "P13C", "P21"))


def test_a_fresh_build_imports_no_distributed_xarray_or_tqdm(tmp_path):
    """A small local build: no LocalCluster, no xarray template, no progress bar module (a fresh interpreter)."""
    import subprocess
    import sys

    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SMALL_SPEC)
    code = (
        "import sys\n"
        "from basin_atlas.pipeline import build, load_spec\n"
        f"build(load_spec({str(spec_path)!r}), {str(tmp_path / 'a.zarr')!r}, workers=2, progress=False)\n"
        "print(sorted(m for m in ('distributed', 'xarray', 'dask', 'pandas', 'tqdm') if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


@pytest.mark.slow
def test_a_second_build_loads_every_kernel_from_numba_s_cache(tmp_path):
    """numba's on-disk cache stays warm: a build in a fresh interpreter compiles nothing the first one compiled."""
    import subprocess
    import sys

    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SMALL_SPEC)
    environment = {**os.environ, "NUMBA_DEBUG_CACHE": "1"}
    outputs = []
    for run in range(2):
        command = [sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "build", str(spec_path),
                   "--store", str(tmp_path / f"run-{run}.zarr"), "--no-progress"]
        result = subprocess.run(command, capture_output=True, text=True, timeout=600, env=environment, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        outputs.append(result.stdout + result.stderr)
    loaded = outputs[1].count("[cache] data loaded")
    assert loaded >= 4, outputs[1]  # the tile kernel, the catalogue's map, the margin kernel, ...
    assert "[cache] data saved" not in outputs[1], outputs[1]


def test_the_kernels_fingerprint_is_memoized_by_the_exact_sources(tmp_path):
    import shutil

    from basin_atlas.kernels import fingerprint

    source = Path(fingerprint.__file__).parent
    for name in fingerprint.FINGERPRINT_MODULES:
        shutil.copy(source / name, tmp_path / name)
    expected = fingerprint.code_fingerprint(tmp_path)
    assert fingerprint.memoized_fingerprint(tmp_path) == expected == fingerprint.kernels_fingerprint()
    memos = list((tmp_path / "__pycache__").glob("fingerprint.*.txt"))
    assert len(memos) == 1 and memos[0].read_text() == expected
    assert fingerprint.memoized_fingerprint(tmp_path) == expected  # read back from the memo
    with open(tmp_path / "params.py", "a") as handle:
        handle.write("\n# a comment: a new memo, the same fingerprint\n")
    assert fingerprint.memoized_fingerprint(tmp_path) == expected
    assert len(list((tmp_path / "__pycache__").glob("fingerprint.*.txt"))) == 2
    with open(tmp_path / "params.py", "a") as handle:
        handle.write("CHANGED = 1\n")
    assert fingerprint.memoized_fingerprint(tmp_path) != expected
    memos[0].write_text("not a fingerprint")  # a damaged memo is recomputed, never trusted
    (tmp_path / "params.py").write_bytes((source / "params.py").read_bytes())
    assert fingerprint.memoized_fingerprint(tmp_path) == expected


def test_a_build_never_becomes_the_default_dask_scheduler(small_spec, tmp_path):
    """A library build must not hijack dask's default scheduler: a later ``.compute()`` would go to its closed client."""
    from distributed import default_client

    build(small_spec, tmp_path / "dask.zarr", workers=1, progress=False, executor="dask")
    with pytest.raises(ValueError, match="No clients found"):
        default_client()


EDGE_SPEC = """
title = "edge tiles"
[grid]
x = { n = 37 }
v = { n = 21 }
[tiles]
x = 16
v = 16
"""


def _chunk_files(store: Path) -> dict[str, bytes]:
    return {key: data for key, data in _files(store).items() if key.split("/")[0] in ("label", "steps", "margin")
            and "/c/" in f"/{key}"}


@pytest.mark.parametrize("text", [SMALL_SPEC, EDGE_SPEC], ids=["whole-tiles", "edge-tiles"])
def test_direct_chunk_io_writes_exactly_the_bytes_zarr_writes(text, tmp_path, monkeypatch):
    """Tiles and margins are encoded in the task's thread (pipeline.chunks.ChunkCodec), not through
    zarr's I/O loop: every chunk file must be byte for byte what zarr writes, edge chunks (padded
    with the fill value) included, and read back to the same values."""
    spec = parse_spec(text)
    build(spec, tmp_path / "direct.zarr", workers=1, progress=False)
    with monkeypatch.context() as patched:
        patched.setattr(store_chunks, "chunk_codec", lambda store, name: None)  # every chunk through zarr
        build(spec, tmp_path / "zarr.zarr", workers=1, progress=False)
    direct, through_zarr = _chunk_files(tmp_path / "direct.zarr"), _chunk_files(tmp_path / "zarr.zarr")
    assert sorted(direct) == sorted(through_zarr) and any(key.startswith("margin/") for key in direct)
    assert [key for key in direct if direct[key] != through_zarr[key]] == []
    assert_same_atlas(tmp_path / "direct.zarr", tmp_path / "zarr.zarr")
    plan = TilePlan.from_spec(spec)
    tile = plan.tiles[-1]  # an edge tile
    label, steps = store_chunks.read_tile(tmp_path / "direct.zarr", tile)
    with monkeypatch.context() as patched:
        patched.setattr(store_chunks, "chunk_codec", lambda store, name: None)
        expected = store_chunks.read_tile(tmp_path / "direct.zarr", tile)
    np.testing.assert_array_equal(label, expected[0])
    np.testing.assert_array_equal(steps, expected[1])


def test_chunk_codec_declines_what_it_does_not_encode_exactly(small_store):
    """Any codec chain but the template's own (bytes + zstd), or chunks over more than the grid axes, goes through zarr."""
    import json

    metadata = json.loads((small_store / "label" / "zarr.json").read_text())
    assert store_chunks.ChunkCodec.from_metadata("label", metadata) is not None
    sharded = {**metadata, "codecs": [{"name": "sharding_indexed", "configuration": {}}]}
    checksummed = {**metadata, "codecs": [*metadata["codecs"], {"name": "crc32c"}]}
    big_endian = {**metadata, "codecs": [{"name": "bytes", "configuration": {"endian": "big"}}, metadata["codecs"][1]]}
    wide = {**metadata, "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [2, 1, 1, 1, 1, 1, 16, 16]}}}
    floats = {**metadata, "data_type": "float64"}
    for declined in (sharded, checksummed, big_endian, wide, floats, {}):
        assert store_chunks.ChunkCodec.from_metadata("label", declined) is None


def test_a_damaged_chunk_found_at_finalize_is_computed_again(small_spec, tmp_path, monkeypatch):
    """A tile chunk that no longer decodes when finalize re-hashes it is recomputed, not a failed build."""
    plan = TilePlan.from_spec(small_spec)
    damaged = plan.tiles[1]
    original = tasks.tile_task

    def damage_after_write(store, tile, *arguments, **options):
        result = original(store, tile, *arguments, **options)
        if tile == damaged and not getattr(damage_after_write, "done", False):
            damage_after_write.done = True
            path = Path(store.url) / "label" / damaged.chunk_key
            path.write_bytes(path.read_bytes()[:7])  # truncated: zstd cannot decode it
        return result

    monkeypatch.setattr(tasks, "tile_task", damage_after_write)
    report = build(small_spec, tmp_path / "a.zarr", workers=1, progress=False)
    assert report.tiles_computed == len(plan.tiles) + 1
    from basin_atlas.pipeline import verify_store

    assert verify_store(tmp_path / "a.zarr").ok


def test_consolidated_metadata_is_byte_for_byte_what_zarr_writes(small_store, tmp_path):
    """The directory store's consolidation (assembled from the arrays' own zarr.json) equals zarr's."""
    import shutil
    import warnings

    import zarr

    ours, theirs = tmp_path / "ours.zarr", tmp_path / "theirs.zarr"
    for copy in (ours, theirs):
        shutil.copytree(small_store, copy)
    store_metadata.consolidate(ours)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        zarr.consolidate_metadata(str(theirs), zarr_format=3)
    assert (ours / "zarr.json").read_bytes() == (theirs / "zarr.json").read_bytes()
    store_metadata.consolidate(ours, history="a test line")
    assert "a test line" in store_metadata.read_root_attrs(ours)["history"].splitlines()[-1]
    assert zarr.open_group(str(ours), mode="r").attrs["history"] == store_metadata.read_root_attrs(ours)["history"]
