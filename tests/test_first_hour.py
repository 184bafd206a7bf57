"""A user's first hour (issue 23): figures that show in notebooks, a C header a controller can use, honest metrics,
clean packaging metadata, and no silent waits.

Each test names the item of the issue it closes.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import basin_atlas
from basin_atlas.workflows.cli import main

REPOSITORY = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ item 1: figures that show in notebooks


def test_plot_functions_take_ax_and_return_it(small_store):
    """plot_basins, AtlasSlice.plot and Atlas.plot draw into ax= and return it (xarray's convention)."""
    pytest.importorskip("matplotlib")
    from matplotlib.axes import Axes

    from basin_atlas.atlas.plots import basin_figure, inline_figure, plot_basins

    atlas = basin_atlas.open(small_store)
    atlas_slice = atlas.slice(restitution=0.8)
    figure = inline_figure()
    ax = figure.subplots()
    assert atlas_slice.plot(ax=ax) is ax
    drawn = ax.images[0].get_array()
    assert np.array_equal(np.asarray(drawn).T, atlas_slice.labels)  # rows of the image are v, columns x
    assert ax.get_xlabel() == "ball position x [m]" and "restitution = 0.8" in ax.get_title()
    legend = [text.get_text() for text in ax.get_legend().get_texts()]
    assert legend == [name for code, name in sorted(basin_atlas.kernels.labels.LABEL_NAMES.items())
                      if code in np.unique(atlas_slice.labels)]
    panels = inline_figure().subplots(1, 5)
    returned = atlas.plot(layout="panels", ax=panels, restitution=0.75)
    assert list(returned) == list(panels)
    assert [a.get_title() for a in panels] == ["(a) basin of P13", "(b) basin of P12A", "(c) basin of P12B",
                                               "(d) basin of P11", "(e) basin of P21"]
    # The drawn P11 panel marks exactly the P11 points (2), the rest of R (1) and OUTSIDE (0).
    p11 = np.asarray(panels[3].images[0].get_array()).T
    labels = atlas.slice(restitution=0.75).labels
    assert np.array_equal(p11, np.where(labels == -1, 0, np.where(labels == 1, 2, 1)))
    with pytest.raises(basin_atlas.BasinAtlasError, match="ax= holds 1 Axes"):
        atlas.plot(layout="panels", ax=[ax], restitution=0.8)
    with pytest.raises(basin_atlas.BasinAtlasError, match="layout='nope' is not valid"):
        atlas.plot(layout="nope", restitution=0.8)
    # Without ax=, a pyplot figure (so that Jupyter's inline backend shows it).
    import matplotlib.pyplot as plt

    own = plot_basins(atlas_slice.to_dataarray())
    assert isinstance(own, Axes) and plt.fignum_exists(own.figure.number)
    plt.close(own.figure)
    # The file writers' twin makes no pyplot figure, and it shows as PNG where a notebook displays it.
    figure = basin_figure(atlas_slice.to_dataarray(), layout="panels")
    assert not plt.get_fignums()
    assert figure._repr_png_()[:8] == b"\x89PNG\r\n\x1a\n"


def _kernel_spec(folder: Path) -> str:
    """A kernelspec that runs this test's own interpreter (the venv's python), in ``folder/kernels``."""
    spec = folder / "kernels" / "basin-atlas-test"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "basin-atlas test", "language": "python"}))
    return "basin-atlas-test"


