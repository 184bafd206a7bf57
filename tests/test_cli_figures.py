"""Every command that writes a figure says where it is and how big (issue 23, item 9), and publish --creator
says how an organisation is marked (item 5)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from basin_atlas.workflows.cli import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _printed_figures(output: str) -> dict[Path, str]:
    """``wrote /abs/path.png (43 KiB)`` lines -> {path: size text}."""
    return {Path(m[1]): m[2] for m in re.finditer(r"^wrote (/\S+\.png) \((\d+ (?:KiB|bytes))\)$", output, re.M)}


def _size_text(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 1024:.0f} KiB" if size >= 1024 else f"{size} bytes"


def _check(result, expected: list[Path]) -> None:
    assert result.exit_code == 0, result.output
    printed = _printed_figures(result.stdout)
    assert sorted(printed) == sorted(path.resolve() for path in expected), result.stdout
    for path in expected:
        assert path.read_bytes()[:8] == PNG_MAGIC  # a real image, written before its size was printed
        assert printed[path.resolve()] == _size_text(path)


def test_evaluate_and_plan_print_each_figure_with_its_size(small_store, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "evaluation"
    result = CliRunner().invoke(main, ["evaluate", str(small_store), "--trials", "2", "--noise", "0",
                                       "--methods", "nna", "--restitution", "0.8", "--out", str(out),
                                       "--no-progress"])
    _check(result, [out / "reliability_noise_0.png"])
    assert "table.csv (" not in result.stdout  # tables are named, only figures get a size

    figure = tmp_path / "timeline.png"
    result = CliRunner().invoke(main, ["plan", str(small_store), "--pattern", "P11", "--restitution", "0.8",
                                       "--out", str(figure)])
    _check(result, [figure])


def test_feasibility_prints_its_figure_once_with_its_size(tmp_path):
    pytest.importorskip("matplotlib")
    spec = tmp_path / "feasibility.toml"
    spec.write_text("[feasibility]\nfrequencies = 3\ndrops = 20\n", encoding="utf-8")
    out = tmp_path / "feasibility"
    result = CliRunner().invoke(main, ["feasibility", str(spec), "--out", str(out), "--no-progress"])
    _check(result, [out / "feasibility.png"])
    assert result.stdout.count("feasibility.png") == 1


def test_publish_help_says_how_an_organisation_is_marked():
    result = CliRunner().invoke(main, ["publish", "--help"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())  # click wraps the help text
    assert "(organisation) <e-mail>" in text and "https://ror.org/" in text and "(a person)" in text


def test_the_figure_printer_keeps_the_study_commands_help_light():
    """workflows.outputs imports click and the stdlib only: feasibility and stability --help load no numba."""
    code = ("import sys, basin_atlas.workflows.outputs, basin_atlas.workflows.feasibility, "
            "basin_atlas.workflows.stability\n"
            "print(sorted(m for m in ('numba', 'matplotlib', 'xarray', 'zarr') if m in sys.modules))\n")
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert output.returncode == 0, output.stderr
    assert output.stdout.strip() == "[]"
