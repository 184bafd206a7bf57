"""The build pipeline end to end: eager equals pipeline, bit-identical builds, resume, locks, verify."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr
from click.testing import CliRunner

from basin_atlas import kernels
from basin_atlas.kernels import ModelParameters, SimulationSettings, simulate_tile
from basin_atlas.kernels.labels import LABEL_CODES
from basin_atlas.pipeline import (
    BuilderLockedError,
    SpecMismatchError,
    StoreStateError,
    TilePlan,
    build,
    compute_tile_eagerly,
    parse_spec,
    slurm_cluster,
    verify_store,
)
from basin_atlas.pipeline.chunks import read_tile, write_tile
from basin_atlas.pipeline.cluster import compute_dask_environment
from basin_atlas.pipeline.ledger import Ledger
from basin_atlas.pipeline.locks import BuildLock
from basin_atlas.pipeline.store import LEDGER_NAME, LOCK_NAME, TILE_HASHES_NAME, UNDECODABLE
from basin_atlas.workflows.cli import main

from conftest import SMALL_SPEC, read_arrays

P11_CODE = LABEL_CODES["P11"]  # the orbit coordinate holds label codes

REPO = Path(__file__).resolve().parents[1]


def tile_hashes(store) -> dict:
    return json.loads((Path(store) / TILE_HASHES_NAME).read_text())


def assert_same_atlas(store_a, store_b) -> None:
    arrays_a, arrays_b = read_arrays(store_a), read_arrays(store_b)
    assert arrays_a.keys() == arrays_b.keys() and "label" in arrays_a
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
    assert tile_hashes(store_a)["tiles"] == tile_hashes(store_b)["tiles"]
    assert tile_hashes(store_a)["margin"] == tile_hashes(store_b)["margin"]


def test_pipeline_tile_equals_eager_tile(small_spec, small_store):
    plan = TilePlan.from_spec(small_spec)
    assert len(plan.tiles) == 8
    x, v = small_spec.x(), small_spec.v()
    for tile in plan.tiles:
        stored_label, stored_steps = read_tile(small_store, tile)
        params = ModelParameters(restitution=small_spec.axis_values("restitution")[tile.parameter_index[0]])
        label, steps = simulate_tile(x[tile.x_start:tile.x_stop], v[tile.v_start:tile.v_stop], params, 0.75,
                                     SimulationSettings())
        np.testing.assert_array_equal(stored_label, label)
        np.testing.assert_array_equal(stored_steps, steps)
        eager_label, eager_steps = compute_tile_eagerly(small_spec, tile)
        np.testing.assert_array_equal(stored_label, eager_label)
        np.testing.assert_array_equal(stored_steps, eager_steps)


@pytest.mark.slow
def test_one_worker_two_workers_and_dask_processes_are_bit_identical(small_spec, small_store, tmp_path, dask_processes):
    two = tmp_path / "two.zarr"
    build(small_spec, two, workers=2, progress=False)
    assert_same_atlas(small_store, two)
    remote = tmp_path / "remote.zarr"
    report = build(small_spec, remote, scheduler=dask_processes, progress=False)
    assert report.tiles_computed == 8
    assert_same_atlas(small_store, remote)


def test_open_zarr_gives_the_2d_basin(small_spec, small_store):
    ds = xr.open_zarr(small_store)
    assert ds.label.dims == ("restitution", "apex_height", "impact_acceleration", "stroke", "chaos_acceleration",
                             "phase", "x", "v")
    basin = ds.label.sel(phase=0.75, restitution=0.8).squeeze()
    assert basin.dims == ("x", "v") and basin.shape == (32, 32) and basin.dtype == np.int8
    label, _ = simulate_tile(small_spec.x(), small_spec.v(), ModelParameters(restitution=0.8), 0.75, SimulationSettings())
    np.testing.assert_array_equal(basin.values, label)
    assert ds.label.attrs["flag_values"] == list(range(-1, 11))
    assert ds.label.attrs["flag_meanings"].split()[:3] == ["outside", "unresolved", "p11"]
    assert ds.x.attrs["units"] == "m" and ds.v.attrs["units"] == "m s-1"
    # the orbit coordinate: int8 label codes, named by CF flags (no zarr string extension)
    assert ds.orbit.dtype == np.int8 and list(ds.orbit.values) == list(ds.orbit_code.values)
    assert ds.orbit.attrs["flag_meanings"].split() == ["P11", "P12A", "P12B", "P13A", "P13B", "P13C", "P21"]
    assert ds.attrs["spec_hash"] == small_spec.spec_hash
    assert parse_spec(ds.attrs["spec_toml"]) == small_spec
    for key in ("title", "summary", "history", "source", "license", "references", "Conventions", "date_created"):
        assert ds.attrs[key], key
    # Catalogue: P11's apex is h1 and its fixed point is stable, in both restitution slices.
    np.testing.assert_allclose(ds.orbit_apex_height.sel(orbit=P11_CODE, impact=0).squeeze(), [0.1, 0.1])
    assert ds.orbit_stable.sel(orbit=P11_CODE).squeeze().values.tolist() == [1, 1]
    # The stored margin is the kernel's margin of the stored labels.
    from basin_atlas.kernels import basin_margin, membership_table

    margin = ds.margin.sel(orbit=P11_CODE, phase=0.75, restitution=0.8).squeeze().values
    np.testing.assert_array_equal(margin, basin_margin(label, membership_table((1,)), 127))
    assert "consolidated_metadata" in json.loads((small_store / "zarr.json").read_text())


def test_sweep_over_restitution_has_correct_slices(small_spec, small_store):
    ds = xr.open_zarr(small_store)
    assert ds.restitution.values.tolist() == [0.75, 0.8]
    slices = []
    for restitution in (0.75, 0.8):
        expected, _ = simulate_tile(small_spec.x(), small_spec.v(), ModelParameters(restitution=restitution), 0.75,
                                    SimulationSettings())
        stored = ds.label.sel(restitution=restitution).squeeze().values
        np.testing.assert_array_equal(stored, expected)
        slices.append(stored)
    assert (slices[0] != slices[1]).any()  # the two slices really are different atlases


@pytest.mark.slow
def test_sigkill_mid_build_then_resume_equals_uninterrupted(tmp_path):
    spec_text = SMALL_SPEC.replace("n = 32", "n = 48").replace("x = 16\nv = 16", "x = 8\nv = 8")
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(spec_text)
    spec = parse_spec(spec_text)
    total = len(TilePlan.from_spec(spec).tiles)
    assert total == 72
    reference = tmp_path / "reference.zarr"
    build(spec, reference, workers=2, progress=False)

    killed = tmp_path / "killed.zarr"
    command = [sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()",
               "build", str(spec_path), "--store", str(killed), "--workers", "1", "--no-progress"]
    process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ledger = killed / LEDGER_NAME
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if ledger.exists() and ledger.read_text().count('"event": "tile"') >= 10:
            break
        time.sleep(0.005)
    assert process.poll() is None, "the build ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done_before = len(Ledger(ledger).tiles())
    assert 10 <= done_before < total
    assert not (killed / TILE_HASHES_NAME).exists()
    # A writer killed mid-chunk leaves <key>.<uuid>.partial; the resume must clear it.
    stray = killed / "label" / "c" / "0" / "0" / "0" / "0" / "0" / "0" / "0" / "0.1234abcd.partial"
    stray.parent.mkdir(parents=True, exist_ok=True)
    stray.write_bytes(b"half a chunk")

    report = build(spec, killed, workers=2, progress=False)  # the SIGKILLed builder's lock is not stale
    assert report.tiles_resumed == done_before and report.tiles_computed == total - done_before
    assert not stray.exists()
    assert_same_atlas(reference, killed)
    assert verify_store(killed).ok
    history = zarr.open_group(str(killed), mode="r").attrs["history"].splitlines()
    assert [("created" in h, "resumed" in h, "finalized" in h) for h in history] == [
        (True, False, False), (False, True, False), (False, False, True)], history


def test_resume_with_a_changed_spec_is_refused(small_store, tmp_path):
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    changed = parse_spec(SMALL_SPEC.replace("[0.75, 0.8]", "[0.7, 0.8]"))
    with pytest.raises(SpecMismatchError, match="never overwritten") as error:
        build(changed, store, workers=1, progress=False)
    assert '-"model.restitution" = [0.75, 0.8]' in str(error.value)
    assert '+"model.restitution" = [0.7, 0.8]' in str(error.value)


def test_resume_by_other_kernels_is_refused(small_spec, small_store, tmp_path):
    """An atlas comes from one kernel version: a store started by other kernels is not resumed."""
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    group = zarr.open_group(str(store), mode="r+", use_consolidated=False)
    assert group.attrs["kernels_fingerprint"] == kernels.kernels_fingerprint()
    group.attrs["kernels_fingerprint"] = "0123456789abcdef"
    with pytest.raises(StoreStateError, match="built by kernels with fingerprint '0123456789abcdef'"):
        build(small_spec, store, workers=1, progress=False)


def test_a_worker_with_other_kernels_writes_nothing(small_spec, tmp_path):
    from basin_atlas.pipeline.costs import tile_inputs
    from basin_atlas.pipeline.tasks import tile_task

    tile = TilePlan.from_spec(small_spec).tiles[0]
    with pytest.raises(StoreStateError, match="worker kernels fingerprint"):
        tile_task(str(tmp_path / "absent.zarr"), tile, tile_inputs(small_spec, tile), "0123456789abcdef")
    assert not (tmp_path / "absent.zarr").exists()


def test_same_spec_with_other_cluster_settings_resumes(small_store, tmp_path):
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    respec = parse_spec(SMALL_SPEC + "\n[cluster]\nworkers = 2\nretries = 5\n")
    report = build(respec, store, progress=False)
    assert (report.tiles_resumed, report.tiles_computed) == (8, 0)


def test_a_second_concurrent_builder_is_refused(small_spec, small_store, tmp_path):
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    with BuildLock(store / LOCK_NAME):
        with pytest.raises(BuilderLockedError, match=f"pid {os.getpid()}"):
            build(small_spec, store, workers=1, progress=False)
    # Once the holder is gone the lock file left behind is no obstacle.
    assert build(small_spec, store, workers=1, progress=False).tiles_resumed == 8


def test_a_path_that_is_not_an_atlas_is_refused(small_spec, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(StoreStateError, match="not an atlas"):
        build(small_spec, tmp_path, workers=1, progress=False)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_verify_names_altered_corrupted_and_missing_tiles(small_spec, small_store, tmp_path):
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    assert verify_store(store).ok
    tiles = TilePlan.from_spec(small_spec).tiles
    label, steps = read_tile(store, tiles[1])
    write_tile(store, tiles[1], np.where(label == 1, 2, label).astype(np.int8), steps)  # valid chunk, other data
    corrupted = store / "steps" / tiles[2].chunk_key
    corrupted.write_bytes(b"\x00garbage" + corrupted.read_bytes()[8:])
    (store / "label" / tiles[5].chunk_key).unlink()
    report = verify_store(store)
    assert not report.ok
    assert report.missing == (tiles[5].tile_id,)
    assert report.altered[tiles[1].tile_id] == "hash differs"
    assert report.altered[tiles[2].tile_id].startswith(UNDECODABLE)
    assert set(report.altered) == {tiles[1].tile_id, tiles[2].tile_id}

    result = CliRunner().invoke(main, ["verify", str(store)])
    assert result.exit_code == 1
    assert f"MISSING tile {tiles[5].tile_id}" in result.output
    assert f"ALTERED tile {tiles[1].tile_id}: hash differs" in result.output


def test_rebuild_recomputes_a_deleted_chunk_instead_of_reading_fill_values(small_spec, small_store, tmp_path):
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    tile = TilePlan.from_spec(small_spec).tiles[3]
    (store / "steps" / tile.chunk_key).unlink()
    report = build(small_spec, store, workers=1, progress=False)
    total = len(TilePlan.from_spec(small_spec).tiles)
    # The deleted tile was ledgered as done but computed again: it is not counted as resumed.
    assert (report.tiles_computed, report.tiles_resumed) == (1, total - 1)
    assert_same_atlas(small_store, store)


def test_cli_resume_after_a_deleted_chunk_reports_what_was_recomputed(small_spec, small_store, tmp_path):
    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SMALL_SPEC)
    plan = TilePlan.from_spec(small_spec)
    for tile in plan.tiles[2:4]:
        (store / "label" / tile.chunk_key).unlink()
    result = CliRunner().invoke(main, ["build", str(spec_path), "--store", str(store), "--workers", "1"])
    assert result.exit_code == 0, result.output
    total = len(plan.tiles)
    assert f"(2 computed, {total - 2} resumed)" in result.output
    assert_same_atlas(small_store, store)


def test_cli_build_info_plot(tmp_path):
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SMALL_SPEC)
    store = tmp_path / "cli.zarr"
    runner = CliRunner()
    result = runner.invoke(main, ["build", str(spec_path), "--store", str(store), "--workers", "2", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "8 tiles (8 computed, 0 resumed)" in result.output
    result = runner.invoke(main, ["build", str(spec_path), "--store", str(store), "--workers", "1", "--no-progress"])
    assert "8 tiles (0 computed, 8 resumed)" in result.output

    result = runner.invoke(main, ["info", str(store)])
    assert result.exit_code == 0, result.output
    assert "completeness: 8/8 tiles (100.0%), finalized" in result.output
    assert "restitution [1]: 0.75, 0.8" in result.output
    label = zarr.open_array(str(store), path="label")[...]
    p11 = np.mean(label == 1)
    assert f"P11        {p11:.4f}" in result.output

    out = tmp_path / "basins.png"
    result = runner.invoke(main, ["plot", str(store), "--out", str(out), "--restitution", "0.8", "--layout", "panels"])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 10_000
    result = runner.invoke(main, ["plot", str(store), "--out", str(out), "--overwrite"])
    assert result.exit_code == 1 and "restitution must be given: the atlas holds 2 values, [0.75, 0.8]" in result.output
    result = runner.invoke(main, ["plot", str(store), "--out", str(out), "--restitution", "0.8"])
    assert result.exit_code == 1 and "exists; pass --overwrite" in result.output  # never replaced unasked
    result = runner.invoke(main, ["plot", str(store), "--out", str(out), "--overwrite", "--restitution", str(0.7 + 0.1)])
    assert result.exit_code == 0, result.output  # 0.7999999999999999 selects 0.8: the one selection rule

    bad_spec = tmp_path / "bad.toml"
    bad_spec.write_text("[model]\nrestitution = 1.5\n")
    result = runner.invoke(main, ["build", str(bad_spec), "--store", str(tmp_path / "bad.zarr")])
    assert result.exit_code == 1
    assert "[model] restitution = 1.5 is invalid: expected a finite number in (0.0, 1.0)" in result.output


def test_slurm_cluster_renders_a_job_script():
    spec = parse_spec(SMALL_SPEC + """
