"""The driver's bookkeeping at 10^5 tiles, without computing a tile: planning, ledger replay, resume, memory."""

from __future__ import annotations

import json
import time
import tracemalloc

import numpy as np
import pytest

from basin_atlas.pipeline import TilePlan, build, parse_spec, verify_store
from basin_atlas.pipeline.costs import longest_first
from basin_atlas.pipeline.estimate import PlanTooLargeError, estimate_build
from basin_atlas.pipeline.ledger import Ledger, LedgerState

from conftest import SMALL_SPEC

#: restitution x apex_height x impact_acceleration x 8 phases at 1024^2 in 64^2 tiles: 100,352 tiles.
SWEEP_SPEC = """
[switch]
phase = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
[grid]
x = { n = 1024 }
v = { n = 1024 }
[tiles]
x = 64
v = 64
[sweep]
"model.restitution" = [0.7, 0.72, 0.74, 0.76, 0.78, 0.8, 0.82]
"stabilizing.apex_height" = [0.08, 0.09, 0.1, 0.11, 0.12, 0.13, 0.14]
"stabilizing.impact_acceleration" = [-4.905]
"""
LIMIT_S = 5.0


def seconds(function):
    started = time.perf_counter()
    result = function()
    return time.perf_counter() - started, result


def write_ledger(path, spec, tiles) -> None:
    with open(path, "w", encoding="utf-8") as handle:
        handle.write(json.dumps({"event": "template", "spec_hash": spec.spec_hash}) + "\n")
        for number, tile in enumerate(tiles):
            digest = f"{number:064x}"
            handle.write(json.dumps({"event": "tile", "tile": tile.tile_id, "hash": digest,
                                     "counts": [number % 7] * 12}, sort_keys=True) + "\n")


def test_planning_replay_and_resume_of_1e5_tiles_each_take_under_5_s(tmp_path):
    plan_s, (spec, plan) = seconds(lambda: (lambda s: (s, TilePlan.from_spec(s)))(parse_spec(SWEEP_SPEC)))
    assert len(plan.tiles) == 7 * 7 * 8 * 16 * 16 == 100_352
    finished = plan.tiles[::3] + plan.tiles[1::3]  # two thirds done, not in plan order
    ledger_path = tmp_path / "build-ledger.jsonl"
    write_ledger(ledger_path, spec, finished)
    replay_s, state = seconds(lambda: Ledger(ledger_path).state(plan))
    assert state.done_count == len(finished) and state.template_hash == spec.spec_hash
    assert state.hash_of(plan.tiles[3].tile_id) == f"{1:064x}"
    resume_s, pending = seconds(lambda: longest_first(spec, state.pending()))
    assert {tile.tile_id for tile in pending} == {tile.tile_id for tile in plan.tiles[2::3]}
    assert max(plan_s, replay_s, resume_s) < LIMIT_S, \
        f"planning {plan_s:.2f} s, replay {replay_s:.2f} s, resume {resume_s:.2f} s"
    dry_s, estimate = seconds(lambda: estimate_build(spec, calibrate=False, plan=plan))
    assert estimate.tiles == 100_352 and estimate.grid_points == 49 * 8 * 1024**2 and dry_s < LIMIT_S


def test_ledger_state_memory_is_flat_in_finished_tiles():
    spec = parse_spec(SWEEP_SPEC.replace("n = 1024", "n = 256"))
    plan = TilePlan.from_spec(spec)

    def peak_after(finished: int) -> int:
        tracemalloc.start()
        state = LedgerState(plan)
        for number, tile in enumerate(plan.tiles[:finished]):
            state.add({"event": "tile", "tile": tile.tile_id, "hash": f"{number:064x}", "counts": [1] * 12})
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert state.done_count == finished
        return peak

    few, all_of_them = peak_after(100), peak_after(len(plan.tiles))
    assert len(plan.tiles) == 6272
    assert all_of_them < few * 1.05 + 64 * 1024, (few, all_of_them)


def test_the_driver_runs_without_the_kernels(tmp_path):
    """``simulate=`` replaces the kernels: the driver, ledger, finalize and verify are measured alone."""
    spec = parse_spec(SMALL_SPEC)

    def constant(x, v, parameters, phase, settings):
        return np.full((len(x), len(v)), 3, dtype=np.int8), np.full((len(x), len(v)), 7, dtype=np.int16)

    report = build(spec, tmp_path / "stub.zarr", workers=2, progress=False, simulate=constant)
    assert report.tiles_computed == 8 and report.label_fractions["P12B"] == 1.0  # code 3 everywhere
    assert verify_store(tmp_path / "stub.zarr").ok


