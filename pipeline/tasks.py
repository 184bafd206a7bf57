"""The build's task bodies and the eager twin of a tile task: plain functions, no dask.

A task is a function of picklable arguments that reads and writes the store itself and returns
only small results (ids, digests, label counts): :mod:`.schedule` runs it on a dask worker or on
a thread of the in-process pool, and the driver, the ledger's only writer, records the result.

- :func:`tile_task`: compute one tile with ``kernels.simulate_tile`` and write its chunks;
- :func:`rehash_task`: the digests of a row of tiles as decoded from the store (finalize's check);
- :func:`margin_task`: the derived ``margin`` of every orbit over one (parameters, phase) slice.

:func:`compute_tile_eagerly` is a tile task's computation in memory, without a store.
"""

from __future__ import annotations

import concurrent.futures
import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from ..atlas.schema import MARGIN_LIMIT, margin_id
from ..atlas.stores import StoreLocation, open_store_dataset
from ..kernels import (
    LABEL_CODES,
    ORBIT_NAMES,
    ModelParameters,
    SimulationSettings,
    kernels_fingerprint,
    simulate_tile,
)
from ..kernels.errors import BasinAtlasError
from ..kernels.excitation import PiecewiseExcitation
from ..kernels.interpolate import orbit_margin_into, own_basin_margin_in_bands
from ..kernels.piecewise import piecewise_phase_tile_kernel
from ..kernels.sinusoid import harmonic_phase_tile_kernel
from . import store as atlas_store
from .certificates import cached_certificates, tile_certificates
from .chunks import TILE_VARIABLES, read_plane, write_plane, write_tile
from .cluster import inject_test_fault
from .costs import tile_inputs
from .errors import StoreStateError
from .plan import GridSlice, Tile
from .spec import AtlasSpec

__all__ = ["MARGIN_THREADS", "KeptLabels", "compute_tile_eagerly", "margin_task", "rehash_task", "simulate",
           "simulate_excitation",
           "tile_task"]

logger = logging.getLogger(__name__)

#: Threads of one margin task's chunk encoding and hashing (see :func:`margin_task`).
MARGIN_THREADS = 2


