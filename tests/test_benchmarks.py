"""Smoke tests: every benchmark script runs (tiny settings) and prints its table of numbers."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import REPOSITORY


def _run_benchmark(name: str, *arguments: str) -> str:
    result = subprocess.run([sys.executable, "-m", f"benchmarks.{name}", *arguments], cwd=REPOSITORY,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return result.stdout


def _numbers_in_rows(output: str, row_start: str) -> list[float]:
    rows = [line for line in output.splitlines() if line.startswith(row_start)]
    assert rows, f"no row starting with {row_start!r} in:\n{output}"
    return [float(text.replace(",", "")) for text in re.findall(r"\d[\d,]*\.?\d*", rows[0].split("|", 2)[2])]


def test_kernels_benchmark():
    output = _run_benchmark("kernels", "--n", "48", "--repeats", "1")
    assert _numbers_in_rows(output, "| grid points / s / core (tile kernel")[0] > 0
    assert _numbers_in_rows(output, "| mean deciding impact")[0] > 1


def test_query_benchmark():
    output = _run_benchmark("query", "--states", "20000", "--repeats", "1", "--calls", "200")
    for method in ("nna", "waa", "ca", "ra", "margin"):
        assert _numbers_in_rows(output, f"| {method} |")[0] > 0


def test_planning_benchmark(tmp_path):
    from basin_atlas.pipeline import build, parse_spec

    store = tmp_path / "unswept.zarr"  # the benchmark plans on an atlas with one slice
    build(parse_spec("[grid]\nx = { n = 48 }\nv = { n = 48 }\n[tiles]\nx = 48\nv = 48\n"), store, workers=1,
          progress=False)
    output = _run_benchmark("planning", "--store", str(store), "--repeats", "1")
    assert _numbers_in_rows(output, "| Table 3.1 evaluation")[0] > 0


def test_startup_benchmark(small_store):
    output = _run_benchmark("startup", "--store", str(small_store), "--repeats", "1")
    for row in ("| basin-atlas --help", "| basin-atlas info STORE", "| import + open + classify_one",
                "| basin-atlas build (64 x 64 atlas)"):
        assert 0 < _numbers_in_rows(output, row)[0] < 120


@pytest.mark.slow
def test_pipeline_benchmark():
    output = _run_benchmark("pipeline", "--runs", "1", "--large-runs", "0")
    assert _numbers_in_rows(output, "| 512 x 512 | `pipeline.build()` end to end")[0] > 0


def test_metrics_benchmark():
    output = _run_benchmark("metrics", "--slices", "2", "--n", "64", "--repeats", "1")
    for row in ("| atlas_metrics", "| write_metrics", "| basin-atlas metrics"):
        assert _numbers_in_rows(output, row)[0] > 0


def test_thesis_benchmark():
    output = _run_benchmark("thesis", "--frequencies", "3", "--drops", "40", "--steps", "50", "--repeats", "1")
    assert _numbers_in_rows(output, "| feasibility sweep")[0] > 0
    assert _numbers_in_rows(output, "| continuation branch")[0] > 0
    assert _numbers_in_rows(output, "| problems in the sweep")[0] == 0


def test_query_ab_benchmark():
    # Against HEAD itself (present in any clone): the two versions must answer alike, ratios > 0.
    output = _run_benchmark("query_ab", "--baseline", "HEAD", "--states", "20000", "--calls", "200", "--repeats", "1")
    batch, scalar = _numbers_in_rows(output, "| ratio current / baseline")[:2]
    assert batch > 0 and scalar > 0


def test_certified_benchmark():
    output = _run_benchmark("certified", "--n", "24", "--repeats", "1")
    assert "speed-up certified / model" in output
    model, certified = _numbers_in_rows(output, "| model |"), _numbers_in_rows(output, "| certified |")
    assert model[0] > 0 and certified[2] < model[2]  # certified decides at earlier impacts


@pytest.mark.slow
def test_publish_benchmark():
    output = _run_benchmark("publish", "--n", "48", "--runs", "1", "--states", "20000")
    assert _numbers_in_rows(output, "| publish() without figures")[0] > 0
    assert _numbers_in_rows(output, "| ratio HTTP / directory")[0] > 0
    assert _numbers_in_rows(output, "| HTTP requests for one slice (label + margin), publication")[0] == 2


def test_object_store_benchmark():
    output = _run_benchmark("object_store", "--n", "64", "--tile", "32", "--runs", "1")
    assert _numbers_in_rows(output, "| local directory")[0] > 0
    assert _numbers_in_rows(output, "| s3:// (moto")[0] > 0
