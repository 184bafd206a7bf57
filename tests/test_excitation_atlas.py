"""A stored [excitation] atlas (MODEL.md 10): a 2 x 2 (Gamma, e) sweep of the vibrated ball, built, verified,
resumed, queried, summarized and its metrics, plot, publication and C header made.

One 24 x 24 atlas (module fixture) serves every reader; the build tests make their own.
"""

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

from basin_atlas.kernels import SimulationSettings
from basin_atlas.kernels.labels import LABEL_CODES, OUTSIDE
from basin_atlas.kernels.orbit_search import catalogue_rows
from basin_atlas.kernels.sinusoid import harmonic_phase_tile_kernel
from basin_atlas.pipeline import build, parse_spec, verify_store
from basin_atlas.pipeline.cluster import TEST_FAULTS_VARIABLE
from basin_atlas.pipeline.ledger import Ledger
from basin_atlas.pipeline.spec import SpecError
from basin_atlas.pipeline.store import LEDGER_NAME, TILE_HASHES_NAME
from basin_atlas.workflows.cli import main

from conftest import read_arrays

REPO = Path(__file__).resolve().parents[1]

SPEC = """title = "vibrated ball, 2 x 2 (Gamma, e)"
[excitation]
kind = "sinusoid"
gamma = 1.2
frequency = 10.0
[model]
restitution = 0.5
[sweep]
"excitation.gamma" = [1.2, 1.6]
"model.restitution" = [0.5, 0.6]
[grid]
x = { n = 24 }
v = { n = 24 }
[tiles]
x = 12
v = 12
"""


@pytest.fixture(scope="module")
def spec():
    return parse_spec(SPEC)


@pytest.fixture(scope="module")
def store(spec, tmp_path_factory):
    path = tmp_path_factory.mktemp("excitation") / "vibrated.zarr"
    build(spec, path, workers=2, progress=False)
    return path


def assert_same_atlas(store_a, store_b) -> None:
    arrays_a, arrays_b = read_arrays(store_a), read_arrays(store_b)
    assert arrays_a.keys() == arrays_b.keys() and "label" in arrays_a
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
    hashes_a, hashes_b = (json.loads((Path(s) / TILE_HASHES_NAME).read_text()) for s in (store_a, store_b))
    assert hashes_a["tiles"] == hashes_b["tiles"] and hashes_a["margin"] == hashes_b["margin"]


# ------------------------------------------------------------------------------------------ the spec
def test_the_spec_has_the_excitations_dimensions_and_a_thesis_spec_is_unchanged(spec):
    # an unswept frequency is an axis of length 1, so a reader can always select by it
    assert spec.dims == ("restitution", "gamma", "frequency", "phase", "x", "v")
    assert spec.parameter_axes() == {"restitution": (0.5, 0.6), "gamma": (1.2, 1.6), "frequency": (10.0,)}
    assert spec.phases == (0.0,) and spec.settings.classification == "model"
    assert parse_spec(spec.to_toml()) == spec and parse_spec(spec.to_toml()).spec_hash == spec.spec_hash
    assert "[excitation]" in spec.to_toml() and "[stabilizing]" not in spec.to_toml()
    # the thesis spec's canonical text has no [excitation] and no Gamma (its hash is the same as before)
    thesis = parse_spec("[model]\nrestitution = 0.75")
    assert thesis.excitation is None and "excitation" not in thesis.to_toml()
    assert thesis.dims == ("restitution", "apex_height", "impact_acceleration", "stroke", "chaos_acceleration",
                           "phase", "x", "v")


