"""The opened atlas and its queries: which basin does a measured state (x, v) lie in?

``atlas.open(store)`` returns an :class:`Atlas`.  It selects a 2-D (x, v) label slice by parameter
and phase values (:func:`atlas.schema.selection_index`), loads it lazily through a bounded LRU
cache, and runs the interpolation classifiers of MODEL.md section 6 (``kernels.interpolate``) over it
(the example needs a built atlas store, so it is not run as a doctest):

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
:mod:`kernels.interpolate`.  One slice and its classifiers are :mod:`atlas.atlas_slice`; the
classifiers' options are :mod:`atlas.options`.
"""

import collections
import logging
import os
import threading

import numpy as np
import xarray as xr

from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES
from ..kernels.params import check_int
from .atlas_slice import AtlasSlice
from .options import CA_THICKNESS_FRACTION, DEFAULT_OPTIONS, QueryOptions, query_options
from .schema import DIMS as ATLAS_DIMS
from .schema import LABEL_FILL, atlas_dims, atlas_orbits, selection_index, stored_label_names
from .stores import (
    METADATA_ADVICE,
    check_label_dtype,
    decoded_or_named,
    ignoring_build_files,
    is_url,
    open_store_dataset,
    reader_store,
    reading_store,
    store_error,
)

#: The query surface in one import: the opened atlas, its slices (:mod:`atlas.atlas_slice`) and the
#: classifiers' options (:mod:`atlas.options`).
__all__ = ["Atlas", "AtlasSlice", "CA_THICKNESS_FRACTION", "DEFAULT_OPTIONS", "QueryOptions", "open_atlas",
           "query_options"]

logger = logging.getLogger(__name__)

#: Everything a query selects to get one (x, v) slice: the five parameters and the phase.
SELECTION_DIMS = ATLAS_DIMS[:6]

DEFAULT_CACHE_SIZE = 16