def test_a_plan_over_the_limits_is_refused_unless_confirmed(tmp_path):
    spec = parse_spec(SWEEP_SPEC)
    with pytest.raises(PlanTooLargeError, match=r"store size is up to .* over the limit max_store_size=1.0 GB"):
        build(spec, tmp_path / "big.zarr", max_store_size="1GB", progress=False)
    with pytest.raises(PlanTooLargeError, match="driver memory"):
        build(spec, tmp_path / "big.zarr", max_memory="1MB", progress=False)
    assert not (tmp_path / "big.zarr").exists()


def test_object_store_ledger_replays_1e5_tiles_and_compacts(monkeypatch):
    """The segment ledger (object stores) on fsspec's memory filesystem: replay at 10^5 tiles, compaction."""
    from basin_atlas.pipeline import ledger as ledger_module
    from basin_atlas.pipeline.ledger import SegmentLedger

    spec = parse_spec(SWEEP_SPEC)
    plan = TilePlan.from_spec(spec)
    url = f"memory://scale-{time.time_ns()}/atlas.zarr"
    writer = SegmentLedger(url)
    writer.append({"event": "template", "spec_hash": spec.spec_hash})
    monkeypatch.setattr(ledger_module, "SEGMENT_SECONDS", 1e9)  # batches by count only: 2000 records a segment
    for number, tile in enumerate(plan.tiles[:90_000]):
        writer.append({"event": "tile", "tile": tile.tile_id, "hash": f"{number:064x}", "counts": [1] * 12})
    writer.close()
    assert len(writer.object_names()) == 1 + 45
    replay_s, state = seconds(lambda: SegmentLedger(url).state(plan))
    assert state.done_count == 90_000 and state.template_hash == spec.spec_hash and replay_s < LIMIT_S
    assert state.hash_of(plan.tiles[7].tile_id) == f"{7:064x}"

    small = parse_spec(SMALL_SPEC)
    small_plan, small_url = TilePlan.from_spec(small), f"memory://compact-{time.time_ns()}/atlas.zarr"
    writer = SegmentLedger(small_url)
    writer.append({"event": "template", "spec_hash": small.spec_hash})
    for tile in small_plan.tiles:
        writer.append({"event": "tile", "tile": tile.tile_id, "hash": "0" * 64, "counts": [1] * 12})
        writer.flush()
    SegmentLedger(small_url).compact()
    assert SegmentLedger(small_url).object_names() == ["checkpoint-000000008.jsonl"]
    after = SegmentLedger(small_url)
    assert after.state(small_plan).done_count == 8
    after.append({"event": "invalid", "tile": small_plan.tiles[5].tile_id})  # written at once: not a tile record
    again = SegmentLedger(small_url).state(small_plan)
    assert again.done_count == 7 and not again.done[5]
    assert SegmentLedger(small_url).object_names() == ["000000009.jsonl", "checkpoint-000000008.jsonl"]


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from basin_atlas.workflows.cli import main

    monkeypatch.chdir(tmp_path)
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SMALL_SPEC + '[cluster]\nkind = "slurm"\n[cluster.slurm]\nqueue = "short"\ncores = 2\n'
                         'memory = "4GB"\n')
    result = CliRunner().invoke(main, ["build", str(spec_path), "--store", "s3://bucket/atlas.zarr", "--dry-run"])
    assert result.exit_code == 0, result.output
    assert "tiles: 8" in result.output and "grid points: 2048" in result.output
    assert "store size: at most 20.5 kB" in result.output  # 2048 points x (1 + 2 + 7 orbits) bytes
    assert "core-hours (a window of calibration tile" in result.output
    assert "#SBATCH -p short" in result.output
    assert sorted(path.name for path in tmp_path.iterdir()) == ["spec.toml"]  # no 's3:' directory, nothing
    refused = CliRunner().invoke(main, ["build", str(spec_path), "--store", "local.zarr", "--dry-run",
                                        "--max-store-size", "10kB", "--json"])
    assert refused.exit_code == 0 and json.loads(refused.stdout)["refused"].startswith("the plan's store size")
    assert not (tmp_path / "local.zarr").exists()