@pytest.mark.slow  # a real kernel: about a minute on two loaded cores
def test_a_notebook_shows_the_basin_figures_inline(small_store, tmp_path, monkeypatch):
    """Item 1: a notebook run by nbclient in a real kernel gets image/png outputs from atlas.plot() and friends."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    kernel = _kernel_spec(tmp_path / "jupyter")
    cells = [
        f"import sys\nassert sys.executable == {sys.executable!r}, sys.executable\n"
        f"import basin_atlas\natlas = basin_atlas.open({str(small_store)!r})",
        "atlas.plot(restitution=0.8)",  # a pyplot figure: the inline backend shows it at the end of the cell
        "atlas.slice(restitution=0.75).plot(layout='panels')",
        # a study figure made without pyplot shows through its _repr_png_
        "from basin_atlas.atlas.plots import basin_figure\nbasin_figure(atlas.slice(restitution=0.8).to_dataarray())",
        "import matplotlib.pyplot as plt\nfig, ax = plt.subplots()\nreturned = atlas.plot(ax=ax, restitution=0.8)\n"
        "assert returned is ax",
        # a progress bar in a kernel without ipywidgets: a text bar, no "IProgress not found" warning
        "from basin_atlas.atlas.switching import progress_bar\nassert sum(progress_bar(range(3), progress=True)) == 3",
    ]
    notebook = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source) for source in cells])
    nbclient.NotebookClient(notebook, kernel_name=kernel, timeout=300,
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    images = [[output for output in cell.outputs if "image/png" in output.get("data", {})] for cell in notebook.cells]
    assert [len(found) for found in images] == [0, 1, 1, 1, 1, 0], [cell.outputs for cell in notebook.cells]
    streams = " ".join(output.get("text", "") for output in notebook.cells[-1].outputs)
    assert "IProgress" not in streams and "3/3" in streams, notebook.cells[-1].outputs
    # What a bare Figure showed before: its text stand-in, with no image beside it.
    stand_ins = [output for cell in notebook.cells for output in cell.outputs
                 if output.get("data", {}).get("text/plain", "").startswith("<Figure size")
                 and "image/png" not in output.get("data", {})]
    assert not stand_ins, stand_ins


def test_progress_bars_in_a_kernel_without_ipywidgets_are_text_bars_without_a_warning(monkeypatch):
    """Item 1: tqdm.auto warns "IProgress not found" in a kernel without ipywidgets; our bars ask first."""
    tqdm_std = pytest.importorskip("tqdm.std")
    import types
    import warnings

    from basin_atlas.atlas.progress import in_notebook_kernel, tqdm_class

    assert not in_notebook_kernel()
    shell = types.SimpleNamespace(config={"IPKernelApp": {}})
    monkeypatch.setitem(sys.modules, "IPython", types.SimpleNamespace(get_ipython=lambda: shell))
    monkeypatch.setitem(sys.modules, "ipywidgets", None)  # as if not installed
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *args: None if name == "ipywidgets" else object())
    assert in_notebook_kernel()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert tqdm_class() is tqdm_std.tqdm


# ------------------------------------------------------------------ item 2: no silent waits


def test_a_log_line_precedes_numba_compiling(caplog):
    """Item 2: the first compilation of a wave logs one line before it runs; a cached or compiled kernel none."""
    import numba

    import basin_atlas.atlas.compilation  # noqa: F401 - importing basin_atlas's query layer installs the listener

    @numba.njit(cache=False)
    def first_hour_kernel(value):
        return value + 1

    with caplog.at_level(logging.INFO, logger="basin_atlas.atlas.compilation"):
        assert first_hour_kernel(1) == 2
        assert first_hour_kernel(2) == 3  # compiled: no second line
    lines = [record.getMessage() for record in caplog.records if record.name == "basin_atlas.atlas.compilation"]
    assert len(lines) == 1 and lines[0].startswith("numba is compiling the kernels (first: test_a_log_line_precedes"), lines


def test_resuming_a_complete_atlas_starts_no_dask_cluster(small_store, tmp_path, caplog, small_spec):
    """Item 2: `build --executor dask` on a finished atlas re-checks it in-process: no LocalCluster start-up."""
    from basin_atlas.pipeline import build

    store = tmp_path / "copy.zarr"
    shutil.copytree(small_store, store)
    with caplog.at_level(logging.INFO):
        report = build(small_spec, store, workers=1, progress=False, executor="dask")
    assert (report.tiles_computed, report.tiles_resumed) == (0, 8)
    messages = " ".join(record.getMessage() for record in caplog.records)
    assert "holds this spec's finalized atlas: re-checking it on an in-process thread pool" in messages
    assert "dashboard" not in messages.lower() and "LocalCluster" not in messages


# ------------------------------------------------------------------ item 8: metrics that refuse to mislead

#: Restitution 0.8 and 0.9 on a small grid: at e = 0.9, |lambda| = e needs more than the 100-impact budget.
E_SWEEP_SPEC = """
title = "e sweep"
[grid]
x = {{ n = 32 }}
v = {{ n = 32 }}
[tiles]
x = 32
v = 32
[simulation]
classification = "{classification}"
[sweep]
"model.restitution" = [0.8, 0.9]
"""


def test_metrics_at_e_0_9_warn_and_do_not_rank_an_unresolved_slice(tmp_path, caplog):
    """Item 8: with the 100-impact budget, half of R is UNRESOLVED at e = 0.9: a warning, and no 'best design' there."""
    from basin_atlas.atlas.metrics import UNRESOLVED_LIMIT, atlas_metrics, best_designs, metrics_markdown
    from basin_atlas.pipeline import build, parse_spec

    store = tmp_path / "model.zarr"
    build(parse_spec(E_SWEEP_SPEC.format(classification="model"), source="e sweep"), store, workers=1, progress=False)
    with caplog.at_level(logging.WARNING, logger="basin_atlas.atlas.metrics"):
        metrics = atlas_metrics(store)
    unresolved = metrics.fraction.sel(outcome="UNRESOLVED").values.ravel()
    assert unresolved[0] < UNRESOLVED_LIMIT < 0.3 < unresolved[1]  # e = 0.9: UNRESOLVED-dominated
    assert metrics.ranked.values.ravel().tolist() == [True, False]
    assert metrics.contraction_impacts.values.ravel()[1] > metrics.attrs["impact_budget"] == 100
    (warning,) = [record for record in caplog.records if record.levelno == logging.WARNING]
    assert "1 of 2 slice(s) are more than 5 % UNRESOLVED" in warning.getMessage()
    assert 'max_impacts to 228' in warning.getMessage() and "certified" in warning.getMessage()
    assert {row["selection"]["restitution"] for row in best_designs(metrics) if row["selection"]} == {0.8}
    report = metrics_markdown(metrics)
    assert "## Warning: slices dominated by UNRESOLVED" in report and "| 0.9 | 0.1 |" in report


@pytest.mark.parametrize("classification", ["model", "certified"])
def test_metrics_at_e_0_9_give_p11_its_basin_with_the_contraction_budget_or_certified_decisions(tmp_path, classification):
    """Item 8: `basin-atlas metrics SPEC` raises the budget from the slowest contraction (model), or certified
    decisions decide early; either way P11 holds >= 0.3 of R at e = 0.9 and every slice is ranked."""
    spec = tmp_path / "e9.toml"
    spec.write_text(E_SWEEP_SPEC.format(classification=classification))
    result = CliRunner().invoke(main, ["metrics", str(spec), "--out", str(tmp_path / "out"), "--no-progress"])
    assert result.exit_code == 0, result.output
    raised = "impact budget: max_impacts 100 -> 228 (P21 contracts slowest" in result.output
    assert raised == (classification == "model"), result.output
    import xarray as xr

    metrics = xr.open_zarr(tmp_path / "out" / "metrics.zarr")
    p11 = metrics.fraction.sel(outcome="P11").values.ravel()
    assert p11[1] >= 0.3, p11
    assert metrics.ranked.values.all() and "warning:" not in result.output
    assert metrics.attrs["impact_budget"] == (228 if classification == "model" else 100)


def test_undefined_metrics_say_undefined_in_every_output(tmp_path):
    """Item 8: S_bb without a boundary box and alpha with some f(k) = 0 read 'undefined' (the report, the CSV,
    the cube's comment), never NaN in one output and 0 in another."""
    import xarray as xr

    from basin_atlas.atlas.metrics import UNDEFINED_REASONS, MetricsResult, metrics_markdown, metrics_rows
    from basin_atlas.atlas.report import write_result
    from basin_atlas.pipeline import build, parse_spec

    store = tmp_path / "a.zarr"
    build(parse_spec(E_SWEEP_SPEC.format(classification="model"), source="e"), store, workers=1, progress=False)
    from basin_atlas.atlas.metrics import atlas_metrics

    metrics = atlas_metrics(store)
    # Make one slice's boundary empty and one f(k) zero, as a uniform slice would give.
    metrics["boundary_basin_entropy"][..., 0, :] = np.nan
    metrics["uncertainty_exponent"][..., 0, :] = np.nan
    metrics["boundary_dimension"][..., 0, :] = np.nan
    report = metrics_markdown(metrics)
    row = next(line for line in report.splitlines() if line.startswith("| 0.8 | 0.1 |"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[7] == cells[9] == cells[10] == "undefined", row  # S_bb, alpha, D
    assert "S_bb is undefined where no kept box holds two outcomes" in report
    assert math_isnan(metrics_rows(metrics)[0]["boundary_basin_entropy"])
    written = write_result(MetricsResult(metrics), tmp_path / "out")
    csv_row = Path(written["table"]).read_text().splitlines()[1]
    assert ",undefined," in csv_row and ",nan," not in csv_row.lower()
    cube = xr.open_zarr(written["dataset"])
    assert cube.boundary_basin_entropy.attrs["comment"] == "NaN: " + UNDEFINED_REASONS["boundary_basin_entropy"]


def math_isnan(value) -> bool:
    return isinstance(value, float) and value != value


# ------------------------------------------------------------------ item 5: a card a new reader can read


@pytest.fixture(scope="module")
def lab_publication(small_store, tmp_path_factory):
    """The small atlas published with its zip, by an organisation and a person, without figures (fast)."""
    pytest.importorskip("pystac")
    from basin_atlas import publication

    out = tmp_path_factory.mktemp("lab") / "pub"
    publication.publish(small_store, out, zip_copy=True, figures=False,
                        creators=["Test Lab (organisation) <lab@example.org>", "Ada Lovelace <0000-0002-1825-0097>"])
    return out


def test_the_data_card_explains_itself_without_model_md(lab_publication):
    """Item 5: the label-code table, units and meaning of label/steps/margin, the x origin, an identifier to
    cite, how to open the zip, HTTP range requests, and slices named by their values."""
    import xarray as xr

    from basin_atlas.atlas.glossary import LABEL_MEANINGS, STATE_FRAME
    from basin_atlas.kernels.labels import LABEL_NAMES

    card = (lab_publication / "README.md").read_text()
    for code, name in LABEL_NAMES.items():
        assert f"| {code} | {name} | {LABEL_MEANINGS[code]} |" in card
    assert "| `label` | int8 | 1 (a label code) |" in card and "| `steps` | int16 | 1 (impacts) |" in card
    assert "| `margin` | int8, per orbit | 1 (grid cells) |" in card
    assert STATE_FRAME in card and "x = -A (-0.03 m for A = 0.03 m)" in card
    assert "MODEL.md section 4 codes" not in card
    attrs = xr.open_zarr(lab_publication / "atlas.zarr").attrs
    assert f"Identifier `{attrs['naming_authority']}:{attrs['id']}`" in card
    assert 'zarr.storage.ZipStore("atlas.zarr.zip", mode="r")' in card
    assert "honours byte-range requests" in card and "python -m http.server" in card
    assert "0.0.0.0.0.0" not in card.replace("basins-0.0.0.0.0.0", "")
    assert "| restitution=0.75 |" in card and "| restitution=0.8 |" in card
    # The card's zip recipe works as written.
    import zarr

    opened = xr.open_zarr(zarr.storage.ZipStore(lab_publication / "atlas.zarr.zip", mode="r"))
    assert opened.label.shape == xr.open_zarr(lab_publication / "atlas.zarr").label.shape


def test_an_organisation_is_no_person_and_stac_says_what_it_holds(lab_publication):
    """Item 5: DataCite nameType and ACDD creator_type follow what the creator is; the STAC bbox is explained,
    and STAC's orbit dimension lists the codes the store's orbit coordinate holds."""
    import xarray as xr

    from basin_atlas.publication.stac import SPATIAL_EXTENT_NOTE

    record = json.loads((lab_publication / "datacite.json").read_text())
    assert [(c["name"], c.get("nameType")) for c in record["creators"]] == [("Test Lab", "Organizational"),
                                                                             ("Ada Lovelace", "Personal")]
    dataset = xr.open_zarr(lab_publication / "atlas.zarr")
    assert dataset.attrs["creator_type"] == "institution, person"
    assert dataset.attrs["creator_name"] == "Test Lab, Ada Lovelace"
    collection = json.loads((lab_publication / "stac" / "collection.json").read_text())
    assert SPATIAL_EXTENT_NOTE in collection["description"]
    assert collection["cube:dimensions"]["orbit"]["values"] == dataset.orbit.values.tolist()
    assert "1 P11" in collection["cube:dimensions"]["orbit"]["description"]
    from basin_atlas.publication.metadata import parse_creator

    assert parse_creator("Bob <bob@example.org>").kind is None  # not guessed: DataCite then omits nameType
    with pytest.raises(basin_atlas.BasinAtlasError, match="an ORCID iD names a person"):
        parse_creator("Lab (organisation) <0000-0002-1825-0097>")


@pytest.fixture
def plain_http_server(lab_publication):
    """``python -m http.server``'s handler (no range requests) serving the publication on 127.0.0.1."""
    import functools
    import http.server
    import threading

    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(lab_publication))
    handler.log_message = lambda *args: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def test_a_server_without_range_requests_is_named_as_the_cause(plain_http_server):
    """Item 5: the zip over `python -m http.server` fails with one line naming the server, not a checksum error."""
    pytest.importorskip("aiohttp")
    from basin_atlas.atlas.stores import ignores_range_requests

    url = f"zip::{plain_http_server}/atlas.zarr.zip"
    assert ignores_range_requests(url) == f"{plain_http_server}/atlas.zarr.zip"
    with pytest.raises(basin_atlas.BasinAtlasError, match=r"the HTTP server ignores byte-range requests \(it answered "
                                                            r"'Range: bytes=0-0' .* `python -m http.server` does not"):
        basin_atlas.open(url)
    assert ignores_range_requests("/some/local/atlas.zarr") is None


# ------------------------------------------------------------------ item 6: packaging without noise


@pytest.mark.slow  # builds the wheel in an isolated environment (pip fetches setuptools>=77 the first time)
def test_the_wheel_builds_without_a_warning_and_its_metadata_is_clean(tmp_path):
    """Item 6: zero setuptools warnings (PEP 639 licence, no licence classifier, specs installed as package data),
    an SPDX License-Expression instead of the licence text, a Homepage URL, and every built-in spec inside."""
    import zipfile
    from email.parser import Parser

    source = tmp_path / "source"
    shutil.copytree(REPOSITORY, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "*.egg-info", "*.zarr", "__pycache__", ".hypothesis", ".pytest_cache"))
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPATH")}
    result = subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(tmp_path / "dist"), str(source)],
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    output = result.stdout + result.stderr
    noise = [line for line in output.splitlines()
             if re.search(r"warn|deprecat|would be ignored", line, re.IGNORECASE)]
    assert not noise, "\n".join(noise)
    (wheel,) = (tmp_path / "dist").glob("basin_atlas-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        metadata_name = next(name for name in names if name.endswith(".dist-info/METADATA"))
        metadata = Parser().parsestr(archive.read(metadata_name).decode())
    assert metadata["License-Expression"] == "MIT" and metadata["License"] is None
    assert not [value for value in metadata.get_all("Classifier") if value.startswith("License ::")]
    assert "Homepage, https://github.com/basin-atlas/basin-atlas" in metadata.get_all("Project-URL")
    assert any(name.endswith(".dist-info/licenses/LICENSE") for name in names)
    specs = {Path(name).name for name in names if name.startswith("basin_atlas/workflows/specs/")}
    assert specs == {path.name for path in (REPOSITORY / "workflows" / "specs").glob("*.toml")}


# ------------------------------------------------------------------ item 4: the C header's how-to compiles


def test_the_c_header_howto_compiles_and_runs_as_written(small_store, tmp_path):
    """Item 4: docs/howto/c-header.md's tables.c and controller.c, built with its commands against an exported
    header, print the units and the label, steps and margin the atlas holds at the state."""
    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler on PATH")
    page = (REPOSITORY / "docs" / "howto" / "c-header.md").read_text()
    tables_c, controller_c = re.findall(r"```c\n(.*?)```", page, re.S)
    (tmp_path / "tables.c").write_text(tables_c)
    (tmp_path / "controller.c").write_text(controller_c)
    result = CliRunner().invoke(main, ["export", str(small_store), "--format", "c-header", "--c-storage", "extern",
                                       "--restitution", "0.8", "--out", str(tmp_path / "basin_slice.h")])
    assert result.exit_code == 0, result.output
    commands = re.findall(r"```bash\n(cc .*?)```", page, re.S)[0].strip().splitlines()
    for command in commands:
        subprocess.run([compiler if word == "cc" else word for word in command.split()] + ["-Werror"] * (" -c " in command),
                       check=True, cwd=tmp_path, capture_output=True)
    output = subprocess.run(["./controller"], cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    atlas_slice = basin_atlas.open(small_store).slice(restitution=0.8)
    x0, dx, v0, dv = atlas_slice.grid
    i, j = int((0.1 - x0) / dx + 0.5), int((-0.5 - v0) / dv + 0.5)
    steps = basin_atlas.open(small_store).dataset.steps.sel(restitution=0.8).squeeze().transpose("x", "v").values
    lines = output.splitlines()
    assert lines[0] == "state x = 0.1 m, v = -0.5 m/s"
    assert lines[1] == (f"label {atlas_slice.labels[i, j]} after {steps[i, j]} impacts, "
                        f"P11 margin {atlas_slice.margin('P11', 1)[i, j]} cells")
    member, unknown = atlas_slice.classify_one(0.1, -0.5, orbit="P11", method="ra")
    assert lines[2] == f"switch now: {int(member and not unknown and atlas_slice.margin('P11', 2)[i, j] >= 2)}"


# ------------------------------------------------------------------ item 9: labelled figures


def test_fig_4_3_has_a_legend_of_its_shades_and_says_what_w_is():
    """Item 9: impact_basins.png names its three shades and defines w = Δv⁻/g."""
    pytest.importorskip("matplotlib")
    from basin_atlas.atlas.figures import impact_basins_figure
    from basin_atlas.atlas.stability import ImpactBasin

    iterations = np.array([[-3, -1, 4], [0, -2, 12]], dtype=np.int64)  # not an impact, not converged, converged
    basin = ImpactBasin(orbit="P11", point=None, taus=np.array([-0.01, 0.01]), ws=np.array([-0.01, 0.0, 0.01]),
                        iterations=iterations, windows=np.zeros(1), epsilon=0.02)
    figure = impact_basins_figure([basin], [5])
    (axes,) = figure.axes
    assert axes.get_ylabel() == "w = Δv⁻ / g [s]" and axes.get_xlabel() == "τ = t − t̄ [s]"
    legend = [text.get_text() for text in figure.legends[0].get_texts()]
    assert legend == ["not an impact (the ball does not approach the paddle)", "not converged within the iterations",
                      "converged", "the orbit's impact"]
    drawn = np.ma.filled(np.asarray(axes.images[0].get_array(), dtype=float).T, np.nan)
    assert np.isnan(drawn[0, 0]) and drawn[0, 1] == 0 and drawn[0, 2] == 1 and drawn[1, 2] == 0  # 12 > 5 iterations
    assert "w = Δv⁻/g" in figure.get_suptitle()


def test_feasibility_figure_says_apexes_are_absolute_positions():
    """Item 9: feasibility.png says that P21's apex is an absolute position that can lie below 0."""
    pytest.importorskip("matplotlib")
    from basin_atlas.atlas.feasibility import FEASIBILITY_KEYS, feasibility_study
    from basin_atlas.atlas.figures import feasibility_figure
    from basin_atlas.atlas.study_spec import parse_study_spec

    result = feasibility_study(parse_study_spec("[feasibility]\nfrequencies = 3\ndrops = 60\n",
                                                {"feasibility": FEASIBILITY_KEYS}))
    top = feasibility_figure(result.dataset).axes[0]
    assert top.get_ylabel() == "apex position x [m] (0: the nominal impact point)"
    notes = [text.get_text() for text in top.texts]
    assert any("P21's lower apex can lie below 0" in note for note in notes), notes


def test_the_plot_command_prints_the_figure_path_and_size(small_store, tmp_path, monkeypatch):
    """Item 9: `basin-atlas plot` says where the figure is and how big; --show without a display says so."""
    pytest.importorskip("matplotlib")
    monkeypatch.setattr("matplotlib.get_backend", lambda: "agg")  # a headless session, even where a display is
    out = tmp_path / "basins.png"
    result = CliRunner().invoke(main, ["plot", str(small_store), "--out", str(out), "--restitution", "0.8", "--show"])
    assert result.exit_code == 0, result.output
    size = out.stat().st_size
    assert f"wrote {out.resolve()} ({size / 1024:.0f} KiB)" in result.stdout
    assert "--show: matplotlib's backend is" in result.stderr and "open the file instead" in result.stderr
