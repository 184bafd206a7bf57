"""The head start of a fresh in-process build (pipeline.head_start): same tiles, same atlas, closed when not adopted."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from click.testing import CliRunner

from basin_atlas.pipeline import build, parse_spec, schedule, tasks
from basin_atlas.pipeline import head_start as head_start_module
from basin_atlas.pipeline.costs import longest_first, tile_inputs
from basin_atlas.pipeline.head_start import head_start
from basin_atlas.pipeline.plan import TilePlan
from basin_atlas.workflows.cli import main

from conftest import SMALL_SPEC, read_arrays

CERTIFIED_SPEC = SMALL_SPEC.replace('classification = "model"', 'classification = "certified"')


def test_its_limits_are_the_schedulers():
    assert head_start_module.HEAD_START_PER_THREAD == schedule.PREFETCH_PER_THREAD
    assert head_start_module.MAX_POINTS_PER_THREAD == schedule.IN_PROCESS_POINTS_PER_THREAD


def test_the_import_loads_neither_zarr_nor_the_driver():
    import subprocess

    code = ("import sys; import basin_atlas.pipeline.head_start; "
            "print(sorted(m for m in ('zarr', 'dask', 'basin_atlas.pipeline.driver', 'basin_atlas.pipeline.tasks') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("text", [SMALL_SPEC, CERTIFIED_SPEC], ids=["model", "certified"])
def test_it_starts_the_tiles_the_driver_would_prefetch_and_computes_what_a_task_computes(text, tmp_path):
    spec = parse_spec(text, source="test")
    head = head_start(spec, tmp_path / "a.zarr", workers=2)
    try:
        plan = TilePlan.from_spec(spec)
        expected = longest_first(spec, list(plan.tiles))[:schedule.PREFETCH_PER_THREAD * 2]
        assert list(head.futures) == [tile.tile_id for tile in expected]
        assert head.threads == 2
        for tile in expected:
            label, steps = head.futures[tile.tile_id].result()
            reference = tasks.simulate(*tile_inputs(spec, tile))
            np.testing.assert_array_equal(label, reference[0])
            np.testing.assert_array_equal(steps, reference[1])
    finally:
        head.close()


def test_none_where_the_build_would_not_be_a_fresh_in_process_one(small_store, small_spec, tmp_path):
    assert head_start(small_spec, small_store, workers=1) is None  # a resume: the template exists
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not an atlas", encoding="utf-8")
    assert head_start(small_spec, tmp_path / "other", workers=1) is None  # the driver refuses it
    (tmp_path / "empty").mkdir()
    empty = head_start(small_spec, tmp_path / "empty", workers=1)
    assert empty is not None
    empty.close()
    assert head_start(small_spec, "s3://bucket/atlas.zarr", workers=1) is None
    assert head_start(small_spec, tmp_path / "a.zarr", workers=1, executor="dask") is None
    assert head_start(small_spec, tmp_path / "a.zarr", workers=1, scheduler="tcp://127.0.0.1:8786") is None


@pytest.mark.parametrize("text", [SMALL_SPEC, CERTIFIED_SPEC], ids=["model", "certified"])
def test_an_adopted_head_start_writes_the_atlas_a_build_without_one_writes(text, tmp_path):
    spec = parse_spec(text, source="test")
    build(spec, tmp_path / "plain.zarr", workers=1, progress=False)
    head = head_start(spec, tmp_path / "ahead.zarr", workers=1)
    report = build(spec, tmp_path / "ahead.zarr", workers=1, progress=False, head_start=head)
    assert head.adopted and report.tiles_computed == len(TilePlan.from_spec(spec).tiles)
    plain, ahead = read_arrays(tmp_path / "plain.zarr"), read_arrays(tmp_path / "ahead.zarr")
    assert sorted(plain) == sorted(ahead) == ["label", "margin", "steps"]
    for name in plain:
        np.testing.assert_array_equal(plain[name], ahead[name])
    with pytest.raises(RuntimeError):  # the build closed the pool it adopted
        head.pool.submit(len, ())


def test_a_head_start_for_other_workers_is_closed_and_the_build_runs_as_without_it(small_spec, small_store, tmp_path):
    head = head_start(small_spec, tmp_path / "a.zarr", workers=1)
    build(small_spec, tmp_path / "a.zarr", workers=2, progress=False, head_start=head)
    assert not head.adopted
    with pytest.raises(RuntimeError):
        head.pool.submit(len, ())
    built, expected = read_arrays(tmp_path / "a.zarr"), read_arrays(small_store)
    for name in expected:
        np.testing.assert_array_equal(built[name], expected[name])


def record_head_starts(monkeypatch) -> list:
    """Make the CLI's head_start record every head start it makes in the returned list."""
    made = []

    def recorded(*arguments, **options):
        made.append(head_start(*arguments, **options))
        return made[-1]

    monkeypatch.setattr(head_start_module, "head_start", recorded)
    return made


def test_the_cli_build_adopts_it(small_store, tmp_path, monkeypatch):
    made = record_head_starts(monkeypatch)
    spec_file = tmp_path / "small.toml"
    spec_file.write_text(SMALL_SPEC, encoding="utf-8")
    result = CliRunner().invoke(main, ["build", str(spec_file), "--store", str(tmp_path / "a.zarr"),
                                       "--workers", "1", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert len(made) == 1 and made[0].adopted and len(made[0].futures) == 2
    built, expected = read_arrays(tmp_path / "a.zarr"), read_arrays(small_store)
    for name in expected:
        np.testing.assert_array_equal(built[name], expected[name])


def test_a_refused_build_closes_its_head_start_and_writes_nothing(tmp_path, monkeypatch):
    made = record_head_starts(monkeypatch)
    spec_file = tmp_path / "small.toml"
    spec_file.write_text(SMALL_SPEC, encoding="utf-8")
    result = CliRunner().invoke(main, ["build", str(spec_file), "--store", str(tmp_path / "a.zarr"), "--workers", "1",
                                       "--no-progress", "--max-store-size", "1KB"])
    assert result.exit_code == 1 and "Error:" in result.output
    assert len(made) == 1 and not made[0].adopted
    with pytest.raises(RuntimeError):
        made[0].pool.submit(len, ())
    assert not (tmp_path / "a.zarr").exists()
