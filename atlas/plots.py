"""Basin figures like thesis Fig. 3.3: the orbit each switching state (x, v) leads to.

Two layouts over one 2-D ``label`` slice (dims ``x``, ``v``):

- ``"map"``: one categorical map, a colour per label, with a legend that names every label shown;
- ``"panels"``: one panel per orbit as in the thesis (P13 as the union of its three phases,
  P12A, P12B, P11, P21), the basin in red and the rest of the set R in green, OUTSIDE in white.

:func:`plot_basins` follows xarray's convention: it draws into ``ax=`` (an Axes, or for ``"panels"`` a
sequence of five) and returns the Axes; without ``ax`` it draws into a new pyplot figure, so the plot
shows inline in Jupyter and in a ``plt.show()`` window like any pyplot plot.  :func:`basin_figure` is the
file writers' twin: a :class:`matplotlib.figure.Figure` made without pyplot (no backend chosen, no global
figure registry touched, so headless nodes can ``savefig``).  Figures made without pyplot here and in
:mod:`atlas.figures` are :func:`inline_figure` objects, which show as PNG when a notebook displays one.

matplotlib (the ``[plots]`` extra) is imported inside the functions, so that the query-only core
(:meth:`AtlasSlice.plot <atlas.atlas_slice.AtlasSlice.plot>` lives there) never loads it.
"""

from __future__ import annotations

import functools
import io
import textwrap

import numpy as np
import xarray as xr

from ..kernels import labels as L
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES, THESIS_ORBITS, orbit_codes