@pytest.mark.parametrize("text, message", [
    ("[excitation]\ngamma = 1.2\nfrequency = -1.0", "frequency"),
    ("[excitation]\ngamma = 1.2", "needs frequency"),
    ("[excitation]\namplitude = 0.0\nfrequency = 10.0", "amplitude"),
    ("[excitation]\ngamma = 1.2\nfrequency = 10.0\n[stabilizing]\napex_height = 0.5", "section [stabilizing] is not valid"),
    ("[excitation]\ngamma = 1.2\nfrequency = 10.0\n[model]\nstroke = 0.1", "unknown key(s) ['stroke'] in [model]"),
    ("[excitation]\ngamma = 1.2\nfrequency = 10.0\n[simulation]\nclassification = \"certified\"", "'model'"),
    ('[excitation]\ngamma = 1.2\nfrequency = 10.0\n[sweep]\n"excitation.gamma" = [1.6, 1.2]', "excitation.gamma"),
    ('[excitation]\ngamma = 1.2\nfrequency = 10.0\n[sweep]\n"excitation.gamma" = [0.0, 1.2]', "excitation.gamma"),
    ("[excitation]\nkind = \"piecewise\"\ndurations = [0.05, 0.06]\naccelerations = [-20.0, 20.0]\nstart_velocity = 0.5",
     "does not close"),
    ('[sweep]\n"excitation.gamma" = [1.2, 1.6]', "unknown key 'excitation.gamma' in [sweep]"),
])
def test_bad_excitation_specs_are_refused_naming_the_key(text, message):
    with pytest.raises(SpecError) as error:
        parse_spec(text)
    assert message in str(error.value)


# ------------------------------------------------------------------------------------------ the store
def test_the_store_holds_the_excitations_dimensions_orbits_and_catalogue(spec, store):
    ds = xr.open_zarr(store)
    assert ds.label.dims == spec.dims and ds.margin.dims == ("orbit", *spec.dims)
    orbits = spec.orbits
    assert [name for name, _ in orbits][:1] == ["P11"] and len(orbits) >= 3
    assert ds.orbit.values.tolist() == [code for _, code in orbits]
    assert ds.orbit.attrs["flag_meanings"].split() == [name for name, _ in orbits]
    assert not {code for _, code in orbits} & {-1, 0, 8, 9, 10}
    assert ds.attrs["excitation_kind"] == "sinusoid" and ds.attrs["excitation_frequency_hz"] == 10.0
    assert ds.gamma.values.tolist() == [1.2, 1.6] and ds.restitution.values.tolist() == [0.5, 0.6]
    # a branch has values only where it exists: P11 is stable at Gamma 1.2 and flips before 1.6 at e = 0.5
    p11 = [name for name, _ in orbits].index("P11")
    stable = ds.orbit_stable.isel(orbit=p11).values
    assert stable[0, 0] == 1 and stable[0, 1] == 0
    times = ds.orbit_impact_time.isel(orbit=p11, impact=0).values
    exists = ds.orbit_exists.isel(orbit=p11).values == 1
    assert np.all(np.isfinite(times[exists])) and np.all(np.isnan(times[~exists]))
    # every stored label is a code of the atlas: its orbits, or MODEL.md 4's non-orbit codes
    valid = {code for _, code in orbits} | {OUTSIDE, 0, 8, 9, 10}
    assert set(np.unique(ds.label.values).tolist()) <= valid


def test_a_stored_slice_equals_the_kernel_run_directly(spec, store):
    ds = xr.open_zarr(store)
    settings = SimulationSettings(classification="model")
    for position, index in enumerate(spec.branch_path()):
        paddle = spec.excitation_at(index)
        e = spec.parameters_at(index).restitution
        label = np.empty((spec.grid_x.n, spec.grid_v.n), dtype=np.int8)
        steps = np.empty(label.shape, dtype=np.int16)
        harmonic_phase_tile_kernel(spec.x(), spec.v(), paddle.kernel_args(), settings.kernel_args(), paddle.gravity, e,
                                   catalogue_rows(spec.branches, position), 0.0, label, steps)
        where = dict(restitution=index[0], gamma=index[1], frequency=index[2], phase=0)
        np.testing.assert_array_equal(ds.label.isel(where).values, label)
        np.testing.assert_array_equal(ds.steps.isel(where).values, steps)
    assert (ds.label.values == LABEL_CODES["P11"]).any()


def test_verify_passes_and_finds_an_altered_catalogue_value(store, tmp_path):
    assert verify_store(store).ok
    copy = tmp_path / "copy.zarr"
    shutil.copytree(store, copy)
    group = zarr.open_group(str(copy), mode="r+", use_consolidated=False)
    values = group["orbit_eigenvalue_modulus"][...]
    values[np.isfinite(values)] += 1e-9
    group["orbit_eigenvalue_modulus"][...] = values
    report = verify_store(copy)
    assert not report.ok
    assert any("orbit_eigenvalue_modulus" in problem for problem in report.problems)


