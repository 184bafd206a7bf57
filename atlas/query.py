"""The opened atlas and its queries: which basin does a measured state (x, v) lie in?

``atlas.open(store)`` returns an :class:`Atlas`.  It selects a 2-D (x, v) label slice by parameter
and phase values (:func:`atlas.schema.selection_index`), loads it lazily through a bounded LRU
cache, and runs the interpolation classifiers of MODEL.md section 6 (``kernels.interpolate``) over it:

>>> atlas = open_atlas("reference.zarr")                          # doctest: +SKIP
>>> member, unknown = atlas.classify(x, v, orbit="P11", method="waa")   # doctest: +SKIP
>>> codes = atlas.predict(x, v, method="ra")                       # doctest: +SKIP
>>> fast = atlas.slice(phase=0.75)                                 # doctest: +SKIP
>>> fast.classify_one(0.1, -0.5, orbit="P11", method="waa")        # doctest: +SKIP
(True, False)

States are the ball's position x [m] and velocity v [m/s] at the switching instant (MODEL.md
section 5).  Methods are "nna", "waa", "ca", "ra" and "margin" (case-insensitive); orbits are
those of MODEL.md section 4 plus "P13", the union of its three phases.  The rules (cells,
weights, the CA reading, "unknown", how RA relates to the margin) are documented once, in
:mod:`kernels.interpolate`.
"""

import collections
import collections.abc
import dataclasses
import logging
import math
import numbers
import os
import threading

import numpy as np
import xarray as xr

from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import (
    MARGIN,
    MAX_MARGIN,
    MEMBER,
    METHOD_IDS,
    UNKNOWN,
    basin_margin,
    classify_batch,
    classify_one,
    membership_table,
    predict_batch,
    predict_one,
)
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES, orbit_codes
from ..kernels.params import check_int, check_range
from .schema import DIMS as ATLAS_DIMS
from .schema import LABEL_FILL, PARAMETER_DIMS, selection_index
from .stores import (
    METADATA_ADVICE,
    check_label_dtype,
    decoded_or_named,
    ignoring_build_files,
    is_url,
    reader_store,
    reading_store,
    store_error,
)

logger = logging.getLogger(__name__)

#: Everything a query selects to get one (x, v) slice: the five parameters and the phase.
SELECTION_DIMS = ATLAS_DIMS[:6]

DEFAULT_CACHE_SIZE = 16

#: Largest margin radius a query may ask: it needs margins of radius + 1 <= 127 (int8).
MAX_RADIUS = MAX_MARGIN - 1
#: Relative deviation from x0 + i*dx tolerated in a grid coordinate.
_UNIFORM_TOLERANCE = 1e-6
#: Distinct option sets remembered by the scalar fast path before it starts afresh.
_FAST_PATH_CACHE_SIZE = 256


def open_atlas(store, *, cache_size=DEFAULT_CACHE_SIZE, storage_options=None):
    """Open an atlas store (local path or fsspec URL such as ``s3://bucket/atlas.zarr``).

    A local path may also be a publication directory (its ``atlas.zarr`` is opened) or the
    publication's ``atlas.zarr.zip``; a remote zip opens as ``zip::https://.../atlas.zarr.zip``.

    Consolidated metadata is used when the store has it, otherwise the store is read directly.
    Slices are read through xarray's lazy indexing straight from zarr, without dask: a
    controller's look-up never builds a graph, and never makes dask import ``distributed`` to look
    for a client. :attr:`Atlas.dataset`, the dask-backed view for analysis, is opened on first use.

    Args:
        store: path or URL of the zarr store.
        cache_size: how many (x, v) label slices stay in memory (LRU), >= 1.
        storage_options: passed to fsspec for URLs (credentials, endpoints).

    Raises:
        BasinAtlasError: there is no atlas at ``store``, or it does not follow the atlas schema.
    """
    cache_size = check_int("cache_size", cache_size, 1)
    location = str(store)
    if not is_url(location) and not os.path.exists(location):
        raise BasinAtlasError(f"store={location!r} does not exist; give the path or URL of an atlas")
    target = reader_store(location)
    try:
        with ignoring_build_files():
            try:
                reader = xr.open_zarr(target, consolidated=True, chunks=None, storage_options=storage_options)
                consolidated = True
            except (KeyError, ValueError) as error:
                logger.debug("no consolidated metadata in %s (%s); reading it unconsolidated", location, error)
                reader = xr.open_zarr(target, consolidated=False, chunks=None, storage_options=storage_options)
                consolidated = False
    except Exception as error:  # noqa: BLE001 - translated to one clear line where it is a store problem
        translated = store_error(location, error)
        if translated is None:
            raise
        raise translated from None

    def open_dataset():
        with ignoring_build_files():
            return xr.open_zarr(target, consolidated=consolidated, storage_options=storage_options)

    logger.info("opened atlas %s", location)
    return Atlas(reader, cache_size=cache_size, open_dataset=open_dataset, location=location)


