"""basin-atlas export: one slice as netCDF, npz or a C header whose look-ups match classify_one."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner

import basin_atlas
from basin_atlas.atlas.export import export_slice
from basin_atlas.workflows.cli import main

METHODS = {"nna": 0, "ra": 3}
ORBITS = ("P11", "P12A", "P13", "P21")


def _states(atlas_slice, count, seed=3):
    """Random states over the grid and a little beyond, some exactly on grid points, a few NaN."""
    rng = np.random.default_rng(seed)
    x0, dx, v0, dv = atlas_slice.grid
    nx, nv = atlas_slice.labels.shape
    x = rng.uniform(x0 - 2 * dx, x0 + (nx + 1) * dx, count)
    v = rng.uniform(v0 - 2 * dv, v0 + (nv + 1) * dv, count)
    on_grid = rng.random(count) < 0.1
    x[on_grid] = x0 + dx * rng.integers(0, nx, on_grid.sum())
    v[on_grid] = v0 + dv * rng.integers(0, nv, on_grid.sum())
    x[:5] = np.nan
    return x, v


def _blocky_slice():
    """A 64 x 64 slice of large label blocks (and an OUTSIDE corner), so RA has members too."""
    from basin_atlas.atlas.query import AtlasSlice

    rng = np.random.default_rng(5)
    codes = np.array([-1, 2, 2, 3, 5, 8, 9, 2, 4, 6])
    labels = np.repeat(np.repeat(rng.choice(codes, size=(8, 8)), 8, axis=0), 8, axis=1).astype(np.int8)
    x, v = np.linspace(-0.03, 2.0, 64), np.linspace(-6.0, 6.0, 64)
    return AtlasSlice(labels, (x, x[0], (x[-1] - x[0]) / 63), (v, v[0], (v[-1] - v[0]) / 63), {"phase": 0.75})


def _compiled_lookup(tmp_path, header_text, compiler):
    (tmp_path / "slice.h").write_text(header_text)
    members = "\n".join(f'  if (!strcmp(argv[1], "{orbit}")) member = basin_atlas_member_{orbit};' for orbit in ORBITS)
    (tmp_path / "lookup.c").write_text(f"""#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "slice.h"
