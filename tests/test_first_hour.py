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
import zipfile
from email.parser import Parser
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
    ]
    notebook = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source) for source in cells])
    nbclient.NotebookClient(notebook, kernel_name=kernel, timeout=300,
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    images = [[output for output in cell.outputs if "image/png" in output.get("data", {})] for cell in notebook.cells]
    assert [len(found) for found in images] == [0, 1, 1, 1, 1], [cell.outputs for cell in notebook.cells]
    # What a bare Figure showed before: its text stand-in, with no image beside it.
    stand_ins = [output for cell in notebook.cells for output in cell.outputs
                 if output.get("data", {}).get("text/plain", "").startswith("<Figure size")
                 and "image/png" not in output.get("data", {})]
    assert not stand_ins, stand_ins