def _uniform_axis(dataset, name, location="<dataset>"):
    """(coordinate values, origin, spacing) of a uniform, increasing grid axis of the atlas."""
    with reading_store(location, f"the {name!r} coordinate"):
        values = np.asarray(dataset[name].values, dtype=np.float64)
    if values.ndim == 1 and not np.all(np.isfinite(values)):
        raise BasinAtlasError(
            f"store={location!r}: the {name!r} coordinate has {int(np.count_nonzero(~np.isfinite(values)))} "
            f"non-finite value(s): its chunk ({name}/c/0) is missing or damaged: {METADATA_ADVICE.format(store=location)}"
        )
    if values.ndim != 1 or values.size < 2:
        raise BasinAtlasError(f"the atlas axis {name!r} has {values.size} point(s); interpolation needs at least 2")
    origin = float(values[0])
    spacing = (float(values[-1]) - origin) / (values.size - 1)
    deviation = np.max(np.abs(values - (origin + spacing * np.arange(values.size))))
    if not spacing > 0 or not deviation <= _UNIFORM_TOLERANCE * spacing:
        raise BasinAtlasError(
            f"store={location!r}: the atlas axis {name!r} is not a uniform increasing grid (first {origin!r}, last "
            f"{values[-1]!r}, largest deviation from a linspace {deviation!r}); the interpolation kernels need "
            f"x0 + i*dx. A built atlas always has one, so its coordinate chunk ({name}/c/0) is damaged: "
            + METADATA_ADVICE.format(store=location)
        )
    return values, origin, spacing


def _check_method(method):
    """The kernel id of a method name (case-insensitive)."""
    method_id = METHOD_IDS.get(method.lower()) if isinstance(method, str) else None
    if method_id is None:
        raise BasinAtlasError(f"method={method!r} is not a known method; valid methods are {sorted(METHOD_IDS)}")
    return method_id


#: Default CA thickness d as a fraction of a cell's diagonal.  Chosen with the reliability study on
#: the reference atlas (200 trials, atlas.evaluation): d = 0.5 diag made CA less reliable than NNA
#: for every orbit; 0.25 diag puts it between NNA and WAA, as in thesis Table 3.1.
CA_THICKNESS_FRACTION = 0.25


