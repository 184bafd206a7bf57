"""One 2-D (x, v) label slice of an opened atlas and its classifiers: the real-time query object.

The rules of the classifiers (cells, weights, the CA reading, "unknown", how RA relates to the
margin) are documented once, in :mod:`kernels.interpolate`; this module validates states and
options and hands arrays to those kernels.
"""

import logging
import math
import numbers
import threading

import numpy as np
import xarray as xr

from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import (
    MARGIN,
    MAX_MARGIN,
    MEMBER,
    UNKNOWN,
    basin_margin,
    classify_batch,
    classify_one,
    membership_table,
    predict_batch,
    predict_one,
)
from ..kernels.labels import ORBIT_NAMES, orbit_codes
from ..kernels.params import check_int
from .compilation import install_compile_notice
from .options import DEFAULT_OPTIONS, MAX_RADIUS, check_method, query_options
from .plots import plot_basins

logger = logging.getLogger(__name__)
install_compile_notice()  # the first query of a fresh install waits seconds on numba: say so

#: Distinct option sets remembered by the scalar fast path before it starts afresh.
_FAST_PATH_CACHE_SIZE = 256


def _states(x, v):
    """x, v as flat contiguous float64 arrays of one shape, and that shape.

    Only real numbers (ints, floats; NaN is a state that classifies as unknown) are states:
    ``None``, bools, strings and complex numbers are refused, not converted.
    """
    arrays = []
    for name, value in (("x", x), ("v", v)):
        try:
            array = np.asarray(value)
        except (TypeError, ValueError):
            array = None
        if array is None or array.dtype.kind not in "iuf":
            raise BasinAtlasError(f"{name}={value!r} is not an array of real numbers [m or m/s]") from None
        arrays.append(array.astype(np.float64, copy=False))
    x_array, v_array = arrays
    if x_array.shape != v_array.shape:
        raise BasinAtlasError(
            f"x and v must have the same shape (one state per element); got x.shape={x_array.shape} "
            f"and v.shape={v_array.shape}"
        )
    return np.ascontiguousarray(x_array.ravel()), np.ascontiguousarray(v_array.ravel()), x_array.shape


