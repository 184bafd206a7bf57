"""Builds into object storage against a real S3-protocol server (moto) on 127.0.0.1.

The server is moto's standalone server in a thread of the test process, on a free port. Dask
workers are real ``dask worker`` processes, each started in its own empty directory with no AWS
variables in its environment: all they get is the store's URL and its storage options, in the task.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from basin_atlas import BasinAtlasError
from basin_atlas.atlas.stores import (
    MANIFEST_NAME,
    PUBLICATION_ZARR_NAME,
    StoreLocation,
    ignoring_build_files,
    is_publication_location,
)
from basin_atlas.pipeline import BuilderLockedError, TilePlan, build, parse_spec, verify_store
from basin_atlas.pipeline.ledger import SegmentLedger
from basin_atlas.pipeline.locks import ObjectLock
from basin_atlas.pipeline.store import TILE_HASHES_NAME, check_worker_sees_store
from basin_atlas.workflows.cli import main

from conftest import SMALL_SPEC, read_arrays

pytest.importorskip("s3fs")
pytest.importorskip("moto.server")

REPO = Path(__file__).resolve().parents[1]
CREDENTIALS = {"key": "testing", "secret": "testing"}


def options(endpoint: str) -> dict:
    return {**CREDENTIALS, "endpoint_url": endpoint}


@pytest.fixture
def bucket(s3_endpoint) -> str:
    """A fresh, empty bucket; returns its name."""
    name = f"atlas-{uuid.uuid4().hex[:10]}"
    filesystem, _ = StoreLocation(f"s3://{name}", options(s3_endpoint)).filesystem()
    filesystem.mkdir(name)
    return name


def s3_arrays(url: str, endpoint: str) -> dict[str, np.ndarray]:
    group = zarr.open_group(StoreLocation(url, options(endpoint)).zarr_store(read_only=True), mode="r")
    with ignoring_build_files():
        return {name: np.asarray(group[name][...]) for name in ("label", "steps", "margin") if name in group}


def s3_manifest(url: str, endpoint: str) -> dict:
    filesystem, root = StoreLocation(url, options(endpoint)).filesystem()
    return json.loads(filesystem.cat_file(f"{root}/{TILE_HASHES_NAME}"))


def assert_same_as_local(url: str, endpoint: str, local: Path) -> None:
    remote, reference = s3_arrays(url, endpoint), read_arrays(local)
    assert remote.keys() == reference.keys() and "label" in remote
    for name in remote:
        np.testing.assert_array_equal(remote[name], reference[name], err_msg=name)
    local_manifest = json.loads((local / TILE_HASHES_NAME).read_text())
    assert s3_manifest(url, endpoint)["tiles"] == local_manifest["tiles"]
    assert s3_manifest(url, endpoint)["margin"] == local_manifest["margin"]


@pytest.fixture(scope="module")
def url_only_workers(tmp_path_factory):
    """A real dask scheduler and two ``dask worker`` processes, each in its own directory, no AWS variables."""
    from distributed import Client

    base = tmp_path_factory.mktemp("s3-dask")
    scheduler_file = base / "scheduler.json"
    env = {key: value for key, value in os.environ.items() if not key.startswith("AWS_")}
    env["NUMBA_NUM_THREADS"] = "1"
    processes = [subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
         "--scheduler-file", str(scheduler_file), "--no-dashboard"],
        env=env, cwd=base, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists():
            if time.monotonic() > deadline or processes[0].poll() is not None:
                pytest.fail("the dask scheduler did not start")
            time.sleep(0.1)
        for number in range(2):
            home = base / f"worker-{number}"
            home.mkdir()
            processes.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(scheduler_file),
                 "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(home)],
                env=env, cwd=home, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(scheduler_file=str(scheduler_file), timeout=60, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
            yield client.scheduler.address
    finally:
        for process in reversed(processes):
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


def test_s3_build_equals_local_build_and_verify_catches_tampering(small_spec, small_store, s3_endpoint, bucket):
    url = f"s3://{bucket}/atlas.zarr"
    report = build(small_spec, url, workers=2, progress=False, storage_options=options(s3_endpoint))
    assert report.tiles_computed == 8 and report.store == url
    assert_same_as_local(url, s3_endpoint, small_store)
    # Everything resume needs is in the store: the ledger segments, and no lock left behind.
    filesystem, _ = StoreLocation(url, options(s3_endpoint)).filesystem()
    names = {path.rsplit("/", 1)[-1] for path in filesystem.ls(f"{bucket}/atlas.zarr", refresh=True)}
    assert {"zarr.json", TILE_HASHES_NAME, "build-ledger", "label", "steps"} <= names and "build.lock" not in names
    assert verify_store(url, storage_options=options(s3_endpoint)).ok

    # Tamper with one chunk object: same size, other bytes.
    tile = TilePlan.from_spec(small_spec).tiles[3]
    key = f"{bucket}/atlas.zarr/label/{tile.chunk_key}"
    filesystem.pipe_file(key, filesystem.cat_file(key)[::-1])
    cli = CliRunner().invoke(main, ["verify", url, *(f"--storage-option={k}={v}" for k, v in options(s3_endpoint).items())])
    assert cli.exit_code == 1 and f"ALTERED tile {tile.tile_id}" in cli.output


def test_a_second_builder_is_refused_and_break_lock_takes_over(small_spec, s3_endpoint, bucket):
    url = f"s3://{bucket}/atlas.zarr"
    location = StoreLocation(url, options(s3_endpoint))
    holder = ObjectLock(location, lease_seconds=3).acquire()
    try:
        with pytest.raises(BuilderLockedError, match=r"another builder holds the lock .*pid \d+ on host .*--break-lock"):
            build(small_spec, url, workers=1, progress=False, storage_options=options(s3_endpoint))
        assert not location.filesystem()[0].exists(f"{bucket}/atlas.zarr/zarr.json")
        # Only one of two lock contenders wins the conditional create.
        with pytest.raises(BuilderLockedError):
            ObjectLock(location).acquire()
        # An explicit takeover: the old holder learns at its next renewal (a conditional PUT) that it lost.
        taker = ObjectLock(location, break_lock=True, lease_seconds=3).acquire()
        deadline = time.monotonic() + 10
        while holder.lost is None and time.monotonic() < deadline:
            time.sleep(0.1)
        with pytest.raises(BuilderLockedError, match="taken over"):
            holder.check()
        ledger = SegmentLedger(location)
        ledger.lock = holder
        with pytest.raises(BuilderLockedError, match="taken over"):
            ledger.append({"event": "template", "spec_hash": "x"})  # flushed at once: refused, nothing written
        assert ledger.object_names() == []
        taker.release()
    finally:
        holder.release()  # does not delete a lock it lost
    assert not location.filesystem()[0].exists(f"{bucket}/atlas.zarr/build.lock")


def test_a_publication_on_object_storage_is_refused_by_verify_store_as_one(small_store, s3_endpoint, bucket):
    """A publication URL is told apart from a build store by the local rule, and verify_store names it."""
    filesystem, _ = StoreLocation(f"s3://{bucket}", options(s3_endpoint)).filesystem()
    root_metadata = (small_store / "zarr.json").read_bytes()
    filesystem.pipe_file(f"{bucket}/copied/{PUBLICATION_ZARR_NAME}/zarr.json", root_metadata)
    filesystem.pipe_file(f"{bucket}/manifested/{MANIFEST_NAME}", b"")
    filesystem.pipe_file(f"{bucket}/store/zarr.json", root_metadata)
    filesystem.pipe_file(f"{bucket}/store/{MANIFEST_NAME}", b"")  # a root zarr.json makes it a store
    found = {name: is_publication_location(f"s3://{bucket}/{name}", options(s3_endpoint))
             for name in ("copied", "manifested", "store", "absent")}
    assert found == {"copied": True, "manifested": True, "store": False, "absent": False}
    for name in ("copied", "manifested"):
        with pytest.raises(BasinAtlasError, match=rf"'s3://{bucket}/{name}' is a publication directory .*verify_publication"):
            verify_store(f"s3://{bucket}/{name}", storage_options=options(s3_endpoint))


def test_object_store_problems_are_one_quick_line(s3_endpoint, bucket, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for key in [key for key in os.environ if key.startswith("AWS_")]:
        monkeypatch.delenv(key)
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
    monkeypatch.setenv("AWS_ENDPOINT_URL", s3_endpoint)  # the standard variable, no --storage-option
    runner = CliRunner()
    result = runner.invoke(main, ["build", "reference", "--store", "s3://no-such-bucket/a.zarr", "--no-progress"])
    assert result.exit_code == 1
    assert result.output.strip().count("\n") == 0 and "bucket 'no-such-bucket' does not exist" in result.output
    assert not (tmp_path / "s3:").exists() and not list(tmp_path.iterdir())  # no local directory named 's3:'

    # An unreachable endpoint (a closed port): one line within seconds, not a hanging retry loop.
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        closed = probe.getsockname()[1]
    started = time.monotonic()
    result = runner.invoke(main, ["build", "reference", "--store", f"s3://{bucket}/a.zarr", "--no-progress",
                                  f"--storage-option=endpoint_url=http://127.0.0.1:{closed}"])
    assert time.monotonic() - started < 30
    assert result.exit_code == 1 and "cannot reach the endpoint" in result.output, result.output
    assert result.output.strip().count("\n") == 0
    bad = runner.invoke(main, ["build", "reference", "--store", f"s3://{bucket}/a.zarr", "--storage-option=novalue"])
    assert bad.exit_code == 1 and "is not key=value" in bad.output
    # A prefix holding objects that basin-atlas did not write is never written into.
    filesystem, _ = StoreLocation(f"s3://{bucket}", options(s3_endpoint)).filesystem()
    filesystem.pipe_file(f"{bucket}/foreign.zarr/zarr.json", b"{}")
    foreign = runner.invoke(main, ["build", "reference", "--store", f"s3://{bucket}/foreign.zarr", "--no-progress"])
    assert foreign.exit_code == 1 and "did not write" in foreign.output, foreign.output
    assert filesystem.ls(f"{bucket}/foreign.zarr", refresh=True) == [f"{bucket}/foreign.zarr/zarr.json"]


def test_a_local_store_path_is_made_absolute_and_a_blind_worker_names_path_and_host(tmp_path, monkeypatch):
    import socket

    monkeypatch.chdir(tmp_path)
    assert StoreLocation.of("relative/atlas.zarr").url == str(tmp_path / "relative" / "atlas.zarr")
    assert StoreLocation.of("file://" + str(tmp_path / "a.zarr")).url == str(tmp_path / "a.zarr")
    assert "secret" not in repr(StoreLocation("s3://b/a", {"secret": "hunter2"})).replace("'secret'", "")
    with pytest.raises(ValueError, match=rf"worker on host {socket.gethostname()!r} cannot see the store "
                                         rf"'{tmp_path}/missing.zarr'"):
        check_worker_sees_store(StoreLocation.of("missing.zarr"))


@pytest.mark.slow
def test_s3_build_on_url_only_workers_then_sigkill_and_resume(small_spec, small_store, s3_endpoint, bucket,
                                                              url_only_workers, tmp_path):
    url = f"s3://{bucket}/atlas.zarr"
    report = build(small_spec, url, scheduler=url_only_workers, progress=False, storage_options=options(s3_endpoint))
    assert report.tiles_computed == 8
    assert_same_as_local(url, s3_endpoint, small_store)

    # A driver killed with SIGKILL mid-build leaves its lock; the resume breaks it explicitly.
    # Big enough tiles that the build outlasts the ledger's first segment (written every 2 s) by far:
    # the kill must land mid-build however fast the kernels and the driver become.
    spec_text = SMALL_SPEC.replace("n = 32", "n = 1536").replace("x = 16\nv = 16", "x = 192\nv = 192")
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(spec_text)
    spec = parse_spec(spec_text)
    total = len(TilePlan.from_spec(spec).tiles)
    reference = tmp_path / "reference.zarr"
    build(spec, reference, workers=2, progress=False)
    killed = f"s3://{bucket}/killed.zarr"
    storage = [f"--storage-option={key}={value}" for key, value in options(s3_endpoint).items()]
    env = {key: value for key, value in os.environ.items() if not key.startswith("AWS_")}
    env["BASIN_ATLAS_LOCK_LEASE_S"] = "600"
    process = subprocess.Popen(
        [sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "build", str(spec_path),
         "--store", killed, "--scheduler", url_only_workers, "--no-progress", *storage],
        cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    location = StoreLocation(killed, options(s3_endpoint))
    deadline = time.monotonic() + 180
    done_before = 0
    while time.monotonic() < deadline and process.poll() is None:
        done_before = SegmentLedger(location).state(TilePlan.from_spec(spec)).done_count
        if done_before >= 10:
            break
        time.sleep(0.05)
    assert process.poll() is None, "the build ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done_before = SegmentLedger(location).state(TilePlan.from_spec(spec)).done_count
    assert 10 <= done_before < total
    with pytest.raises(BuilderLockedError, match="--break-lock"):
        build(spec, killed, scheduler=url_only_workers, progress=False, storage_options=options(s3_endpoint))
    resumed = build(spec, killed, scheduler=url_only_workers, progress=False, storage_options=options(s3_endpoint),
                    break_lock=True)
    assert resumed.tiles_resumed == done_before and resumed.tiles_computed == total - done_before
    assert_same_as_local(killed, s3_endpoint, reference)
    assert verify_store(killed, storage_options=options(s3_endpoint)).ok


def test_s3_finalize_checks_tiles_by_etag_and_recomputes_an_object_changed_under_it(small_spec, small_store, s3_endpoint,
                                                                                   bucket, monkeypatch):
    """Finalize lists the chunk objects' ETags against the MD5s the tile tasks recorded, instead of
    a GET per chunk; an object replaced after its task (another valid chunk) is read, found altered
    and computed again."""
    from basin_atlas.pipeline import tasks as build_tasks

    url = f"s3://{bucket}/etag.zarr"
    plan = TilePlan.from_spec(small_spec)
    changed = plan.tiles[2]
    rehashed = []
    original_task, original_rehash = build_tasks.tile_task, build_tasks.rehash_task

    def replace_after_write(store, tile, *arguments, **keywords):
        result = original_task(store, tile, *arguments, **keywords)
        if tile == changed and not rehashed and not getattr(replace_after_write, "done", False):
            replace_after_write.done = True
            filesystem, root = store.filesystem()
            other = plan.tiles[5]  # a valid chunk of another tile: decodes fine, other values
            filesystem.pipe_file(f"{root}/label/{tile.chunk_key}", filesystem.cat_file(f"{root}/label/{other.chunk_key}"))
        return result

    def counting_rehash(store, tiles):
        rehashed.extend(tile.tile_id for tile in tiles)
        return original_rehash(store, tiles)

    monkeypatch.setattr(build_tasks, "tile_task", replace_after_write)
    monkeypatch.setattr(build_tasks, "rehash_task", counting_rehash)
    report = build(small_spec, url, workers=2, progress=False, storage_options=options(s3_endpoint))
    assert rehashed == [changed.tile_id]  # only the changed tile was read back
    assert report.tiles_computed == len(plan.tiles) + 1
    assert_same_as_local(url, s3_endpoint, small_store)
    assert verify_store(url, storage_options=options(s3_endpoint)).ok


def test_s3_consolidated_metadata_is_what_zarr_writes(small_spec, s3_endpoint, bucket):
    """Finalize writes an object store's consolidated root from the template it wrote (one GET, one
    PUT); zarr's own consolidation of the same store writes the same bytes."""
    import warnings

    url = f"s3://{bucket}/consolidated.zarr"
    build(small_spec, url, workers=1, progress=False, storage_options=options(s3_endpoint))
    filesystem, root = StoreLocation(url, options(s3_endpoint)).filesystem()
    ours = filesystem.cat_file(f"{root}/zarr.json")
    with ignoring_build_files(), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        zarr.consolidate_metadata(StoreLocation(url, options(s3_endpoint)).zarr_store(), zarr_format=3)
    assert filesystem.cat_file(f"{root}/zarr.json") == ours
    assert "finalized" in json.loads(ours)["attributes"]["history"].splitlines()[-1]