@dataclasses.dataclass(frozen=True)
class QueryOptions:
    """The classifiers' options, validated on construction: the one home of their defaults.

    Attributes:
        alpha: WAA threshold in [0, 1]; a state is a member when A(u) > alpha (the thesis uses 0.8-0.9).
        d: CA thickness (> 0) in the units of (x [m], v [m/s]), or None for
            :data:`CA_THICKNESS_FRACTION` of a cell's diagonal (see :meth:`thickness`).
        radius: margin radius in cells, an integer in [0, 126]; radius 1 equals RA's membership.

    Raises:
        BasinAtlasError: naming the option, its value and the valid range.

    >>> QueryOptions(alpha=0.9).thickness(cell_diagonal=0.04)
    0.01
    """

    alpha: float = 0.85
    d: float | None = None
    radius: int = 1

    def __post_init__(self):
        # Keep the validated values (float, float or None, int), so equal options compare equal.
        set_ = object.__setattr__
        set_(self, "alpha", check_range("alpha", self.alpha, 0.0, 1.0, low_open=False, high_open=False))
        if self.d is not None:
            set_(self, "d", check_range("d", self.d, 0.0, hint="; d is CA's thickness in the units of (x [m], v [m/s])"))
        set_(self, "radius", check_int("radius", self.radius, 0, MAX_RADIUS))

    def thickness(self, cell_diagonal):
        """CA's thickness on a grid whose cells have this diagonal: ``d``, or the default fraction of the diagonal."""
        return CA_THICKNESS_FRACTION * cell_diagonal if self.d is None else self.d


#: The options of every query that is given none.
DEFAULT_OPTIONS = QueryOptions()


def query_options(options):
    """``options`` as a :class:`QueryOptions`: ``None`` gives :data:`DEFAULT_OPTIONS`; a mapping is its fields.

    >>> query_options({"alpha": 0.9}) == QueryOptions(alpha=0.9)
    True
    """
    if options is None:
        return DEFAULT_OPTIONS
    if isinstance(options, QueryOptions):
        return options
    if isinstance(options, collections.abc.Mapping):
        unknown = sorted(set(options) - {field.name for field in dataclasses.fields(QueryOptions)})
        if unknown:
            raise BasinAtlasError(f"options has unknown key(s) {unknown}; valid keys are ['alpha', 'd', 'radius']")
        return QueryOptions(**options)
    raise BasinAtlasError(f"options={options!r} is not a QueryOptions or a mapping of alpha, d and radius")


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
    :meth:`classify_one` and :meth:`predict_one` are the scalar fast paths (about 2 us a call).
    """

    def __init__(self, labels, x, v, selection, stored_margin=None):
        self.labels = labels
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

    # --- margins --------------------------------------------------------------------------

    def margin(self, orbit, radius=DEFAULT_OPTIONS.radius):
        """int8 (nx, nv) distance in cells to the edge of ``orbit``'s basin, exact up to ``radius + 1``.

        Read from the store's ``margin`` variable when it has one and it resolves ``radius + 1``
        (a stored margin saturates at some limit; once a value reaches radius + 1, the limit is
        high enough); otherwise computed with ``kernels.interpolate.basin_margin`` (saturating at
        127) and cached.  "P13" (the union) is always computed from the labels.
        """
        codes = orbit_codes(orbit)
        radius = check_int("radius", radius, 0, MAX_RADIUS)
        if self._stored_margin is not None and orbit in ORBIT_NAMES:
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

    def _orbit_label_margin(self, radius):
        """int8 (nx, nv): at a point labelled with an orbit code, its margin in that orbit's basin."""
        parts = [self.margin(orbit, radius) for orbit in ORBIT_NAMES]
        key = tuple(id(part) for part in parts)  # the parts live in self._margins, so ids are stable
        total = self._label_margins.get(key)
        if total is None:
            # The seven margins are nonzero on disjoint sets of points, so the int8 sum is exact.
            total = self._label_margins[key] = np.sum(parts, axis=0, dtype=np.int8)
        return total

    # --- option handling ------------------------------------------------------------------

    def _classify_arguments(self, orbit, method, options):
        """(member table, margin, method id, alpha, thickness, radius) for the kernels."""
        method_id = _check_method(method)
        member = membership_table(orbit_codes(orbit))
        options = query_options(options)
        margin = self.margin(orbit, options.radius) if method_id == MARGIN else self._no_margin
        return member, margin, method_id, options.alpha, options.thickness(self._cell_diagonal), options.radius

    def _predict_arguments(self, method, options):
        """(label margin, method id, alpha, thickness, radius) for the kernels."""
        method_id = _check_method(method)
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