#: Relative deviation from x0 + i*dx tolerated in a grid coordinate.
_UNIFORM_TOLERANCE = 1e-6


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
        reader, consolidated = open_store_dataset(target, storage_options=storage_options)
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
        # The thesis's eight dimensions in any order, or an [excitation] atlas's own (MODEL.md 10),
        # read from the store: (parameters..., phase, x, v).
        if sorted(dims) != sorted(ATLAS_DIMS):
            try:
                dims = atlas_dims(dataset)
            except BasinAtlasError:
                raise BasinAtlasError(f"'label' has dimensions {dims}; an atlas has {ATLAS_DIMS}") from None
            self._selection_dims = dims[:-2]
            self._orbits = dict(atlas_orbits(dataset))
        else:
            self._selection_dims, self._orbits = SELECTION_DIMS, None
        self._label_names = stored_label_names(dataset) if self._orbits is not None else LABEL_NAMES
        check_label_dtype(dataset["label"].dtype, self._location)
        atlas_dimensions = ATLAS_DIMS if self._orbits is None else dims
        if "margin" in dataset.data_vars:
            margin_dims = tuple(dataset["margin"].dims)
            if sorted(margin_dims) != sorted(("orbit",) + atlas_dimensions) or dataset["margin"].dtype != np.int8:
                raise BasinAtlasError(
                    f"'margin' has dimensions {margin_dims} and dtype {dataset['margin'].dtype}; "
                    f"expected int8 over {('orbit',) + atlas_dimensions}"
                )
        with reading_store(self._location, "the selection coordinates"):
            self._selection_values = {name: np.asarray(dataset[name].values) for name in self._selection_dims}
        for name, values in self._selection_values.items():
            if not np.all(np.isfinite(values)):
                raise BasinAtlasError(f"store={self._location!r}: the {name!r} coordinate has non-finite values: its "
                                      f"chunk is missing or damaged: {METADATA_ADVICE.format(store=self._location)}")
        self._x = _uniform_axis(dataset, "x", self._location)
        self._v = _uniform_axis(dataset, "v", self._location)
        self._slices = collections.OrderedDict()
        self._lock = threading.Lock()

    @property
    def location(self) -> str:
        """Where the atlas was opened from: the path or URL given to :func:`open_atlas`, as a string
        (``"<dataset>"`` for an atlas made from a Dataset without one)."""
        return self._location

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

    @property
    def selection_dims(self) -> tuple[str, ...]:
        """The selection axes, in storage order: the parameter dimensions, then ``phase`` (read from the store)."""
        return self._selection_dims

    @property
    def orbits(self) -> dict[str, int] | None:
        """name -> label code of an [excitation] atlas's own orbits (MODEL.md 10); None for the thesis's."""
        return None if self._orbits is None else dict(self._orbits)

    def _index(self, phase, parameters):
        """Integer position along each selection axis (:func:`atlas.schema.selection_index`, the one rule)."""
        parameter_dims = self._selection_dims[:-1]
        unknown = sorted(set(parameters) - set(parameter_dims))
        if unknown:
            raise BasinAtlasError(
                f"unknown parameter keyword(s) {unknown}; valid ones are {list(parameter_dims)} and phase"
            )
        requested = dict(parameters, phase=phase)
        return tuple(selection_index(name, self._selection_values[name], requested.get(name))
                     for name in self._selection_dims)

    def selection_values(self, name):
        """The coordinate values (floats) of selection axis ``name`` (a parameter or ``"phase"``)."""
        if name not in self._selection_values:
            raise BasinAtlasError(f"name={name!r} is not a selection axis; valid axes are {list(self._selection_dims)}")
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
        positions = dict(zip(self._selection_dims, index))
        selection = {name: self._selection_values[name][i].item() for name, i in positions.items()}
        logger.debug("loading the label slice at %s", selection)
        raw = self._read("label", positions, f"the label slice at {selection}")
        unwritten = int(np.count_nonzero(np.isnan(raw) if raw.dtype.kind == "f" else raw == LABEL_FILL))
        if unwritten:
            raise BasinAtlasError(
                f"store={self._location!r}: the label slice at {selection} has {unwritten} points never written (fill value "
                f"{LABEL_FILL} or NaN): the atlas is incomplete; resume its build, then `basin-atlas verify` it"
            )
        low, high = min(self._label_names), max(self._label_names)
        if raw.min() < low or raw.max() > high:
            raise BasinAtlasError(
                f"store={self._location!r}: the label slice at {selection} holds codes in [{raw.min()}, {raw.max()}]; "
                f"valid label codes are {low}..{high} (MODEL.md section 4)"
            )
        labels = np.ascontiguousarray(raw, dtype=np.int8)
        stored_margin = None
        if "margin" in self._reader.data_vars:
            margin_variable = self._reader["margin"]
            orbit_names = ORBIT_NAMES if self._orbits is None else tuple(self._orbits)

            def stored_margin(orbit):
                with reading_store(self._location, f"the stored {orbit} margin at {selection}"):
                    array = margin_variable.isel(orbit=orbit_names.index(orbit), **positions).transpose("x", "v").values
                if array.min() < 0:
                    raise BasinAtlasError(
                        f"store={self._location!r}: the stored {orbit} margin at {selection} has negative values (never written); "
                        "finalize the atlas again"
                    )
                return np.ascontiguousarray(array, dtype=np.int8)

        return AtlasSlice(labels, self._x, self._v, selection, stored_margin, self._orbits)

    def _read(self, name, positions, what):
        """The (x, v) slice of variable ``name`` at ``positions``; a damaged chunk is named in one clear line."""
        variable = self._reader[name]
        return decoded_or_named(self._location, name, variable.dims, positions, what,
                                lambda: variable.isel(positions).transpose("x", "v").values)

    def plot(self, *, layout="map", ax=None, title=None, phase=None, **parameters):
        """Draw the basins of one slice (:meth:`AtlasSlice.plot`); returns the Axes (an array for ``"panels"``).

        ``phase`` and the parameter keywords select the slice (see :class:`Atlas`); an axis of length 1
        needs none.  Without ``ax`` the plot goes into a new pyplot figure, so a notebook shows it inline.

        >>> open_atlas("reference.zarr").plot(layout="panels")   # doctest: +SKIP
        """
        return self.slice(phase=phase, **parameters).plot(layout=layout, ax=ax, title=title)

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