def test_verify_checks_an_object_store_s_metadata_and_coordinates(small_spec, s3_endpoint, bucket):
    """verify's metadata checks cover object stores too: a deleted coordinate chunk, an edited data type."""
    url = f"s3://{bucket}/metadata.zarr"
    build(small_spec, url, workers=1, progress=False, storage_options=options(s3_endpoint))
    filesystem, root = StoreLocation(url, options(s3_endpoint)).filesystem()
    assert verify_store(url, storage_options=options(s3_endpoint)).ok
    chunk = filesystem.cat_file(f"{root}/x/c/0")
    filesystem.rm_file(f"{root}/x/c/0")
    problems = verify_store(url, storage_options=options(s3_endpoint)).problems
    assert any("'x' coordinate" in problem for problem in problems), problems
    filesystem.pipe_file(f"{root}/x/c/0", chunk)
    metadata = json.loads(filesystem.cat_file(f"{root}/steps/zarr.json"))
    filesystem.pipe_file(f"{root}/steps/zarr.json", json.dumps({**metadata, "data_type": "int32"}).encode())
    problems = verify_store(url, storage_options=options(s3_endpoint)).problems
    assert any("steps/zarr.json has data type int32" in problem for problem in problems), problems
    filesystem.pipe_file(f"{root}/steps/zarr.json", b'{"node_type": "array", "zarr_format": 3')  # truncated
    problems = verify_store(url, storage_options=options(s3_endpoint)).problems
    assert list(problems) == [f"{url}/steps/zarr.json is not valid JSON: re-publish the atlas from an intact source"]