class Atlas:
    """An opened basin atlas: the xarray Dataset (``.dataset``) and queries over its slices.

    A query selects one (x, v) slice by the coordinate values of the parameter axes
    (keywords ``restitution``, ``apex_height``, ``impact_acceleration``, ``stroke``,
    ``chaos_acceleration``) and ``phase``.  Any of them may be omitted when that axis has length
    1.  Slices are loaded on first use and kept in an LRU cache of ``cache_size`` slices.
    """

    def __init__(self, dataset, *, cache_size=DEFAULT_CACHE_SIZE, open_dataset=None, location=None):
        # Slices are read from ``dataset`` (lazily indexed, no dask, when it comes from open_atlas);
        # ``open_dataset`` gives the dask-backed view that ``.dataset`` shows, made on first use.
        self._reader = dataset
        self._dataset = None if open_dataset is not None else dataset
        self._open_dataset = open_dataset
        self._location = "<dataset>" if location is None else str(location)
        self.cache_size = check_int("cache_size", cache_size, 1)
        if "label" not in dataset.data_vars:
            raise BasinAtlasError(f"the store has no 'label' variable (it has {sorted(dataset.data_vars)}); is it an atlas?")
        dims = tuple(dataset["label"].dims)
        if sorted(dims) != sorted(ATLAS_DIMS):
            raise BasinAtlasError(f"'label' has dimensions {dims}; an atlas has {ATLAS_DIMS}")
        check_label_dtype(dataset["label"].dtype, self._location)
        if "margin" in dataset.data_vars:
            margin_dims = tuple(dataset["margin"].dims)
            if sorted(margin_dims) != sorted(("orbit",) + ATLAS_DIMS) or dataset["margin"].dtype != np.int8:
                raise BasinAtlasError(
                    f"'margin' has dimensions {margin_dims} and dtype {dataset['margin'].dtype}; "
                    f"expected int8 over {('orbit',) + ATLAS_DIMS}"
                )
        with reading_store(self._location, "the selection coordinates"):
            self._selection_values = {name: np.asarray(dataset[name].values) for name in SELECTION_DIMS}
        for name, values in self._selection_values.items():
            if not np.all(np.isfinite(values)):
                raise BasinAtlasError(f"store={self._location!r}: the {name!r} coordinate has non-finite values: its "
                                      f"chunk is missing or damaged: {METADATA_ADVICE.format(store=self._location)}")
        self._x = _uniform_axis(dataset, "x", self._location)
        self._v = _uniform_axis(dataset, "v", self._location)
        self._slices = collections.OrderedDict()
        self._lock = threading.Lock()

    @property
    def reader(self):
        """The atlas as a lazily indexed xarray Dataset without dask: ``isel`` reads only what it selects.

        For streaming over slices (e.g. :func:`atlas.metrics.atlas_metrics`); :attr:`dataset` is the
        dask-backed view for analysis.
        """
        return self._reader

    @property
    def dataset(self):
        """The atlas as an xarray Dataset (lazy, dask-backed)."""
        with self._lock:
            if self._dataset is None:
                self._dataset = self._open_dataset()
        return self._dataset

    def __repr__(self):
        sizes = ", ".join(f"{name}={size}" for name, size in self._reader["label"].sizes.items())
        return f"Atlas({sizes})"

    def _index(self, phase, parameters):
        """Integer position along each selection axis (:func:`atlas.schema.selection_index`, the one rule)."""
        unknown = sorted(set(parameters) - set(PARAMETER_DIMS))
        if unknown:
            raise BasinAtlasError(
                f"unknown parameter keyword(s) {unknown}; valid ones are {list(PARAMETER_DIMS)} and phase"
            )
        requested = dict(parameters, phase=phase)
        return tuple(selection_index(name, self._selection_values[name], requested.get(name))
                     for name in SELECTION_DIMS)

    def selection_values(self, name):
        """The coordinate values (floats) of selection axis ``name`` (a parameter or ``"phase"``)."""
        if name not in self._selection_values:
            raise BasinAtlasError(f"name={name!r} is not a selection axis; valid axes are {list(SELECTION_DIMS)}")
        return [float(value) for value in self._selection_values[name]]

    def slice(self, *, phase=None, **parameters):
        """The :class:`AtlasSlice` at ``phase`` and parameter values (loaded lazily, cached)."""
        index = self._index(phase, parameters)
        with self._lock:
            cached = self._slices.get(index)
            if cached is not None:
                self._slices.move_to_end(index)
                return cached
        loaded = self._load(index)
        with self._lock:
            self._slices[index] = loaded
            self._slices.move_to_end(index)
            while len(self._slices) > self.cache_size:
                self._slices.popitem(last=False)
        return loaded

    def _load(self, index):
        positions = dict(zip(SELECTION_DIMS, index))
        selection = {name: self._selection_values[name][i].item() for name, i in positions.items()}
        logger.debug("loading the label slice at %s", selection)
        raw = self._read("label", positions, f"the label slice at {selection}")
        unwritten = int(np.count_nonzero(np.isnan(raw) if raw.dtype.kind == "f" else raw == LABEL_FILL))
        if unwritten:
            raise BasinAtlasError(
                f"store={self._location!r}: the label slice at {selection} has {unwritten} points never written (fill value "
                f"{LABEL_FILL} or NaN): the atlas is incomplete; resume its build, then `basin-atlas verify` it"
            )
        low, high = min(LABEL_NAMES), max(LABEL_NAMES)
        if raw.min() < low or raw.max() > high:
            raise BasinAtlasError(
                f"store={self._location!r}: the label slice at {selection} holds codes in [{raw.min()}, {raw.max()}]; "
                f"valid label codes are {low}..{high} (MODEL.md section 4)"
            )
        labels = np.ascontiguousarray(raw, dtype=np.int8)
        stored_margin = None
        if "margin" in self._reader.data_vars:
            margin_variable = self._reader["margin"]

            def stored_margin(orbit):
                with reading_store(self._location, f"the stored {orbit} margin at {selection}"):
                    array = margin_variable.isel(orbit=ORBIT_NAMES.index(orbit), **positions).transpose("x", "v").values
                if array.min() < 0:
                    raise BasinAtlasError(
                        f"store={self._location!r}: the stored {orbit} margin at {selection} has negative values (never written); "
                        "finalize the atlas again"
                    )
                return np.ascontiguousarray(array, dtype=np.int8)

        return AtlasSlice(labels, self._x, self._v, selection, stored_margin)

    def _read(self, name, positions, what):
        """The (x, v) slice of variable ``name`` at ``positions``; a damaged chunk is named in one clear line."""
        variable = self._reader[name]
        return decoded_or_named(self._location, name, variable.dims, positions, what,
                                lambda: variable.isel(positions).transpose("x", "v").values)

    def classify(self, x, v, *, orbit, method, options=None, phase=None, **parameters):
        """Membership of states (x [m], v [m/s]) in ``orbit``'s basin: (member, unknown) bool arrays.

        ``phase`` and the parameter keywords select the slice (see :class:`Atlas`); the other
        arguments are those of :meth:`AtlasSlice.classify`.
        """
        return self.slice(phase=phase, **parameters).classify(x, v, orbit=orbit, method=method, options=options)

    def predict(self, x, v, *, method, options=None, phase=None, **parameters):
        """Per state, the MODEL.md section 4 orbit code the method accepts, or -1 (int8 array).

        See :meth:`AtlasSlice.predict`; ``phase`` and the parameter keywords select the slice.
        """
        return self.slice(phase=phase, **parameters).predict(x, v, method=method, options=options)

