"""Basin figures like thesis Fig. 3.3: the orbit each switching state (x, v) leads to.

Two layouts over one 2-D ``label`` slice (dims ``x``, ``v``):

- ``"map"``: one categorical map, a colour per label, with a legend that names every label shown;
- ``"panels"``: one panel per orbit as in the thesis (P13 as the union of its three phases,
  P12A, P12B, P11, P21), the basin in red and the rest of the set R in green, OUTSIDE in white.

Figures are built with :class:`matplotlib.figure.Figure`, not pyplot: no backend is selected and no
global figure registry is touched, so importing this module leaves the user's backend alone;
``figure.savefig(path)`` works without a display, and a notebook shows the returned figure.
"""

from __future__ import annotations

import textwrap

import numpy as np
import xarray as xr
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ..kernels import labels as L
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES, THESIS_ORBITS, orbit_codes

__all__ = ["LABEL_COLOURS", "THESIS_PANELS", "plot_basins"]

#: A colour per label code (MODEL.md section 4).
LABEL_COLOURS = {
    L.OUTSIDE: "#ffffff",
    L.UNRESOLVED: "#7f7f7f",
    L.P11: "#1f77b4",
    L.P12A: "#ff7f0e",
    L.P12B: "#ffbb78",
    L.P13A: "#2ca02c",
    L.P13B: "#98df8a",
    L.P13C: "#006400",
    L.P21: "#d62728",
    L.OTHER: "#9467bd",
    L.REST: "#8c564b",
    L.TOO_HIGH: "#e377c2",
}
#: The orbits of the thesis's Fig. 3.3 panels (a)-(e): :data:`kernels.labels.THESIS_ORBITS`.
THESIS_PANELS = THESIS_ORBITS
_BASIN, _REST, _OUTSIDE = "#d62728", "#98df8a", "#ffffff"


def plot_basins(basin: xr.DataArray, *, layout: str = "map", title: str | None = None) -> Figure:
    """Draw a 2-D label slice; x [m] on the horizontal axis, v [m/s] on the vertical one.

    Args:
        basin: int8 labels with dims ``("x", "v")`` and their coordinates (e.g.
            ``ds.label.sel(phase=0.75, restitution=0.8).squeeze()``, which keeps the selected values as
            scalar coordinates for the title).
        layout: ``"map"`` (one categorical map) or ``"panels"`` (one panel per orbit, thesis style).
        title: figure title; defaults to a description of the selection from scalar coordinates.

    Returns:
        The matplotlib figure (save it with ``fig.savefig(path)``).
    """
    if set(basin.dims) != {"x", "v"}:
        raise BasinAtlasError(f"basin has dims {basin.dims}; select one slice first so that only ('x', 'v') remain")
    basin = basin.transpose("x", "v")
    labels = np.asarray(basin.values)
    extent = (float(basin.x[0]), float(basin.x[-1]), float(basin.v[0]), float(basin.v[-1]))
    if layout == "map":
        figure = _categorical_map(labels, extent)
    elif layout == "panels":
        figure = _orbit_panels(labels, extent)
    else:
        raise BasinAtlasError(f"layout={layout!r} is not valid; choose 'map' or 'panels'")
    figure.suptitle(title or _describe(basin), fontsize="medium")
    return figure


def _draw(axes, image, extent, **options) -> None:
    # labels are indexed [x, v]; imshow wants rows = vertical axis = v.
    axes.imshow(image.T, origin="lower", extent=extent, aspect="auto", interpolation="nearest", **options)
    axes.set_xlabel("ball position x [m]")
    axes.set_ylabel("ball velocity v [m/s]")


def _categorical_map(labels: np.ndarray, extent) -> Figure:
    codes = sorted(LABEL_COLOURS)
    colours = ListedColormap([LABEL_COLOURS[code] for code in codes])
    norm = BoundaryNorm(np.arange(codes[0] - 0.5, codes[-1] + 1.5), colours.N)
    figure = Figure(figsize=(8, 6), layout="constrained")
    axes = figure.subplots()
    _draw(axes, labels, extent, cmap=colours, norm=norm)
    present = np.unique(labels)
    handles = [Patch(facecolor=LABEL_COLOURS[code], edgecolor="black", label=LABEL_NAMES[code])
               for code in codes if code in present]
    axes.legend(handles=handles, title="orbit / label", loc="center left", bbox_to_anchor=(1.01, 0.5))
    return figure


def _orbit_panels(labels: np.ndarray, extent) -> Figure:
    figure = Figure(figsize=(4 * len(THESIS_PANELS), 4.5), layout="constrained")
    axes_row = figure.subplots(1, len(THESIS_PANELS), sharey=True)
    colours = ListedColormap([_OUTSIDE, _REST, _BASIN])
    for letter, (axes, orbit) in zip("abcde", zip(axes_row, THESIS_PANELS)):
        image = np.where(labels == -1, 0, np.where(np.isin(labels, orbit_codes(orbit)), 2, 1))
        _draw(axes, image, extent, cmap=colours, vmin=0, vmax=2)
        axes.set_title(f"({letter}) basin of {orbit}")
    handles = [Patch(facecolor=_BASIN, label="in the basin"), Patch(facecolor=_REST, label="elsewhere in R"),
               Patch(facecolor=_OUTSIDE, edgecolor="black", label="outside R")]
    figure.legend(handles=handles, loc="outside lower center", ncols=3)
    return figure


def _describe(basin: xr.DataArray) -> str:
    scalars = [f"{name} = {float(coord):g}" for name, coord in basin.coords.items()
               if coord.ndim == 0 and np.issubdtype(coord.dtype, np.number)]
    return "\n".join(["Basins of attraction", *textwrap.wrap(", ".join(scalars), 90)])