[cluster]
kind = "slurm"
[cluster.slurm]
queue = "short"
account = "juggling"
cores = 4
memory = "8GB"
walltime = "00:30:00"
job_extra_directives = ["--exclusive"]
""")
    assert spec.spec_hash == parse_spec(SMALL_SPEC).spec_hash  # execution settings are not the atlas
    with slurm_cluster(spec.cluster.slurm) as cluster:
        script = cluster.job_script()
    assert script.startswith("#!/usr/bin/env bash")
    for line in ("#SBATCH -p short", "#SBATCH -A juggling", "#SBATCH -n 1", "#SBATCH --cpus-per-task=4",
                 "#SBATCH -t 00:30:00", "#SBATCH --exclusive", "export NUMBA_NUM_THREADS=1",
                 *(f"export {name}={value}" for name, value in compute_dask_environment().items())):
        assert line in script, line
    assert "--memory-limit 7.45GiB" in script and "--nthreads 4" in script


def test_kept_labels_give_a_slice_only_when_every_tile_of_it_is_kept(small_spec, small_store):
    """An in-process build's margin task takes its slice's labels from the tile tasks (``tasks.KeptLabels``):
    exactly the stored labels, once; a slice with a tile not kept (an earlier run's) gives None, and is read."""
    from basin_atlas.pipeline.tasks import KeptLabels

    plan = TilePlan.from_spec(small_spec)
    shape = (small_spec.grid_x.n, small_spec.grid_v.n)
    first, second = plan.slices()
    stored = read_arrays(small_store)["label"]
    kept = KeptLabels()
    for tile in plan.tiles:
        in_second = (tile.parameter_index, tile.phase_index) == (second.parameter_index, second.phase_index)
        if not (in_second and tile == plan.tiles[-1]):  # the second slice misses its last tile
            kept.keep(tile, compute_tile_eagerly(small_spec, tile)[0])
    np.testing.assert_array_equal(kept.take(first, shape), stored[first.region].reshape(shape))
    assert kept.take(first, shape) is None  # taken once: the slice's margin is computed once
    assert kept.take(second, shape) is None
