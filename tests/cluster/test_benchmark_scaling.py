"""Smoke test of benchmarks/scaling.py: it runs (tiny grid) and prints an efficiency per mode."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import REPOSITORY


@pytest.mark.slow
def test_scaling_benchmark():
    result = subprocess.run([sys.executable, "-m", "benchmarks.scaling", "--n", "256", "--runs", "1"],
                            cwd=REPOSITORY, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    for row in ("| bare kernels on k processes (the baseline) |", "| threads (`workers=k`, the build's executor) |",
                "| `dask worker` processes, the README's settings |",
                "| `dask worker` processes, distributed's default settings |"):
        line, = (line for line in result.stdout.splitlines() if line.startswith(row))
        efficiency = float(re.findall(r"([\d.]+)%", line)[-1])
        assert 10 < efficiency < 200