def simulate(x, v, parameters: dict, phase: float, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """``kernels.simulate_tile`` on a tile's inputs as :func:`.costs.tile_inputs` gives them (bundles as dicts).

    A certified tile takes its certificates through the caches (:func:`.certificates.cached_certificates`).
    An [excitation] tile (``parameters`` holds its paddle, MODEL.md 10) runs
    ``kernels.sinusoid.harmonic_phase_tile_kernel`` (explicit pieces: ``kernels.piecewise.piecewise_phase_tile_kernel``)
    from t0 = phase T.
    """
    if "excitation" in parameters:
        return simulate_excitation(x, v, parameters, phase, settings)
    params, simulation = ModelParameters(**parameters), SimulationSettings(**settings)
    if simulation.classification == "certified":
        cached_certificates(params, simulation)
    return simulate_tile(x, v, params, phase, simulation)


def simulate_excitation(x, v, parameters: dict, phase: float, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """An [excitation] tile's ``label`` (int8) and ``steps`` (int16): balls at (x [m], v [m/s]) at t0 = phase T."""
    paddle, simulation = parameters["excitation"], SimulationSettings(**settings)
    x, v = np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64)
    label = np.empty((x.size, v.size), dtype=np.int8)
    steps = np.empty((x.size, v.size), dtype=np.int16)
    # MODEL.md 10: an explicit piecewise parabola's impacts are the pieces' exact roots (kernels.piecewise)
    kernel = piecewise_phase_tile_kernel if isinstance(paddle, PiecewiseExcitation) else harmonic_phase_tile_kernel
    kernel(x, v, paddle.kernel_args(), simulation.kernel_args(), paddle.gravity, float(parameters["restitution"]),
           np.ascontiguousarray(parameters["catalogue"]), float(phase) * paddle.period, label, steps)
    return label, steps


def compute_tile_eagerly(spec: AtlasSpec, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
    """One tile's ``label`` (int8) and ``steps`` (int16) in memory: the eager twin of a tile task.

    Args:
        spec: the atlas's :class:`AtlasSpec`.
        tile: one :class:`Tile` of ``TilePlan.from_spec(spec)``.

    Returns:
        ``(label, steps)``, arrays of the tile's shape (x, v).
    """
    return simulate(*tile_inputs(spec, tile))


class KeptLabels:
    """The label blocks an in-process build's tile tasks wrote, kept for their slices' margin tasks.

    A slice's margin task takes them (one plane in memory per unfinished slice, bounded by the
    in-process size rule of :mod:`.schedule`) instead of reading back what was just written: on
    an object store that is a GET per tile. Tiles of an earlier run are not here; their slices are
    read from the store. Only tasks that run in the driver's process share one: a dask build
    passes none. Tile tasks on several threads add to it at once (single dict operations, atomic
    under the GIL).
    """

    def __init__(self):
        self._slices: dict[str, dict[tuple[int, int], np.ndarray]] = {}

    def keep(self, tile: Tile, label: np.ndarray) -> None:
        """Keep the label block ``tile``'s task wrote."""
        slice_id = tile.grid_slice.slice_id
        self._slices.setdefault(slice_id, {})[(tile.x_start, tile.v_start)] = label

    def take(self, grid_slice: GridSlice, shape: tuple[int, int]) -> np.ndarray | None:
        """The slice's labels assembled from the kept blocks (and forgotten here), or None if any block is not kept."""
        blocks = self._slices.pop(grid_slice.slice_id, None)
        if not blocks or sum(block.size for block in blocks.values()) != shape[0] * shape[1]:
            return None
        labels = np.empty(shape, dtype=np.int8)
        for (x_start, v_start), block in blocks.items():
            labels[x_start:x_start + block.shape[0], v_start:v_start + block.shape[1]] = block
        return labels


def tile_task(store: StoreLocation, tile: Tile, inputs: tuple, expected_kernels: str,
              simulate_function: Callable | None = None, kept: KeptLabels | None = None) -> dict[str, Any]:
    """Compute one tile, write its chunks, return its id, digest and label counts.

    Args:
        store: the store's location.
        tile: the tile.
        inputs: its :func:`.costs.tile_inputs`.
        expected_kernels: the driver's :func:`kernels.kernels_fingerprint`; a worker with other
            kernels refuses the task before writing anything.
        simulate_function: replaces :func:`simulate` (same signature), to measure the driver
            without computing tiles.
        kept: an in-process build's :class:`KeptLabels`, which gets the tile's labels.
    """
    if kernels_fingerprint() != expected_kernels:
        # A worker running other kernel code must not write into this atlas at all.
        raise StoreStateError(
            f"worker kernels fingerprint {kernels_fingerprint()!r} differs from the driver's {expected_kernels!r}; "
            "install the same basin-atlas version on every worker"
        )
    atlas_store.check_worker_sees_store(store)
    inject_test_fault(tile.tile_id)
    # A worker without the certificates reads them from the template rather than proving them again.
    tile_certificates(lambda: open_store_dataset(store.url, consolidated=False, storage_options=store.storage_options)[0],
                      tile.parameter_index, inputs[2], inputs[4])
    label, steps = (simulate_function or simulate)(*inputs)
    written = write_tile(store, tile, label, steps)
    if kept is not None:  # an in-process build: its slice's margin takes the labels from here
        kept.keep(tile, label)
    result = {"tile": tile.tile_id, "hash": atlas_store.digest(label, steps), "counts": atlas_store.label_counts(label)}
    if written is not None and store.remote:  # checked against the objects' ETags at finalize, not read back
        result["chunk_md5"] = written
    return result


def rehash_task(store: str, tiles: list[Tile]) -> list[tuple[str, str]]:
    """The digests of a row of tiles (same slice and x block) as decoded from the store.

    The row's chunks are read as one batch per variable (one concurrent request batch on an
    object store), then each tile's block is hashed. A chunk that does not decode gives its tile
    the digest :data:`.store.UNDECODABLE`, so finalize computes that tile again instead of failing the build.
    """
    first = tiles[0]
    v_blocks = [tile.v_block for tile in tiles]
    if v_blocks != list(range(v_blocks[0], v_blocks[0] + len(tiles))):  # not one contiguous row: tile by tile
        return [digest for tile in tiles for digest in rehash_task(store, [tile])]
    shape = (first.x_stop - first.x_start, max(t.v_stop for t in tiles) - first.v_start)
    try:
        rows = [read_plane(store, name, first.chunk_coords[:-2], shape, origin=first.chunk_coords[-2:])
                for name in TILE_VARIABLES]
    except BasinAtlasError:
        if len(tiles) > 1:
            return [digest for tile in tiles for digest in rehash_task(store, [tile])]
        return [(first.tile_id, atlas_store.UNDECODABLE)]
    return [(tile.tile_id, atlas_store.digest(*(row[:, tile.v_start - first.v_start:tile.v_stop - first.v_start]
                                               for row in rows)))
            for tile in tiles]


def margin_task(store: str, grid_slice: GridSlice, shape: tuple[int, int],
                kept: KeptLabels | None = None, orbits: tuple[tuple[str, int], ...] | None = None
                ) -> list[tuple[str, str]]:
    """The ``margin`` of every orbit over one (parameters, phase) slice; returns (id, digest) per orbit.

    ``orbits``: (name, code) of the atlas's ``orbit`` dimension (``TilePlan.orbits``); None: the thesis's.

    One task per slice reads the labels once (from ``kept`` when its tiles left them there); it is
    the only writer of that slice's margin chunks. A label chunk that does not decode gives every
    orbit the digest :data:`.store.UNDECODABLE`: the re-hash finds the same tile damaged, and finalize computes
    it and this slice's margin again.
    """
    leading = grid_slice.index
    orbits = orbits if orbits is not None else tuple((name, LABEL_CODES[name]) for name in ORBIT_NAMES)
    try:
        labels = kept.take(grid_slice, shape) if kept is not None else None
        if labels is None:
            labels = read_plane(store, "label", leading, shape)
    except BasinAtlasError as error:
        logger.warning("margin of slice %s not computed: %s", grid_slice.slice_id, error)
        return [(margin_id(orbit, grid_slice.slice_id), atlas_store.UNDECODABLE) for orbit, _ in orbits]
    own = None  # set below, before any write runs

    def write(position: int) -> tuple[str, str]:
        # Orbit codes are single label codes: its margin is the own-label margin where the label is its code.
        margin = np.empty_like(own)
        orbit_margin_into(labels, own, np.int8(orbits[position][1]), margin)
        write_plane(store, "margin", (position, *leading), margin)
        return margin_id(orbits[position][0], grid_slice.slice_id), atlas_store.digest(margin)

    # The kernels, zstd and sha256 release the GIL: the seven orbits' margins are expanded, encoded
    # and hashed on MARGIN_THREADS threads. A slice's margin waits for its last tile, so at the end
    # of a build it is the one task left running.
    with concurrent.futures.ThreadPoolExecutor(MARGIN_THREADS, thread_name_prefix="basin-atlas-margin") as pool:
        # The one raster pass in row bands on the same threads (a band per thread, for slices of
        # at least 2 x MARGIN_LIMIT rows a band).
        own = own_basin_margin_in_bands(labels, MARGIN_LIMIT, MARGIN_THREADS, pool.map)
        return list(pool.map(write, range(len(orbits))))