def test_a_failed_build_resumes_to_the_same_atlas(spec, store, tmp_path):
    faults = tmp_path / "faults.json"
    faults.write_text(json.dumps({"raise": {"1.0.0.0.1.0": 99}}))
    interrupted = tmp_path / "interrupted.zarr"
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SPEC + "\n[cluster]\nretries = 0\n")
    env = {**os.environ, TEST_FAULTS_VARIABLE: str(faults)}
    result = subprocess.run([sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "build",
                             str(spec_path), "--store", str(interrupted), "--workers", "1", "--no-progress"],
                            cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode != 0 and not (interrupted / TILE_HASHES_NAME).exists()
    done = len(Ledger(interrupted / LEDGER_NAME).tiles())
    assert 0 < done < 16
    report = build(spec, interrupted, workers=2, progress=False)
    assert report.tiles_resumed == done and report.tiles_computed == 16 - done
    assert_same_atlas(store, interrupted)
    assert verify_store(interrupted).ok


@pytest.mark.slow
def test_sigkill_mid_build_then_resume_equals_uninterrupted(spec, store, tmp_path):
    faults = tmp_path / "faults.json"
    faults.write_text(json.dumps({"delay": 0.3}))
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SPEC)
    killed = tmp_path / "killed.zarr"
    process = subprocess.Popen([sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "build",
                                str(spec_path), "--store", str(killed), "--workers", "1", "--no-progress"],
                               cwd=REPO, env={**os.environ, TEST_FAULTS_VARIABLE: str(faults)},
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ledger = killed / LEDGER_NAME
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if ledger.exists() and ledger.read_text().count('"event": "tile"') >= 4:
            break
        time.sleep(0.005)
    assert process.poll() is None, "the build ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done = len(Ledger(ledger).tiles())
    assert 4 <= done < 16
    report = build(spec, killed, workers=2, progress=False)
    assert report.tiles_resumed == done
    assert_same_atlas(store, killed)
    assert verify_store(killed).ok


def test_cli_build_prints_the_atlas_orbits(tmp_path):
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SPEC.replace("n = 24", "n = 8").replace("x = 12\nv = 12", "x = 8\nv = 8"))
    result = CliRunner().invoke(main, ["build", str(spec_path), "--store", str(tmp_path / "s.zarr"), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "P11" in result.output and "P12A" not in result.output.split("label fractions:")[0]


# ------------------------------------------------------------------------------------------ readers
def test_open_atlas_selects_by_gamma_and_classifies_with_the_atlas_orbits(spec, store):
    from basin_atlas import BasinAtlasError, open_atlas

    atlas = open_atlas(store)
    assert atlas.selection_dims == ("restitution", "gamma", "frequency", "phase")
    assert atlas.orbits == dict(spec.orbits)
    ds = xr.open_zarr(store)
    atlas_slice = atlas.slice(restitution=0.5, gamma=1.2)
    np.testing.assert_array_equal(atlas_slice.labels, ds.label.isel(restitution=0, gamma=0, frequency=0, phase=0).values)
    # a grid point of P11's basin: every method on the point itself gives its label
    i, j = np.argwhere(atlas_slice.labels == LABEL_CODES["P11"])[0]
    x, v = float(spec.x()[i]), float(spec.v()[j])
    assert atlas_slice.predict_one(x, v, method="nna") == LABEL_CODES["P11"]
    member, unknown = atlas_slice.classify(np.array([x]), np.array([v]), orbit="P11", method="nna")
    assert member[0] and not unknown[0]
    np.testing.assert_array_equal(atlas_slice.margin("P11", radius=4),
                                  ds.margin.isel(orbit=0, restitution=0, gamma=0, frequency=0, phase=0).values)
    with pytest.raises(BasinAtlasError, match="valid orbits are"):
        atlas_slice.classify(x, v, orbit="P13", method="nna")
    with pytest.raises(BasinAtlasError, match="gamma=1.3 is not in the atlas"):
        atlas.slice(restitution=0.5, gamma=1.3)
    with pytest.raises(BasinAtlasError, match="valid ones are \\['restitution', 'gamma', 'frequency'\\]"):
        atlas.slice(restitution=0.5, gamma=1.2, stroke=0.1)


def test_info_plot_and_plan_on_an_excitation_atlas(spec, store, tmp_path):
    runner = CliRunner()
    info = runner.invoke(main, ["info", str(store)])
    assert info.exit_code == 0, info.output
    assert "gamma [1]: 1.2, 1.6" in info.output and "P22A" in info.output and "P13A" not in info.output
    assert "excitation: kind = sinusoid, gamma = 1.2, frequency = 10.0" in info.output
    figure = tmp_path / "basins.png"
    plot = runner.invoke(main, ["plot", str(store), "--out", str(figure), "--restitution", "0.5", "--gamma", "1.6"])
    assert plot.exit_code == 0, plot.output
    assert figure.stat().st_size > 10_000
    panels = runner.invoke(main, ["plot", str(store), "--out", str(tmp_path / "panels.png"), "--layout", "panels",
                                  "--restitution", "0.5", "--gamma", "1.2"])
    assert panels.exit_code == 0, panels.output
    planned = runner.invoke(main, ["plan", str(store), "--pattern", "P11"])
    assert planned.exit_code == 1
    assert planned.output.strip().splitlines()[-1].startswith("Error: this atlas has no switching:")


def test_metrics_run_over_the_sweep_with_the_atlas_orbits(spec, store):
    from basin_atlas.atlas.metrics import atlas_metrics, best_designs, metrics_markdown, metrics_rows

    metrics = atlas_metrics(store)
    assert metrics["fraction"].dims == ("restitution", "gamma", "frequency", "phase", "outcome")
    names = [name for name, _ in spec.orbits]
    assert metrics["orbit"].values.tolist() == names and list(metrics["partition"].values) == ["outcomes"]
    labels = xr.open_zarr(store).label.isel(restitution=1, gamma=0, frequency=0, phase=0).values
    inside = labels != OUTSIDE
    p11 = metrics["fraction"].sel(outcome="P11").isel(restitution=1, gamma=0, frequency=0, phase=0).item()
    assert p11 == np.count_nonzero(labels == LABEL_CODES["P11"]) / np.count_nonzero(inside) and p11 > 0
    assert np.isfinite(metrics["basin_entropy"].sel(partition="outcomes").values).all()
    assert {row["orbit"] for row in best_designs(metrics)} == set(names)
    assert len(metrics_rows(metrics)) == 4 * metrics.sizes["outcome"]
    assert "P13 union" not in metrics_markdown(metrics) and "| restitution | gamma | frequency | phase |" in metrics_markdown(metrics)


def test_export_c_header_npz_and_netcdf_of_an_excitation_slice(spec, store, tmp_path):
    from basin_atlas import open_atlas
    from basin_atlas.atlas.export import export_slice

    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the header cannot be compiled here")
    names = [name for name, _ in spec.orbits]
    header = export_slice(store, tmp_path / "slice.h", format="c-header", restitution=0.5, gamma=1.6)
    text = header.read_text()
    assert "gamma=1.6" in text and "BASIN_ATLAS_CODE_P22A" in text and "P13" not in text
    program = tmp_path / "lookup.c"
    program.write_text('#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\n#include "slice.h"\n'
                       "int main(int argc, char **argv) {\n  const unsigned char *member = 0;\n  char a[64], b[64];\n"
                       + "".join(f'  if (!strcmp(argv[1], "{name}")) member = basin_atlas_member_{name};\n'
                                 for name in names)
                       + '  while (scanf("%63s %63s", a, b) == 2) printf("%d\\n", basin_atlas_classify(strtod(a, 0), '
                         "strtod(b, 0), member, atoi(argv[2])));\n  return 0;\n}\n")
    binary = tmp_path / "lookup"
    subprocess.run([compiler, "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(binary), str(program)], check=True,
                   cwd=tmp_path, capture_output=True)
    atlas_slice = open_atlas(store).slice(restitution=0.5, gamma=1.6)
    rng = np.random.default_rng(1)
    x = rng.uniform(spec.grid_x.minimum, spec.grid_x.maximum, 500)
    v = rng.uniform(spec.grid_v.minimum, spec.grid_v.maximum, 500)
    np.savetxt(tmp_path / "states.txt", np.column_stack([x, v]), fmt="%.17g")
    seen = set()
    for name in names:
        for method, method_id in (("nna", 0), ("ra", 3)):
            with open(tmp_path / "states.txt") as states:
                result = subprocess.run([str(binary), name, str(method_id)], stdin=states, capture_output=True,
                                        text=True, check=True)
            member, unknown = atlas_slice.classify(x, v, orbit=name, method=method)
            np.testing.assert_array_equal(np.array(result.stdout.split(), dtype=int),
                                          np.where(unknown, -1, member.astype(int)), err_msg=f"{name} {method}")
            seen |= set(np.where(unknown, -1, member.astype(int)).tolist())
    assert seen == {-1, 0, 1}
    npz = np.load(export_slice(store, tmp_path / "slice.npz", format="npz", restitution=0.5, gamma=1.6))
    assert npz["orbit_names"].tolist() == names and npz["margin"].shape == (len(names), 24, 24)
    exported = xr.open_dataset(export_slice(store, tmp_path / "slice.nc", format="netcdf", restitution=0.5, gamma=1.6))
    assert float(exported.gamma) == 1.6 and exported.orbit.values.tolist() == [code for _, code in spec.orbits]
    np.testing.assert_array_equal(exported.label.values, atlas_slice.labels)


def test_publish_and_verify_a_publication_of_an_excitation_atlas(spec, store, tmp_path):
    from basin_atlas import open_atlas
    from basin_atlas.publication import verify_publication

    out = tmp_path / "published"
    result = CliRunner().invoke(main, ["publish", str(store), "--out", str(out), "--creator",
                                       "Ada Lovelace <ada@example.org>", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert verify_publication(out).ok
    card = (out / "README.md").read_text()
    assert "| gamma | 2 | 1.2 | 1.6 | 1 |" in card and "P22A" in card and "P13A" not in card
    stac = json.loads((out / "stac" / "collection.json").read_text())
    assert list(stac["cube:dimensions"])[:6] == ["restitution", "gamma", "frequency", "phase", "x", "v"]
    published = open_atlas(out / "atlas.zarr").slice(restitution=0.6, gamma=1.2)
    np.testing.assert_array_equal(published.labels, open_atlas(store).slice(restitution=0.6, gamma=1.2).labels)
    # a tampered label shard is found
    shard = next((out / "atlas.zarr" / "label").rglob("c/1/0/0/0/0/0"))
    shard.write_bytes(shard.read_bytes()[:-8] + b"\0" * 8)
    assert not verify_publication(out).ok


def test_the_build_benchmark_runs_and_prints_its_ratio_and_branches():
    result = subprocess.run([sys.executable, "-m", "benchmarks.excitation_atlas", "--n", "48", "--sweep-n", "24",
                             "--repeats", "1"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    row = next(line for line in result.stdout.splitlines() if line.startswith("| vibrated ball (Gamma 1.2, e 0.8"))
    assert float(row.split("|")[3]) > 0 and float(row.split("|")[4]) > 1
    assert "| 1 | P11 |" in result.stdout


def test_a_sum_of_harmonics_at_two_phases_builds_and_verifies(tmp_path):
    spec = parse_spec('[excitation]\nkind = "harmonics"\namplitudes = [0.002, 0.0005]\nharmonics = [1, 2]\n'
                      'phases = [0.0, 0.5]\nfrequency = 10.0\n[switch]\nphase = [0.0, 0.25]\n'
                      "[grid]\nx = { n = 12 }\nv = { n = 12 }\n")
    assert spec.title == "Vibrated-ball basin atlas" and spec.dims[3] == "phase" and spec.phases == (0.0, 0.25)
    report = build(spec, tmp_path / "harmonics.zarr", workers=1, progress=False)
    assert report.tiles_total == 2 and verify_store(tmp_path / "harmonics.zarr").ok
    ds = xr.open_zarr(tmp_path / "harmonics.zarr")
    assert ds.attrs["excitation_harmonics"] == [1, 2] and ds.label.dims == spec.dims
    # the two phases start the balls at different instants: different basins
    assert (ds.label.isel(phase=0).values != ds.label.isel(phase=1).values).any()


def test_the_planner_api_refuses_an_excitation_atlas_first(store):
    from basin_atlas import BasinAtlasError, open_atlas, plan

    with pytest.raises(BasinAtlasError, match="^this atlas has no switching: "):
        plan(open_atlas(store), "P11,P12A", method="ra", seed=0)