def _scalar(name, value):
    """A real scalar state component as a float (NaN allowed: it classifies as unknown)."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:  # an int beyond the float range: refused like any unusable state
            pass
    raise BasinAtlasError(f"{name}={value!r} is not a real number; the single-state call takes one float")


class AtlasSlice:
    """One 2-D (x, v) label slice of an atlas, with its classifiers; the real-time query object.

    Obtain it from :meth:`Atlas.slice`.  Attributes: ``labels`` (int8 (nx, nv)), ``x`` [m] and
    ``v`` [m/s] (grid coordinates), ``selection`` (the parameter and phase values of the slice).
    :meth:`classify_one` and :meth:`predict_one` are the scalar fast paths, for a controller's loop.
    """

    def __init__(self, labels, x, v, selection, stored_margin=None, orbits=None):
        self.labels = labels
        # name -> label code of an [excitation] atlas's own orbits (MODEL.md 10); None: the thesis's (and P13).
        self.orbits = None if orbits is None else dict(orbits)
        self.x, self.x0, self.dx = x
        self.v, self.v0, self.dv = v
        self.grid = (float(self.x0), float(self.dx), float(self.v0), float(self.dv))  # the kernels' grid tuple
        self.selection = dict(selection)
        self._stored_margin = stored_margin  # orbit name -> int8 (nx, nv), or None
        self._cell_diagonal = math.hypot(self.dx, self.dv)
        self._margins = {}
        self._label_margins = {}
        self._no_margin = np.zeros((1, 1), dtype=np.int8)  # stands in where a kernel reads no margin
        self._classify_options = {}
        self._predict_options = {}
        self._lock = threading.Lock()

    def __repr__(self):
        values = ", ".join(f"{name}={value!r}" for name, value in self.selection.items())
        return f"AtlasSlice({values}, shape={self.labels.shape})"

    # --- the slice as data and as a figure -------------------------------------------------

    def to_dataarray(self) -> xr.DataArray:
        """The label slice as an int8 DataArray over ``x`` [m] and ``v`` [m/s], its selection as scalar coordinates."""
        return xr.DataArray(self.labels, dims=("x", "v"), coords={"x": self.x, "v": self.v, **self.selection},
                            name="label")

    def plot(self, *, layout="map", ax=None, title=None):
        """Draw the slice's basins (:func:`atlas.plots.plot_basins`; needs matplotlib, the ``[plots]`` extra).

        Args:
            layout: ``"map"`` (one categorical map) or ``"panels"`` (one panel per orbit, thesis Fig. 3.3).
            ax: the Axes to draw into (five for ``"panels"``); None: a new pyplot figure, shown inline in Jupyter.
            title: the title; defaults to the slice's parameter and phase values.

        Returns:
            The Axes (for ``"panels"`` an array of five), as xarray's ``.plot()`` does.

        >>> atlas.slice(phase=0.75).plot(layout="panels")   # doctest: +SKIP
        """
        return plot_basins(self.to_dataarray(), layout=layout, ax=ax, title=title)

    # --- margins --------------------------------------------------------------------------

    def margin(self, orbit, radius=DEFAULT_OPTIONS.radius):
        """int8 (nx, nv) distance in cells to the edge of ``orbit``'s basin, exact up to ``radius + 1``.

        Read from the store's ``margin`` variable when it has one and it resolves ``radius + 1``
        (a stored margin saturates at some limit; once a value reaches radius + 1, the limit is
        high enough); otherwise computed with ``kernels.interpolate.basin_margin`` (saturating at
        127) and cached.  "P13" (the union) is always computed from the labels.
        """
        codes = self._codes(orbit)
        radius = check_int("radius", radius, 0, MAX_RADIUS)
        if self._stored_margin is not None and orbit in self.orbit_names:
            stored = self._margins.get(("stored", orbit))
            if stored is None:
                array = self._stored_margin(orbit)
                stored = self._margins[("stored", orbit)] = (array, int(array.max(initial=0)))
            array, largest = stored
            if largest >= radius + 1:
                return array
        computed = self._margins.get(orbit)
        if computed is None:
            logger.debug("computing the %s margin of %r", orbit, self)
            computed = self._margins[orbit] = basin_margin(self.labels, membership_table(codes), MAX_MARGIN)
        return computed

    @property
    def orbit_names(self) -> tuple[str, ...]:
        """The atlas's orbits, in storage order: MODEL.md 4's seven, or an [excitation] atlas's own."""
        return ORBIT_NAMES if self.orbits is None else tuple(self.orbits)

    def _codes(self, orbit):
        """The label codes that count as membership of query orbit ``orbit``."""
        if self.orbits is None:
            return orbit_codes(orbit)
        if not isinstance(orbit, str) or orbit not in self.orbits:
            raise BasinAtlasError(f"orbit={orbit!r} is not an orbit of this atlas; valid orbits are {list(self.orbits)}")
        return (self.orbits[orbit],)

    def _orbit_label_margin(self, radius):
        """int8 (nx, nv): at a point labelled with an orbit code, its margin in that orbit's basin."""
        parts = [self.margin(orbit, radius) for orbit in self.orbit_names]
        key = tuple(id(part) for part in parts)  # the parts live in self._margins, so ids are stable
        total = self._label_margins.get(key)
        if total is None:
            # The orbits' margins are nonzero on disjoint sets of points, so the int8 sum is exact.
            total = self._label_margins[key] = np.sum(parts, axis=0, dtype=np.int8)
        return total

    # --- option handling ------------------------------------------------------------------

    def _classify_arguments(self, orbit, method, options):
        """(member table, margin, method id, alpha, thickness, radius) for the kernels."""
        method_id = check_method(method)
        member = membership_table(self._codes(orbit))
        options = query_options(options)
        margin = self.margin(orbit, options.radius) if method_id == MARGIN else self._no_margin
        return member, margin, method_id, options.alpha, options.thickness(self._cell_diagonal), options.radius

    def _predict_arguments(self, method, options):
        """(label margin, method id, alpha, thickness, radius) for the kernels."""
        method_id = check_method(method)
        options = query_options(options)
        label_margin = self._orbit_label_margin(options.radius) if method_id == MARGIN else self._no_margin
        return label_margin, method_id, options.alpha, options.thickness(self._cell_diagonal), options.radius

    def _remember(self, cache, key, arguments):
        """Keep validated kernel ``arguments`` for the scalar fast paths under option set ``key``."""
        try:
            hash(key)
        except TypeError:  # unhashable options (they were valid after all): just do not keep them
            return arguments
        with self._lock:
            if len(cache) >= _FAST_PATH_CACHE_SIZE:
                cache.clear()
            cache[key] = arguments
        return arguments

    # --- queries --------------------------------------------------------------------------

    def classify(self, x, v, *, orbit, method, options=None):
        """Membership of states in ``orbit``'s basin: (member, unknown), bool arrays shaped like x.

        Args:
            x: ball positions [m], array or scalar.  v: velocities [m/s], the same shape.
            orbit: "P11", "P12A", "P12B", "P13A", "P13B", "P13C", "P21", or "P13" (union).
            method: "nna", "waa", "ca", "ra" or "margin" (case-insensitive).
            options: the classifier options, a :class:`QueryOptions` (or a mapping of its fields):
                WAA threshold ``alpha``, CA thickness ``d`` [units of (x [m], v [m/s])], margin
                ``radius`` [cells]; ``None`` means :data:`DEFAULT_OPTIONS`.

        ``member`` is never True where ``unknown`` is (off the grid, NaN, a cell touching OUTSIDE).
        """
        member, margin, method_id, alpha, thickness, radius = self._classify_arguments(orbit, method, options)
        xs, vs, shape = _states(x, v)
        out_member = np.empty(xs.size, dtype=np.bool_)
        out_unknown = np.empty(xs.size, dtype=np.bool_)
        classify_batch(
            self.labels, member, margin, self.grid, xs, vs, method_id, alpha, thickness, radius, out_member, out_unknown
        )
        return out_member.reshape(shape), out_unknown.reshape(shape)

    def predict(self, x, v, *, method, options=None):
        """Per state, the orbit code (MODEL.md section 4, 1..7) the method accepts, or -1: int8 array.

        -1 means no orbit is accepted, or unknown.  When WAA or CA accept two orbits, the rule of
        :mod:`kernels.interpolate` picks one.  Arguments as for :meth:`classify`.
        """
        label_margin, method_id, alpha, thickness, radius = self._predict_arguments(method, options)
        xs, vs, shape = _states(x, v)
        out_code = np.empty(xs.size, dtype=np.int8)
        predict_batch(self.labels, label_margin, self.grid, xs, vs, method_id, alpha, thickness, radius, out_code)
        return out_code.reshape(shape)

    def classify_one(self, x, v, *, orbit, method, options=None):
        """Scalar fast path of :meth:`classify` for one state: (member, unknown) as Python bools.

        The validated kernel arguments are remembered per (orbit, method, options), so a controller
        that passes the same :class:`QueryOptions` object pays for validation once.
        """
        key = (orbit, method, options)
        try:
            member, margin, method_id, alpha, thickness, radius = self._classify_options[key]
        except (KeyError, TypeError):
            arguments = self._classify_arguments(orbit, method, options)
            member, margin, method_id, alpha, thickness, radius = self._remember(self._classify_options, key, arguments)
        if type(x) is not float:
            x = _scalar("x", x)
        if type(v) is not float:
            v = _scalar("v", v)
        status = classify_one(self.labels, member, margin, self.grid, x, v, method_id, alpha, thickness, radius)
        return status == MEMBER, status == UNKNOWN

    def predict_one(self, x, v, *, method, options=None):
        """Scalar fast path of :meth:`predict` for one state: the orbit code as an int, or -1."""
        key = (method, options)
        try:
            label_margin, method_id, alpha, thickness, radius = self._predict_options[key]
        except (KeyError, TypeError):
            arguments = self._predict_arguments(method, options)
            label_margin, method_id, alpha, thickness, radius = self._remember(self._predict_options, key, arguments)
        if type(x) is not float:
            x = _scalar("x", x)
        if type(v) is not float:
            v = _scalar("v", v)
        return predict_one(self.labels, label_margin, self.grid, x, v, method_id, alpha, thickness, radius)