__all__ = ["BASIN_LAYOUTS", "LABEL_COLOURS", "THESIS_PANELS", "basin_figure", "inline_figure", "plot_basins"]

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
#: The layouts of :func:`plot_basins`.
BASIN_LAYOUTS = ("map", "panels")
_BASIN, _REST, _OUTSIDE = "#d62728", "#98df8a", "#ffffff"
#: Figure sizes [inches] of the two layouts.
_SIZES = {"map": (8, 6), "panels": (4 * len(THESIS_PANELS), 4.5)}
#: Resolution [dots per inch] of a figure shown in a notebook.
_NOTEBOOK_DPI = 100
#: Colours of an [excitation] atlas's own orbit codes 11..127 (MODEL.md 10), cycled.
_EXTRA_COLOURS = ("#17becf", "#bcbd22", "#aec7e8", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5")
#: The non-orbit label names (MODEL.md 4): never a panel.
_NON_ORBITS = frozenset(LABEL_NAMES[code] for code in (L.OUTSIDE, L.UNRESOLVED, L.OTHER, L.REST, L.TOO_HIGH))


@functools.cache
def _inline_figure_class():
    """A :class:`matplotlib.figure.Figure` that a notebook displays as PNG (made once, on first use)."""
    from matplotlib.figure import Figure

    class InlineFigure(Figure):
        """A Figure made without pyplot that Jupyter shows as an image (``_repr_png_``), not as text."""

        def _repr_png_(self):
            buffer = io.BytesIO()
            self.savefig(buffer, format="png", dpi=_NOTEBOOK_DPI)
            return buffer.getvalue()

    return InlineFigure


def inline_figure(**options):
    """A new pyplot-free :class:`matplotlib.figure.Figure` (``options`` as for ``Figure``) that a notebook shows.

    It is not managed by pyplot (saving it selects no backend), and ``display(figure)`` or a cell ending in it
    shows the PNG; a plain ``Figure`` would show as ``<Figure size 800x600 with 1 Axes>``.
    """
    return _inline_figure_class()(**options)


def _check_basin(basin, layout) -> xr.DataArray:
    try:
        import matplotlib  # noqa: F401 - the [plots] extra, asked for by name where it is missing
    except ImportError as error:
        raise ModuleNotFoundError(f"plotting needs matplotlib: pip install 'basin-atlas[plots]' ({error})",
                                  name=error.name) from error
    if not isinstance(basin, xr.DataArray):
        raise BasinAtlasError(f"basin={type(basin).__name__} is not an xarray.DataArray of labels with dims ('x', 'v')")
    if set(basin.dims) != {"x", "v"}:
        raise BasinAtlasError(f"basin has dims {basin.dims}; select one slice first so that only ('x', 'v') remain")
    if layout not in BASIN_LAYOUTS:
        raise BasinAtlasError(f"layout={layout!r} is not valid; choose one of {list(BASIN_LAYOUTS)}")
    return basin.transpose("x", "v")


def _label_names(basin) -> dict[int, str]:
    """Code -> name of the labels ``basin`` may hold: its CF flags when they name an [excitation] atlas's
    own orbits (MODEL.md 10), else MODEL.md 4's."""
    values, meanings = basin.attrs.get("flag_values"), str(basin.attrs.get("flag_meanings", "")).split()
    if values is None or len(meanings) != len(values):
        return dict(LABEL_NAMES)
    return {int(code): name for code, name in zip(values, meanings)}


def _panels(basin) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """(orbit, its codes) of each panel: the thesis's Fig. 3.3 five, or an [excitation] atlas's own orbits."""
    names = _label_names(basin)
    if names == LABEL_NAMES:
        return tuple((orbit, orbit_codes(orbit)) for orbit in THESIS_PANELS)
    return tuple((name, (code,)) for code, name in names.items() if name not in _NON_ORBITS)


def _colour(code: int) -> str:
    """The colour of a label code: :data:`LABEL_COLOURS`, or one of a cycle for an atlas's own codes 11..127."""
    return LABEL_COLOURS.get(code) or _EXTRA_COLOURS[code % len(_EXTRA_COLOURS)]


def _axes_for(layout, figure, panels):
    return figure.subplots() if layout == "map" else figure.subplots(1, panels, sharey=True, squeeze=False)[0]


def plot_basins(basin: xr.DataArray, *, layout: str = "map", title: str | None = None, ax=None):
    """Draw a 2-D label slice into ``ax``; x [m] on the horizontal axis, v [m/s] on the vertical one.

    Args:
        basin: int8 labels with dims ``("x", "v")`` and their coordinates (e.g.
            ``ds.label.sel(phase=0.75, restitution=0.8).squeeze()``, which keeps the selected values as
            scalar coordinates for the title).
        layout: ``"map"`` (one categorical map) or ``"panels"`` (one panel per orbit, thesis style).
        title: the title; defaults to a description of the selection from scalar coordinates.
        ax: where to draw: a matplotlib Axes for ``"map"``, a sequence of five Axes for ``"panels"``; None
            draws into a new pyplot figure (shown inline in notebooks).

    Returns:
        The Axes drawn into (``"panels"``: a numpy array of five), as xarray's ``.plot()`` does; the figure is
        ``axes.figure`` (``axes[0].figure``). It used to return the Figure; :func:`basin_figure` still does.
    """
    basin = _check_basin(basin, layout)
    panels = _panels(basin)
    if ax is None:
        import matplotlib.pyplot as plt

        ax = _axes_for(layout, plt.figure(figsize=_size(layout, panels), layout="constrained"), len(panels))
    labels = np.asarray(basin.values)
    extent = (float(basin.x[0]), float(basin.x[-1]), float(basin.v[0]), float(basin.v[-1]))
    title = title or _describe(basin)
    if layout == "map":
        if isinstance(ax, (list, tuple, np.ndarray)):
            raise BasinAtlasError("layout='map' draws into one Axes; ax= is a sequence (that is for layout='panels')")
        _categorical_map(ax, labels, extent, _label_names(basin))
        ax.set_title(title, fontsize="medium")
        return ax
    axes_row = np.asarray(ax, dtype=object).ravel()
    if axes_row.size != len(panels):
        raise BasinAtlasError(f"layout='panels' draws {len(panels)} panels ({', '.join(name for name, _ in panels)}); "
                              f"ax= holds {axes_row.size} Axes")
    _orbit_panels(axes_row, labels, extent, panels)
    axes_row[0].figure.suptitle(title, fontsize="medium")
    return axes_row


def basin_figure(basin: xr.DataArray, *, layout: str = "map", title: str | None = None):
    """:func:`plot_basins` into a new :func:`inline_figure` (no pyplot): the Figure, for ``figure.savefig(path)``."""
    basin = _check_basin(basin, layout)
    panels = _panels(basin)
    figure = inline_figure(figsize=_size(layout, panels), layout="constrained")
    plot_basins(basin, layout=layout, title=title, ax=_axes_for(layout, figure, len(panels)))
    return figure


def _size(layout, panels) -> tuple[float, float]:
    return _SIZES["map"] if layout == "map" else (4 * max(len(panels), 1), 4.5)


def _draw(axes, image, extent, **options) -> None:
    # labels are indexed [x, v]; imshow wants rows = vertical axis = v.
    axes.imshow(image.T, origin="lower", extent=extent, aspect="auto", interpolation="nearest", **options)
    axes.set_xlabel("ball position x [m]")
    axes.set_ylabel("ball velocity v [m/s]")


def _categorical_map(axes, labels: np.ndarray, extent, names=LABEL_NAMES) -> None:
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    codes = list(range(min(LABEL_COLOURS), max(max(LABEL_COLOURS), *names) + 1))
    colours = ListedColormap([_colour(code) for code in codes])
    norm = BoundaryNorm(np.arange(codes[0] - 0.5, codes[-1] + 1.5), colours.N)
    _draw(axes, labels, extent, cmap=colours, norm=norm)
    present = np.unique(labels)
    handles = [Patch(facecolor=_colour(code), edgecolor="black", label=names.get(code, str(code)))
               for code in codes if code in present]
    axes.legend(handles=handles, title="orbit / label", loc="center left", bbox_to_anchor=(1.01, 0.5))


def _orbit_panels(axes_row, labels: np.ndarray, extent, panels) -> None:
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    colours = ListedColormap([_OUTSIDE, _REST, _BASIN])
    for letter, (axes, (orbit, codes)) in zip("abcdefghijklmnopqrstuvwxyz", zip(axes_row, panels)):
        image = np.where(labels == -1, 0, np.where(np.isin(labels, codes), 2, 1))
        _draw(axes, image, extent, cmap=colours, vmin=0, vmax=2)
        axes.set_title(f"({letter}) basin of {orbit}")
    handles = [Patch(facecolor=_BASIN, label="in the basin"), Patch(facecolor=_REST, label="elsewhere in R"),
               Patch(facecolor=_OUTSIDE, edgecolor="black", label="outside R")]
    axes_row[0].figure.legend(handles=handles, loc="outside lower center", ncols=3)


def _describe(basin: xr.DataArray) -> str:
    scalars = [f"{name} = {float(coord):g}" for name, coord in basin.coords.items()
               if coord.ndim == 0 and np.issubdtype(coord.dtype, np.number)]
    return "\n".join(["Basins of attraction", *textwrap.wrap(", ".join(scalars), 90)])