def test_obstore_is_used_only_where_the_options_translate(monkeypatch):
    """The obstore fast path takes only options whose meaning is certain; anything else keeps s3fs."""
    pytest.importorskip("obstore")
    for name in ("AWS_REGION", "AWS_DEFAULT_REGION", "AWS_PROFILE", "AWS_ENDPOINT_URL", "AWS_ENDPOINT_URL_S3"):
        monkeypatch.delenv(name, raising=False)
    base = {"key": "k", "secret": "s"}
    assert StoreLocation("s3://b/a.zarr", {**base, "endpoint_url": "http://127.0.0.1:9"}).object_store() is not None
    assert StoreLocation("s3://b/a.zarr", {**base, "client_kwargs": {"region_name": "eu-west-1"}}).object_store() is not None
    assert StoreLocation("s3://b/a.zarr", base).object_store() is None  # AWS, region unknown: s3fs finds it
    assert StoreLocation("s3://b/a.zarr", {**base, "endpoint_url": "http://h:9", "requester_pays": True}).object_store() is None
    assert StoreLocation("gs://b/a.zarr", base).object_store() is None
    monkeypatch.setenv("AWS_PROFILE", "research")
    assert StoreLocation("s3://b/b.zarr", {"endpoint_url": "http://127.0.0.1:9"}).object_store() is None


def test_s3_build_without_obstore_goes_through_s3fs_alike(small_spec, small_store, s3_endpoint, bucket, monkeypatch):
    """Where obstore is absent or the options do not translate, every object goes through s3fs: the same
    atlas, tiles still checked by ETag, and verify (which decodes every tile through s3fs) passes."""
    from basin_atlas.pipeline import tasks as build_tasks

    monkeypatch.setattr(StoreLocation, "object_store", lambda self: None)
    rehashed = []
    original_rehash = build_tasks.rehash_task
    monkeypatch.setattr(build_tasks, "rehash_task", lambda store, tiles: rehashed.extend(tiles) or original_rehash(store, tiles))
    url = f"s3://{bucket}/s3fs.zarr"
    report = build(small_spec, url, workers=2, progress=False, storage_options=options(s3_endpoint))
    assert report.tiles_computed == len(TilePlan.from_spec(small_spec).tiles) and rehashed == []
    assert_same_as_local(url, s3_endpoint, small_store)
    assert verify_store(url, storage_options=options(s3_endpoint)).ok