int main(int argc, char **argv) {{
  const unsigned char *member = 0;
  int method = atoi(argv[2]);
  char a[64], b[64];
{members}
  if (!member) return 2;
  while (scanf("%63s %63s", a, b) == 2) printf("%d\\n", basin_atlas_classify(strtod(a, 0), strtod(b, 0), member, method));
  return 0;
}}
""")
    program = tmp_path / "lookup"
    subprocess.run([compiler, "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(program), str(tmp_path / "lookup.c")],
                   check=True, cwd=tmp_path, capture_output=True)
    return program


@pytest.mark.parametrize("which", ["store", "blocky"])
def test_c_header_lookups_match_classify_one(small_store, tmp_path, which):
    from basin_atlas.atlas.export import c_header

    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the header cannot be compiled here")
    if which == "store":
        header = export_slice(small_store, tmp_path / "exported.h", format="c-header", restitution=0.8).read_text()
        atlas_slice = basin_atlas.open(small_store).slice(restitution=0.8)
    else:
        atlas_slice = _blocky_slice()
        header = c_header(atlas_slice, {"title": "blocky"})
    assert header.count("static const int8_t basin_atlas_label") == 1
    program = _compiled_lookup(tmp_path, header, compiler)
    x, v = _states(atlas_slice, 10_000)
    np.savetxt(tmp_path / "states.txt", np.column_stack([x, v]), fmt="%.17g")
    outcomes = set()
    for orbit in ORBITS:
        for method, method_id in METHODS.items():
            with open(tmp_path / "states.txt") as states:
                result = subprocess.run([str(program), orbit, str(method_id)], stdin=states, capture_output=True,
                                        text=True, check=True)
            got = np.array(result.stdout.split(), dtype=int)
            expected = np.array([-1 if unknown else int(member) for member, unknown in
                                 (atlas_slice.classify_one(float(a), float(b), orbit=orbit, method=method)
                                  for a, b in zip(x, v))])
            np.testing.assert_array_equal(got, expected, err_msg=f"{orbit} {method}")
            outcomes |= {(method, int(value)) for value in expected}
    # every answer occurs: member, not a member and unknown, for NNA (and for RA on the blocky slice)
    assert {("nna", -1), ("nna", 0), ("nna", 1)} <= outcomes
    if which == "blocky":
        assert {("ra", -1), ("ra", 0), ("ra", 1)} <= outcomes


def test_netcdf_and_npz_hold_the_slice(small_store, tmp_path):
    atlas = basin_atlas.open(small_store)
    atlas_slice = atlas.slice(restitution=0.75)
    result = CliRunner().invoke(main, ["export", str(small_store), "--format", "netcdf", "--restitution", "0.75",
                                       "--out", str(tmp_path / "slice.nc")])
    assert result.exit_code == 0, result.output
    exported = xr.open_dataset(tmp_path / "slice.nc", engine="netcdf4", mask_and_scale=False)
    np.testing.assert_array_equal(exported.label.values, atlas_slice.labels)
    np.testing.assert_array_equal(exported.margin.values[0], atlas_slice.margin("P11", 1))
    assert float(exported.restitution) == 0.75
    for name in ("x", "v", "orbit", "restitution"):
        assert "_FillValue" not in exported[name].encoding, name
    import netCDF4

    with netCDF4.Dataset(tmp_path / "slice.nc") as raw:
        assert raw["label"].getncattr("flag_values").dtype == np.int8
        assert raw["label"].getncattr("valid_min").dtype == np.int8
        assert "basin-atlas export" in raw.getncattr("history").splitlines()[-1]
    export_slice(small_store, tmp_path / "slice.npz", format="npz", restitution=0.75)
    with np.load(tmp_path / "slice.npz") as data:
        np.testing.assert_array_equal(data["label"], atlas_slice.labels)
        assert tuple(data["grid"]) == atlas_slice.grid
        assert data["margin"].shape == (7, 32, 32)
    result = CliRunner().invoke(main, ["export", str(small_store), "--format", "netcdf", "--out", str(tmp_path / "a.nc")])
    assert result.exit_code == 1 and "restitution must be given" in result.output


@pytest.mark.slow
def test_compliance_checker_finds_no_cf_failures_on_an_export(small_store, tmp_path):
    pytest.importorskip("compliance_checker")
    import sys

    sys.path.insert(0, str(__import__("conftest").REPOSITORY))
    try:
        from benchmarks.compliance import check
    finally:
        sys.path.pop(0)
    path = export_slice(small_store, tmp_path / "slice.nc", format="netcdf", restitution=0.8)
    scores = check(path, tmp_path / "report.json")
    scored, possible, failed = scores["cf:1.10"]
    assert scored == possible and not failed
    _, _, failed = scores["acdd:1.3"]
    # the only high-priority ACDD finding: no CF standard name exists for steps and margin
    assert all("standard_name" in item for item in failed), failed


def _compiler():
    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the header cannot be compiled here")
    return compiler


#: A controller's program in two translation units: main.c defines the tables (extern storage) or includes the
#: static ones, probe.c reads the units, steps and margin at the nearest grid point of each state on stdin.
_PROBE_C = """#include <stdio.h>
#include "slice.h"
void probe(double x, double v) {
  int i, j;
  if (basin_atlas_nearest(x, v, &i, &j) != 0) { printf("off\\n"); return; }
  printf("%d %d %d %d %d %d\\n", i, j, basin_atlas_label[i][j], basin_atlas_steps[i][j],
         basin_atlas_margin[BASIN_ATLAS_ORBIT_P11][i][j], basin_atlas_margin[BASIN_ATLAS_ORBIT_P21][i][j]);
}
"""
_MAIN_C = """#include <stdio.h>
#include <stdlib.h>
{define}#include "slice.h"
void probe(double x, double v);
int main(void) {{
  char a[64], b[64];
  printf("%s %s %d %d %d %d\\n", BASIN_ATLAS_X_UNITS, BASIN_ATLAS_V_UNITS, BASIN_ATLAS_HAS_STEPS,
         BASIN_ATLAS_METHOD_NNA, BASIN_ATLAS_METHOD_RA, BASIN_ATLAS_CODE_UNRESOLVED);
  printf("%.17g %.17g\\n", BASIN_ATLAS_X0, BASIN_ATLAS_DX);
  while (scanf("%63s %63s", a, b) == 2) probe(strtod(a, 0), strtod(b, 0));
  return basin_atlas_classify(0.0, 0.0, basin_atlas_member_P11, BASIN_ATLAS_METHOD_NNA) < -1;
}}
"""


@pytest.mark.parametrize("storage", ["extern", "static"])
def test_a_compiled_controller_reads_units_steps_and_margin(small_store, tmp_path, storage):
    """Issue 23 item 4: units, named constants, steps and margin tables, and the extern storage with one definition.

    With extern tables, two translation units share one copy (the object file that does not define the tables
    holds none of them); with static tables the program still compiles without a warning.
    """
    compiler = _compiler()
    header = export_slice(small_store, tmp_path / "slice.h", format="c-header", restitution=0.8,
                          c_storage=storage).read_text()
    assert "x in m, v in m/s" in header and "measured upward from the paddle's position at the nominal P11" in header
    assert "MODEL.md" not in header  # the label table is in the header itself
    (tmp_path / "probe.c").write_text(_PROBE_C)
    define = "#define BASIN_ATLAS_DEFINE_TABLES\n" if storage == "extern" else ""
    (tmp_path / "main.c").write_text(_MAIN_C.format(define=define))
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]
    for unit in ("main", "probe"):
        subprocess.run([compiler, *flags, "-c", f"{unit}.c", "-o", f"{unit}.o"], check=True, cwd=tmp_path,
                       capture_output=True)
    subprocess.run([compiler, "main.o", "probe.o", "-o", "controller"], check=True, cwd=tmp_path, capture_output=True)
    if storage == "extern" and shutil.which("nm"):
        symbols = {unit: subprocess.run(["nm", f"{unit}.o"], cwd=tmp_path, capture_output=True, text=True,
                                        check=True).stdout for unit in ("main", "probe")}
        assert re.search(r" R basin_atlas_label$", symbols["main"], re.M), symbols["main"]
        assert re.search(r" U basin_atlas_label$", symbols["probe"], re.M), symbols["probe"]

    atlas_slice = basin_atlas.open(small_store).slice(restitution=0.8)
    dataset = basin_atlas.open(small_store).dataset
    steps = dataset.steps.sel(restitution=0.8).squeeze().transpose("x", "v").values
    margins = {orbit: atlas_slice.margin(orbit, 1) for orbit in ("P11", "P21")}
    x, v = _states(atlas_slice, 2000, seed=11)
    np.savetxt(tmp_path / "states.txt", np.column_stack([x, v]), fmt="%.17g")
    with open(tmp_path / "states.txt") as states:
        lines = subprocess.run([str(tmp_path / "controller")], stdin=states, cwd=tmp_path, capture_output=True,
                               text=True, check=True).stdout.splitlines()
    assert lines[0] == "m m/s 1 0 3 0"
    x0, dx = map(float, lines[1].split())
    assert (x0, dx) == atlas_slice.grid[:2]
    nx, nv = atlas_slice.labels.shape
    x0, dx, v0, dv = atlas_slice.grid
    read = 0
    for a, b, line in zip(x, v, lines[2:], strict=True):
        pi, pj = (a - x0) / dx + 0.5, (b - v0) / dv + 0.5  # the header's nearest-point rule, in the same doubles
        if not (0 <= pi < nx and 0 <= pj < nv):  # NaN too
            assert line == "off", (a, b, line)
            continue
        got = list(map(int, line.split()))
        i, j = got[0], got[1]
        assert (i, j) == (int(pi), int(pj))
        assert abs(atlas_slice.x[i] - a) <= dx / 2 * (1 + 1e-9) and abs(atlas_slice.v[j] - b) <= dv / 2 * (1 + 1e-9)
        assert got[2:] == [atlas_slice.labels[i, j], steps[i, j], margins["P11"][i, j], margins["P21"][i, j]]
        read += 1
    assert read > 1500
    assert len({tuple(map(int, line.split()))[3] for line in lines[2:] if line != "off"}) > 5  # steps vary
