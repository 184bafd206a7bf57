"""The build driver: template, bounded window of tile futures, ledger, resume, finalize.

``build(spec, store)`` is the whole workflow (ARCHITECTURE.md "Data flow"):

1. start the executor (:func:`_start_executor`: an in-process thread pool for a small local
   build, else the dask cluster, started on a thread of its own) and, meanwhile, initialize the
   template (``mode="w-"``; an object store's under its lock); take the store's builder lock and,
   on an existing store, check that its spec hash is this spec's;
2. skip the tiles in the ledger, delete stray ``*.partial`` files, and submit one future per
   pending tile in a bounded window fed from ``as_completed``; each task computes its tile with
   ``kernels.simulate_tile``, writes its own chunks and returns only its id, digest and counts;
3. the driver, the ledger's only writer, appends and fsyncs one line per finished tile;
4. finalize, overlapped with the last tiles: each row of tiles is re-hashed from the store as
   soon as it is complete, and each slice's derived ``margin`` computed as soon as its tiles are;
   then the chunk keys are listed against the plan (a tile missing or altered is computed once
   more), the tile-hash manifest is written, and the metadata consolidated last.

The eager twin of a tile task is :func:`compute_tile_eagerly`.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import difflib
import heapq
import itertools
import logging
import math
import os
import shutil
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import CancelledError
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..atlas.schema import MARGIN_LIMIT
from ..kernels import LABEL_CODES, LABEL_NAMES, ORBIT_NAMES, kernels_fingerprint
from ..kernels.errors import BasinAtlasError
from . import store as atlas_store
from .cluster import (
    ANSWER_TIMEOUT,
    EXECUTORS,
    ClusterSpec,
    ClusterWatch,
    available_cores,
    bounded_call,
    dask_client,
    inject_test_fault,
)
from .inprocess import InProcessAsCompleted, InProcessClient
from .ledger import LedgerState, builder_lock, open_ledger
from .plan import GridSlice, Tile, TilePlan
from .spec import AtlasSpec

if TYPE_CHECKING:  # distributed is imported only when a build runs on a dask cluster
    from distributed import Client

__all__ = [
    "BuildReport",
    "IncompleteAtlasError",
    "SpecMismatchError",
    "StoreStateError",
    "TaskFailedError",
    "build",
    "compute_tile_eagerly",
]

logger = logging.getLogger(__name__)

#: Futures in flight per worker thread, and at least this many in all: enough to keep every thread
#: busy across the driver's round trips, few enough that the scheduler never holds a giant graph.
FUTURES_PER_THREAD = 4
MIN_WINDOW = 16
#: A local build of at most this many grid points per thread runs on an in-process thread pool
#: (:class:`.inprocess.InProcessClient`) instead of a LocalCluster. 2**22 points (2048 x 2048 on
#: one thread) is about 10 s of kernel per thread; importing and starting a LocalCluster costs
#: about 0.5 s, over 5 % of a build below that size and under 5 % above it, where its dashboard
#: also starts to be worth watching. The task functions, hence the atlas, are the same either way.
IN_PROCESS_POINTS_PER_THREAD = 2**22


class SpecMismatchError(BasinAtlasError):
    """The store holds the atlas of another spec."""


class StoreStateError(BasinAtlasError):
    """The store path holds something a build cannot resume (not an atlas, or a half-written template)."""


class IncompleteAtlasError(BasinAtlasError):
    """Tiles are still missing or altered after finalize recomputed them."""


class TaskFailedError(BasinAtlasError):
    """A tile (or finalize) task failed on every attempt; the message names the tile."""


#: How often one task is submitted again after the client lost its scheduler and cancelled it.
MAX_RESUBMITS = 3


@dataclass(frozen=True)
class BuildReport:
    """What a build did.

    Attributes:
        store: the store path.
        spec_hash: the atlas's spec hash.
        tiles_total: tiles in the plan.
        tiles_computed: tiles computed by this run (including any recomputed at finalize).
        tiles_resumed: tiles taken from the ledger of an earlier run.
        label_fractions: label name -> fraction of all grid points of the atlas.
        margin: whether the derived ``margin`` variable was computed.
        seconds: wall time of the build [s].
    """

    store: str
    spec_hash: str
    tiles_total: int
    tiles_computed: int
    tiles_resumed: int
    label_fractions: dict[str, float]
    margin: bool
    seconds: float


def tile_inputs(spec: AtlasSpec, tile: Tile) -> tuple[np.ndarray, np.ndarray, dict, float, dict]:
    """A tile's ``simulate_tile`` inputs: x [m], v [m/s], parameters (as a dict), phase, settings (as a dict).

    The parameter bundles travel as plain dicts: they are rebuilt (and re-validated) in the task.
    """
    return (
        spec.x()[tile.x_start:tile.x_stop],
        spec.v()[tile.v_start:tile.v_stop],
        spec.parameters_at(tile.parameter_index).as_dict(),
        spec.phases[tile.phase_index],
        spec.settings.as_dict(),
    )


def _estimated_cost(spec: AtlasSpec, tile: Tile) -> int:
    """Relative cost of a tile: its grid points inside R (the others are OUTSIDE and free)."""
    x, v, parameters, _, settings = tile_inputs(spec, tile)
    headroom = 2.0 * parameters["gravity"] * np.clip(settings["height_limit"] - x, 0.0, None)
    return int(np.count_nonzero(np.abs(v)[None, :] < np.sqrt(headroom)[:, None]))


def _tile_cost_function(spec: AtlasSpec) -> Callable[[Tile], int]:
    """:func:`_estimated_cost` as a function, computed once per (parameters, x, v) block.

    The cost does not depend on the phase, and the grid and parameter bundles are built once, so
    costing 10^5 tiles takes well under a second.
    """
    x_all, v_all = spec.x(), spec.v()
    height_limit = spec.settings.as_dict()["height_limit"]
    gravity: dict[tuple, float] = {}
    costs: dict[tuple, int] = {}

    def cost(tile: Tile) -> int:
        key = (tile.parameter_index, tile.x_block, tile.v_block)
        if key not in costs:
            if tile.parameter_index not in gravity:
                gravity[tile.parameter_index] = spec.parameters_at(tile.parameter_index).as_dict()["gravity"]
            x, v = x_all[tile.x_start:tile.x_stop], v_all[tile.v_start:tile.v_stop]
            headroom = 2.0 * gravity[tile.parameter_index] * np.clip(height_limit - x, 0.0, None)
            costs[key] = int(np.count_nonzero(np.abs(v)[None, :] < np.sqrt(headroom)[:, None]))
        return costs[key]

    return cost


def _longest_first(spec: AtlasSpec, tiles: list[Tile]) -> list[Tile]:
    """``tiles`` sorted by decreasing estimated cost (LPT order)."""
    cost = _tile_cost_function(spec)
    return sorted(tiles, key=lambda tile: -cost(tile))


def compute_tile_eagerly(spec: AtlasSpec, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
    """One tile's ``label`` (int8) and ``steps`` (int16) in memory: the eager twin of a tile task."""
    return _simulate(*tile_inputs(spec, tile))


def _simulate(x, v, parameters: dict, phase: float, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    from ..kernels import ModelParameters, SimulationSettings, simulate_tile

    return simulate_tile(x, v, ModelParameters(**parameters), phase, SimulationSettings(**settings))


#: Tiles per pool thread whose kernels start before the template exists: an object store's template
#: (about 60 PUTs) takes as long as a few tiles; a directory's, a few milliseconds.
PREFETCH_PER_THREAD = 2


def _prefetch_first_tiles(spec: AtlasSpec, plan: TilePlan, pool: InProcessClient,
                          simulate: Callable | None) -> dict[str, concurrent.futures.Future]:
    """Start the kernels of the tiles a fresh in-process build runs first, before its template exists.

    A kernel touches no store, so the pool's threads need not idle while the driver writes the
    template, takes the lock and opens the ledger (a directory: about 10 ms; an object store:
    about 60 PUTs, a third of a 1024 x 1024 build on moto).
    The tile tasks take these results (:func:`_prefetched`) and write them under the lock as
    usual: the store sees exactly what it would have seen. Results the build never asks for
    (it fails first, or another builder got there) are dropped with the pool.
    """
    first = _longest_first(spec, list(plan.tiles))[:PREFETCH_PER_THREAD * sum(pool.nthreads().values())]
    return {tile.tile_id: pool.submit(simulate or _simulate, *tile_inputs(spec, tile)) for tile in first}


def _prefetched(future: concurrent.futures.Future, simulate: Callable | None) -> Callable:
    """A ``simulate`` for one tile task: the prefetched result, or a fresh computation if that failed."""
    def result(*inputs):
        try:
            return future.result()
        except Exception:  # noqa: BLE001 - computed again here, so a real kernel error fails this task as usual
            return (simulate or _simulate)(*inputs)
    return result


def _tile_task(store: atlas_store.StoreLocation, tile: Tile, x, v, parameters: dict, phase: float, settings: dict,
               expected_kernels: str, simulate: Callable | None = None) -> dict[str, Any]:
    """Dask task: compute one tile, write its chunks, return its id, digest and label counts.

    ``expected_kernels`` is the driver's :func:`kernels.kernels_fingerprint`; a worker with other
    kernels refuses the task before writing anything. ``simulate`` replaces the kernels (same
    signature as :func:`_simulate`) to measure the driver without computing tiles.
    """
    from ..kernels import kernels_fingerprint as worker_kernels

    if worker_kernels() != expected_kernels:
        # A worker running other kernel code must not write into this atlas at all.
        raise StoreStateError(
            f"worker kernels fingerprint {worker_kernels()!r} differs from the driver's {expected_kernels!r}; "
            "install the same basin-atlas version on every worker"
        )
    atlas_store.check_worker_sees_store(store)
    inject_test_fault(tile.tile_id)
    label, steps = (simulate or _simulate)(x, v, parameters, phase, settings)
    written = atlas_store.write_tile(store, tile, label, steps)
    kept = _KEPT_LABELS.get(store.token) if store.token is not None else None
    if kept is not None:  # an in-process build: its slice's margin takes the labels from here
        kept.setdefault(GridSlice(tile.parameter_index, tile.phase_index).slice_id, {})[(tile.x_start, tile.v_start)] = label
    result = {"tile": tile.tile_id, "hash": atlas_store.digest(label, steps), "counts": atlas_store.label_counts(label)}
    if written is not None and store.remote:  # checked against the objects' ETags at finalize, not read back
        result["chunk_md5"] = written
    return result


def _rehash_task(store: str, tiles: list[Tile]) -> list[tuple[str, str]]:
    """Dask task: the digests of a row of tiles (same slice and x block) as decoded from the store.

    The row's chunks are read as one batch per variable (one concurrent request batch on an
    object store), then each tile's block is hashed. A chunk that does not decode gives its tile
    the digest "undecodable", so finalize computes that tile again instead of failing the build.
    """
    first = tiles[0]
    v_blocks = [tile.v_block for tile in tiles]
    if v_blocks != list(range(v_blocks[0], v_blocks[0] + len(tiles))):  # not one contiguous row: tile by tile
        return [digest for tile in tiles for digest in _rehash_task(store, [tile])]
    shape = (first.x_stop - first.x_start, max(t.v_stop for t in tiles) - first.v_start)
    try:
        rows = [atlas_store.read_plane(store, name, first.chunk_coords[:-2], shape, origin=first.chunk_coords[-2:])
                for name in atlas_store.TILE_VARIABLES]
    except BasinAtlasError:
        if len(tiles) > 1:
            return [digest for tile in tiles for digest in _rehash_task(store, [tile])]
        return [(first.tile_id, "undecodable")]
    return [(tile.tile_id, atlas_store.digest(*(row[:, tile.v_start - first.v_start:tile.v_stop - first.v_start]
                                               for row in rows)))
            for tile in tiles]


#: In-process builds only: run token -> slice id -> (x_start, v_start) -> the label block its tile
#: task wrote. A slice's margin task takes them (one plane in memory per unfinished slice, bounded
#: by :data:`IN_PROCESS_POINTS_PER_THREAD`) instead of reading back what was just written: on an
#: object store that is a GET per tile. Tiles from an earlier run are not here; their slices are read.
_KEPT_LABELS: dict[str, dict[str, dict[tuple[int, int], np.ndarray]]] = {}


def _kept_labels(store, grid_slice: GridSlice, shape: tuple[int, int]) -> np.ndarray | None:
    """The slice's labels as its tile tasks wrote them in this process, or None if any is not kept."""
    kept = _KEPT_LABELS.get(store.token) if getattr(store, "token", None) is not None else None
    blocks = kept.pop(grid_slice.slice_id, None) if kept is not None else None
    if not blocks or sum(block.size for block in blocks.values()) != shape[0] * shape[1]:
        return None
    labels = np.empty(shape, dtype=np.int8)
    for (x_start, v_start), block in blocks.items():
        labels[x_start:x_start + block.shape[0], v_start:v_start + block.shape[1]] = block
    return labels


#: Threads of one margin task's chunk encoding and hashing (see :func:`_margin_task`).
MARGIN_THREADS = 2


def _margin_task(store: str, grid_slice: GridSlice, shape: tuple[int, int]) -> list[tuple[str, str]]:
    """Dask task: the ``margin`` of every orbit over one (parameters, phase) slice; returns (id, digest) per orbit.

    One task per slice reads the labels once; it is the only writer of that slice's margin chunks.
    A label chunk that does not decode gives every orbit the digest "undecodable": the re-hash
    finds the same tile damaged, and finalize computes it and this slice's margin again.
    """
    from ..kernels.interpolate import orbit_margin_into, own_basin_margin_in_bands

    leading = (*grid_slice.parameter_index, grid_slice.phase_index)
    try:
        labels = _kept_labels(store, grid_slice, shape)
        if labels is None:
            labels = atlas_store.read_plane(store, "label", leading, shape)
    except BasinAtlasError as error:
        logger.warning("margin of slice %s not computed: %s", grid_slice.slice_id, error)
        return [(f"{orbit}/{grid_slice.slice_id}", "undecodable") for orbit in ORBIT_NAMES]
    own = None  # set below, before any write runs

    def write(position: int) -> tuple[str, str]:
        # Orbit codes are single label codes: its margin is the own-label margin where the label is its code.
        margin = np.empty_like(own)
        orbit_margin_into(labels, own, np.int8(LABEL_CODES[ORBIT_NAMES[position]]), margin)
        atlas_store.write_plane(store, "margin", (position, *leading), margin)
        return f"{ORBIT_NAMES[position]}/{grid_slice.slice_id}", atlas_store.digest(margin)

    # The kernels, zstd and sha256 release the GIL: the seven orbits' margins are expanded, encoded
    # and hashed on MARGIN_THREADS threads. A slice's margin waits for its last tile, so at the
    # end of a build it is the one task left running (2048^2: 0.11 s on one thread, 0.05 s on two).
    with concurrent.futures.ThreadPoolExecutor(MARGIN_THREADS, thread_name_prefix="basin-atlas-margin") as pool:
        # The one raster pass in row bands on the same threads (a band per thread, for slices of
        # at least 2 x MARGIN_LIMIT rows a band).
        own = own_basin_margin_in_bands(labels, MARGIN_LIMIT, MARGIN_THREADS, pool.map)
        return list(pool.map(write, range(len(ORBIT_NAMES))))


def _margin_kernel() -> Callable | None:
    """The derived-variable hook: ``kernels.own_basin_margin`` if the kernels provide it, else ``None``."""
    try:
        from ..kernels import own_basin_margin
    except ImportError:
        return None
    return own_basin_margin


def build(
    spec: AtlasSpec,
    store: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Client | None = None,
    progress: bool = True,
    storage_options: dict | None = None,
    break_lock: bool = False,
    simulate: Callable | None = None,
    max_store_size: int | str | None = None,
    max_memory: int | str | None = None,
    confirmed: bool = False,
    executor: str = "auto",
) -> BuildReport:
    """Build (or resume) the atlas of ``spec`` in ``store``: a local directory or an object-store URL.

    Args:
        spec: the atlas spec.
        store: the store directory (made absolute before any worker sees it) or an fsspec URL such
            as ``s3://bucket/atlas.zarr``; created if absent, resumed if it holds this spec's atlas.
        workers: tiles computing at once on the local cluster (default: one per core); with a
            ``[cluster] kind = "slurm"`` spec, the number of SLURM jobs.
        scheduler: address of an existing dask scheduler ("tcp://host:8786").
        client: an existing dask client (overrides ``workers`` and ``scheduler``).
        progress: show a progress bar over finished tiles.
        storage_options: fsspec options of a URL store (credentials, ``endpoint_url``); they
            travel to the workers with the store's location, never into the spec or its hash.
            Without them s3fs reads the standard AWS environment variables (``AWS_ENDPOINT_URL``...).
        break_lock: take over the lock of an object store whose builder died (see
            :mod:`pipeline.ledger`); a local store's OS lock never outlives its holder.
        simulate: replaces the kernels in the tile tasks (``(x, v, parameters, phase, settings)
            -> (label, steps)``), to measure the driver without computing tiles.
        max_store_size, max_memory: limits on the plan's store size and driver memory (bytes or
            "200GB"; defaults in :mod:`pipeline.estimate`); a plan over either is refused unless
            ``confirmed``.
        executor: "auto" (default: the rule below) or "dask" (always a dask cluster: the embedded
            LocalCluster of ``workers`` threads when no scheduler is given).

    A build on this machine of at most :data:`IN_PROCESS_POINTS_PER_THREAD` grid points per thread runs
    its tasks on an in-process thread pool instead of a LocalCluster (same task functions, same
    atlas; see :mod:`.inprocess`), into a directory or an object store; a scheduler, SLURM or a
    given ``client`` always use dask.

    Raises:
        SpecMismatchError: the store holds an atlas of a different spec.
        pipeline.ledger.BuilderLockedError: another builder is running on the store.
        StoreStateError: the path holds something that is not a resumable atlas.
        IncompleteAtlasError: tiles stayed missing or altered after being recomputed.
        BasinAtlasError: an object store cannot be reached (missing bucket, refused credentials, no endpoint).
        pipeline.estimate.PlanTooLargeError: the plan exceeds a limit and was not confirmed.
    """
    from .estimate import check_limits, estimate_build, parse_size

    started = time.perf_counter()
    location = atlas_store.StoreLocation.of(store, storage_options)
    plan = TilePlan.from_spec(spec)
    check_limits(estimate_build(spec, calibrate=False, plan=plan),
                 max_store_bytes=None if max_store_size is None else parse_size(max_store_size, "max_store_size"),
                 max_memory_bytes=None if max_memory is None else parse_size(max_memory, "max_memory"),
                 confirmed=confirmed)
    if location.remote:
        atlas_store.check_reachable(location)
        _check_remote_store(location)
    else:
        _check_store_path(Path(location.url))
    # The executor starts first (a cluster on a thread of its own) and comes up while the template is written.
    executor = _start_executor(spec, plan, location, client=client, workers=workers, scheduler=scheduler,
                               executor=executor)
    prefetched = {}
    pool = executor.ready_client()
    if isinstance(pool, InProcessClient) and not _has_template(location):
        prefetched = _prefetch_first_tiles(spec, plan, pool, simulate)
    try:
        created = False
        if location.remote:
            lock = builder_lock(location, break_lock=break_lock)
        else:
            created = not _has_template(location) and _initialize_atomically(spec, plan, Path(location.url))
            lock = builder_lock(location)
        with lock:
            ledger = open_ledger(location)
            ledger.lock = lock if location.remote else None
            try:
                state = ledger.state(plan)
                members = None  # the template's array metadata, when this run wrote it (consolidation)
                if location.remote and state.template_hash is None:
                    members = _initialize_remote(spec, plan, location, ledger)
                    state = ledger.state(plan)
                    created = True
                resumed = _check_resumable(spec, plan, location, state, created=created)
                if location.remote and resumed:
                    ledger.compact()
                # The template is fixed from here on: every process may cache its opened arrays for this run.
                location = location.with_token(uuid.uuid4().hex)
                tasks = executor.client()
                if isinstance(tasks, InProcessClient):
                    _KEPT_LABELS[location.token] = {}
                bounded_call(tasks.run, atlas_store.configure_process, what="the dask workers (configure_process)")
                atlas_store.configure_process()
                computed, margin = _compute_and_finalize(tasks, spec, plan, location, ledger, state, progress,
                                                         simulate, created=created, prefetched=prefetched,
                                                         members=members)
            finally:
                try:
                    executor.close()  # inside the lock: no task of this build runs on after it is released
                finally:
                    _KEPT_LABELS.pop(location.token, None)
                    ledger.close()
    finally:
        executor.close()
    counts = state.total_counts()
    fractions = {LABEL_NAMES[code]: float(count) / float(counts.sum()) for code, count in zip(LABEL_NAMES, counts)}
    report = BuildReport(location.url, spec.spec_hash, len(plan.tiles), computed, resumed, fractions, margin,
                         time.perf_counter() - started)
    logger.info("atlas %s complete: %d tiles (%d computed, %d resumed) in %.1f s",
                location.url, report.tiles_total, computed, resumed, report.seconds)
    return report


def runs_in_process(spec: AtlasSpec, plan: TilePlan, store=None, *, workers: int | None = None,
                    scheduler: str | None = None, client: Client | None = None, executor: str = "auto") -> bool:
    """Whether ``build`` runs this plan on the in-process thread pool rather than on dask.

    The rule: a build on this machine (no client, no scheduler address, ``[cluster] kind =
    "local"``) of at most :data:`IN_PROCESS_POINTS_PER_THREAD` grid points per thread, into a
    directory or an object store alike. It is decided on the whole plan, so a resumed build runs
    where it started. (The pool's threads write their chunks to an object store through the
    same store calls a dask worker makes; a LocalCluster's start-up was a third of a 1024^2 S3
    build.)
    """
    if executor not in EXECUTORS:
        raise BasinAtlasError(f"executor={executor!r} is not one of {EXECUTORS}")
    if executor == "dask" or client is not None or scheduler or spec.cluster.scheduler or spec.cluster.kind != "local":
        return False
    return math.prod(plan.shape) <= IN_PROCESS_POINTS_PER_THREAD * _local_threads(spec, workers)


def _local_threads(spec: AtlasSpec, workers: int | None) -> int:
    threads = workers or spec.cluster.workers or available_cores()
    if threads < 1:
        raise BasinAtlasError(f"workers={threads!r} is invalid; give at least 1 tile at once")
    return threads


class _Executor:
    """Where a build's tasks run: a client given to ``build``, the in-process pool, or a dask cluster.

    :meth:`in_background` enters a dask cluster's context (``dask_client``) on a thread of its
    own, so the cluster starts while the driver writes the template, and leaves it on that same
    thread (a dask ``Client`` sets a context variable of the context that entered it).
    :meth:`client` waits for it and raises what stopped it from starting; :meth:`close`
    (idempotent) leaves it, waiting for running tasks, and raises what went wrong in leaving.
    """

    def __init__(self, client=None, *, close: Callable[[], None] | None = None):
        self._ready: concurrent.futures.Future = concurrent.futures.Future()
        self._closed: concurrent.futures.Future = concurrent.futures.Future()
        self._release = threading.Event()
        self._thread: threading.Thread | None = None
        self._close = close
        if client is not None:
            self._ready.set_result(client)

    @classmethod
    def in_background(cls, context: Callable[[], contextlib.AbstractContextManager]) -> _Executor:
        executor = cls()
        executor._thread = threading.Thread(target=executor._host, args=(context,), name="basin-atlas-cluster",
                                            daemon=True)
        executor._thread.start()
        return executor

    def _host(self, context) -> None:
        try:
            with context() as client:
                self._ready.set_result(client)
                self._release.wait()
        except BaseException as error:  # handed over to the driver's thread
            if self._ready.done():
                self._closed.set_exception(error)  # leaving the cluster failed
                return
            self._ready.set_exception(error)  # it never started: client() raises it
        self._closed.set_result(None)

    def client(self):
        return self._ready.result()

    def ready_client(self):
        """The client if it is up already (a given client, the in-process pool), else None; never waits."""
        return self._ready.result() if self._ready.done() and self._ready.exception() is None else None

    def close(self) -> None:
        close, self._close = self._close, None
        if close is not None:
            close()
        self._release.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            self._closed.result()


def _start_executor(spec: AtlasSpec, plan: TilePlan, store, *, client, workers, scheduler, executor) -> _Executor:
    if client is not None:
        return _Executor(client)
    if runs_in_process(spec, plan, store, workers=workers, scheduler=scheduler, executor=executor):
        threads = _local_threads(spec, workers)
        logger.info("in-process thread pool: %d thread(s) computing tiles", threads)
        pool = InProcessClient(threads)
        return _Executor(pool, close=pool.close)
    if spec.cluster.kind == "slurm" and not (scheduler or spec.cluster.scheduler):
        # dask-jobqueue installs signal handlers when imported, which only the main thread may do.
        with contextlib.suppress(ImportError):  # a missing [slurm] extra is reported by slurm_cluster
            import dask_jobqueue  # noqa: F401
    return _Executor.in_background(lambda: dask_client(spec.cluster, workers=workers, scheduler=scheduler))


def _has_template(location: atlas_store.StoreLocation) -> bool:
    """Whether the store holds its root ``zarr.json`` (an object store: one GET; only then is it asked)."""
    if location.remote:
        return atlas_store.read_store_file(location, "zarr.json") is not None
    return (Path(location.url) / "zarr.json").exists()


def _check_store_path(store: Path) -> None:
    if store.exists() and not store.is_dir():
        raise StoreStateError(f"--store {str(store)!r} is a file; a store is a directory (new, or an atlas to resume)")
    if store.is_dir() and not (store / "zarr.json").exists() and any(store.iterdir()):
        raise StoreStateError(
            f"--store {str(store)!r} exists and is not an atlas (it holds {sorted(p.name for p in store.iterdir())[:5]}); "
            "choose a new path"
        )
    if (store / "zarr.json").exists() and not (store / atlas_store.LEDGER_NAME).exists():
        # Checked before the lock is taken, so nothing is written into a store that is not ours.
        raise StoreStateError(
            f"--store {str(store)!r} holds a zarr store that basin-atlas build did not write (it has no "
            f"{atlas_store.LEDGER_NAME}); a build never writes into it. Choose a new path"
        )


#: The object a remote build writes first (under its lock), before the template: it marks the prefix as ours.
INIT_MARKER = f"{atlas_store.LEDGER_PREFIX}/init.json"


def _check_remote_store(location) -> None:
    """Refuse, before any write, an object-store prefix that holds something basin-atlas build did not start."""
    filesystem, root = location.filesystem()
    try:
        names = [name.rsplit("/", 1)[-1] for name in filesystem.ls(root, detail=False, refresh=True)]
    except FileNotFoundError:
        return
    ours = atlas_store.read_store_file(location, INIT_MARKER) is not None
    if names and not ours and set(names) - {"build.lock"}:
        raise StoreStateError(
            f"--store {location.url!r} already holds objects that basin-atlas build did not write "
            f"({sorted(names)[:5]}); a build never writes into them. Choose a new prefix"
        )


def _initialize_remote(spec: AtlasSpec, plan: TilePlan, location, ledger) -> dict[str, dict]:
    """Write the template of an object store under the lock: marker, template (overwriting a killed attempt's), record.

    There is no rename on object stores, so the ``template`` ledger record, written last, is what
    says the template is complete; a store with the marker but without that record is the partial
    template of a killed initialization, removed and written again.
    """
    filesystem, root = location.filesystem()
    if atlas_store.read_store_file(location, INIT_MARKER) is not None:
        # A killed initialization: remove its partial template (never the ledger or the lock), then redo it.
        leftovers = [path for path in filesystem.ls(root, detail=False, refresh=True)
                     if path.rsplit("/", 1)[-1] not in (atlas_store.LEDGER_PREFIX, "build.lock")]
        if leftovers:
            logger.info("removing the partial template of a killed initialization of %s", location.url)
            filesystem.rm(leftovers, recursive=True)
    else:
        atlas_store.write_store_file(location, INIT_MARKER, f'{{"spec_hash": "{spec.spec_hash}"}}\n')
    members = atlas_store.initialize_store(location, spec, plan, *_template_catalogues(spec), beside_build_files=True,
                                           margin=_margin_kernel() is not None)
    ledger.append({"event": "template", "spec_hash": spec.spec_hash, "tiles": len(plan.tiles)})
    ledger.flush()
    return members


def _template_catalogues(spec: AtlasSpec) -> tuple[dict, dict | None]:
    """The orbit catalogue of every parameter combination, and (classification "certified") its certificates."""
    from ..kernels import orbit_catalogue

    catalogues = {index: orbit_catalogue(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()}
    certificates = None
    if spec.settings.classification == "certified":
        from ..kernels import orbit_certificates

        # The proofs the tiles decide by (each worker proves the same again, deterministically).
        certificates = {index: orbit_certificates(spec.parameters_at(index), spec.settings)
                        for index in spec.parameter_indices()}
    return catalogues, certificates


def _initialize_atomically(spec: AtlasSpec, plan: TilePlan, store: Path) -> bool:
    """Write the template (``mode="w-"``) and its ledger record beside the store, then rename it into place.

    A store therefore either holds a complete template or does not exist. If another builder
    renamed its template in first, the rename fails and this one goes on as a resume.

    Returns:
        whether this call created the store (``False``: another builder did, and this one resumes it).
    """
    store.parent.mkdir(parents=True, exist_ok=True)
    staging = store.with_name(f".{store.name}.{uuid.uuid4().hex[:8]}.init")
    atlas_store.initialize_store(staging, spec, plan, *_template_catalogues(spec), margin=_margin_kernel() is not None)
    ledger = open_ledger(staging)
    ledger.append({"event": "template", "spec_hash": spec.spec_hash, "tiles": len(plan.tiles)})
    ledger.close()
    try:
        os.rename(staging, store)  # replaces at most an empty directory
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)
        if not (store / "zarr.json").exists():
            raise
        logger.info("another builder initialized %s first; resuming it", store)
        return False
    return True


def _check_resumable(spec: AtlasSpec, plan: TilePlan, store, state: LedgerState, *, created: bool = False) -> int:
    """Check that the store holds this spec's atlas; remove partial files; return how many tiles are done.

    A store this build has just ``created`` holds its own template and no partial file: nothing to
    check or remove (its ledger ``state`` holds the template record and no tile).
    """
    if not created:
        _check_store_is_ours(spec, store, state)
        atlas_store.remove_partial_files(store)
    done = state.done_count
    if done:
        logger.info("resuming %s: %d of %d tiles already done", store, done, len(plan.tiles))
        atlas_store.append_history(store, f"resumed with {done} of {len(plan.tiles)} tiles done (basin-atlas build)")
    return done


def _check_store_is_ours(spec: AtlasSpec, store, state: LedgerState) -> None:
    stored = atlas_store.read_root_attrs(store)
    stored_hash = stored.get("spec_hash")
    if stored_hash != spec.spec_hash:
        diff = "\n".join(itertools.islice(difflib.unified_diff(
            str(stored.get("spec_toml", "")).splitlines(), spec.to_toml().splitlines(),
            "stored spec", "given spec", lineterm="", n=0), 2, 22))
        raise SpecMismatchError(
            f"store {str(store)!r} holds the atlas of spec hash {str(stored_hash)[:12]}, but the given spec hashes "
            f"to {spec.spec_hash[:12]}; a store is never overwritten. Build into a new --store, or resume with "
            f"the spec the store was built from (its 'spec_toml' attribute). Differences:\n{diff}"
        )
    stored_kernels = stored.get("kernels_fingerprint")
    if stored_kernels != kernels_fingerprint():
        raise StoreStateError(
            f"store {str(store)!r} was built by kernels with fingerprint {stored_kernels!r}, but this basin-atlas "
            f"has {kernels_fingerprint()!r}: its labels could differ, and an atlas must come from one version. "
            "Resume it with the basin-atlas version that started it (its 'basin_atlas_version' attribute is "
            f"{stored.get('basin_atlas_version')!r}), or build into a new --store."
        )
    if state.template_hash != spec.spec_hash:
        raise StoreStateError(
            f"store {str(store)!r} has no template record in its ledger ({atlas_store.LEDGER_NAME}); it was not "
            "written by basin-atlas build. Build into a new --store."
        )


def _compute_and_finalize(client, spec, plan, store, ledger, state: LedgerState, progress, simulate=None, *,
                          created: bool = False, prefetched: dict | None = None,
                          members: dict | None = None) -> tuple[int, bool]:
    window = max(MIN_WINDOW, FUTURES_PER_THREAD * sum(bounded_call(client.nthreads).values()))
    # The bounds on a dask cluster's faults (the in-process pool has no scheduler to lose).
    watch = None if isinstance(client, InProcessClient) else ClusterWatch(client, worker_timeout=spec.cluster.worker_timeout)
    margin_hashes: dict[str, str] | None = None
    if _margin_kernel() is None:
        logger.warning("kernels.own_basin_margin is not available; the atlas is built without 'margin'")
    else:
        margin_hashes = {}
        if not created:  # a store started by an older version may lack the (empty) margin array
            atlas_store.add_margin_array(store, plan)
    hashes: dict[str, str] = {}
    pending = state.pending()
    checked = list(plan.tiles)
    computed = 0
    # A tile found missing or altered is invalidated and computed once more, with its row's
    # re-hash and its slice's margin.
    for _attempt in range(2):
        with _progress_bar(progress, total=len(plan.tiles), initial=len(plan.tiles) - len(pending)) as bar:
            bad = _check_tiles_and_margin(client, spec, store, ledger, state, pending, checked, hashes, margin_hashes,
                                          window=window, retries=spec.cluster.retries, bar=bar, simulate=simulate,
                                          watch=watch, prefetched=prefetched)
        computed += len(pending)
        if not bad:
            break
        for tile_id, reason in bad.items():
            logger.warning("tile %s is %s; computing it again", tile_id, reason)
            ledger.append({"event": "invalid", "tile": tile_id, "reason": reason})
            state.add({"event": "invalid", "tile": tile_id})
        by_id = plan.by_id()
        pending = checked = [by_id[tile_id] for tile_id in sorted(bad)]
    else:
        raise IncompleteAtlasError(f"tiles still missing or altered after recomputing them: {sorted(bad)}")

    tile_hashes = state.tile_hashes()
    margin_hashes = dict(sorted(margin_hashes.items())) if margin_hashes is not None else None
    atlas_store.write_manifest(store, {
        "spec_hash": spec.spec_hash, "algorithm": "pipeline.store.digest: sha256 over dtype, shape and little-endian bytes of label then steps",
        "tiles": tile_hashes, "margin": margin_hashes,
    })
    ledger.append({"event": "finalized", "tiles": len(tile_hashes), "margin": margin_hashes is not None})
    # Last: readers see a complete atlas or no consolidated metadata.
    atlas_store.consolidate(store, history=f"finalized: {len(tile_hashes)} tiles verified, margin derived",
                            members=members)
    return computed, margin_hashes is not None


#: Task classes, in the order :class:`_TaskQueue` hands them out: tiles (longest first) before
#: margins (one per slice, the longer checks) before row re-hashes.
_TILE, _MARGIN, _REHASH = range(3)


def _row_key(tile: Tile) -> tuple:
    return tile.parameter_index, tile.phase_index, tile.x_block


def _check_tiles_and_margin(client, spec, store, ledger, state: LedgerState, pending, checked, hashes, margin_hashes,
                            *, window, retries, bar, simulate=None, watch: ClusterWatch | None = None,
                            prefetched: dict | None = None) -> dict[str, str]:
    """Compute the ``pending`` tiles; re-hash the ``checked`` ones and compute their slices' ``margin``, all in one window.

    A row of tiles (same slice and x block) is re-hashed from the store as soon as its last tile
    is ledgered, and a slice's margin computed as soon as its last tile is, so the checks run
    beside the last tiles instead of after them. Each finished tile is appended to ``ledger`` and
    to its replayed ``state``. The digests land in ``hashes`` and ``margin_hashes`` (``None``: no
    margin). Then the ledger is flushed (an object store's buffered segment) and the chunk keys
    are listed against the tiles.

    Returns:
        tile id -> "missing" / "missing from the ledger" / "altered" for the checked tiles that fail.
    """
    rows: dict[tuple, list[Tile]] = {}
    for tile in checked:
        rows.setdefault(_row_key(tile), []).append(tile)
    slices = {GridSlice(tile.parameter_index, tile.phase_index) for tile in checked}
    rows_waiting = collections.Counter(_row_key(tile) for tile in pending)
    slices_waiting = collections.Counter(GridSlice(tile.parameter_index, tile.phase_index) for tile in pending)
    by_id = {tile.tile_id: tile for tile in pending}
    shape = (spec.grid_x.n, spec.grid_v.n)
    calls = _TaskQueue()

    # An object store's tiles are checked by their ETags after the tasks (one listing instead of a
    # GET per chunk); a directory's are re-read row by row beside the last tiles.
    by_etag = atlas_store.location(store).remote

    def rehash(row: tuple) -> None:
        if not by_etag:
            calls.push(_REHASH, (_rehash_task, (store, rows[row]), hashes.update))

    def margin(grid_slice: GridSlice) -> None:
        if margin_hashes is not None:
            calls.push(_MARGIN, (_margin_task, (store, grid_slice, shape), margin_hashes.update))

    def record(result: dict[str, Any]) -> None:
        ledger.append({"event": "tile", **result})
        state.add({"event": "tile", **result})
        bar.update(1)
        tile = by_id[result["tile"]]
        rows_waiting[_row_key(tile)] -= 1
        if not rows_waiting[_row_key(tile)]:
            rehash(_row_key(tile))
        grid_slice = GridSlice(tile.parameter_index, tile.phase_index)
        slices_waiting[grid_slice] -= 1
        if not slices_waiting[grid_slice]:
            margin(grid_slice)

    fingerprint = kernels_fingerprint()
    # Longest first (LPT): with uneven tiles this keeps every worker busy until the end.
    for tile in _longest_first(spec, pending):
        future = (prefetched or {}).pop(tile.tile_id, None)
        tile_simulate = simulate if future is None else _prefetched(future, simulate)
        calls.push(_TILE, (_tile_task, (store, tile, *tile_inputs(spec, tile), fingerprint, tile_simulate), record))
    for row in rows:
        if not rows_waiting[row]:
            rehash(row)
    for grid_slice in sorted(slices, key=lambda grid_slice: grid_slice.slice_id):
        if not slices_waiting[grid_slice]:
            margin(grid_slice)
    _run_tasks(client, calls, window=window, retries=retries, watch=watch)
    if hasattr(ledger, "flush"):
        ledger.flush()  # an object-store ledger: every finished tile durable before the manifest is written

    if by_etag:
        missing = _check_by_etag(client, store, state, checked, rows, hashes, window=window, retries=retries, watch=watch)
    else:
        missing = {tile.tile_id for tile in atlas_store.missing_tiles(store, checked)}
    bad = {}
    for tile in checked:
        recorded = state.hash_of(tile.tile_id)
        if tile.tile_id in missing:
            bad[tile.tile_id] = "missing"
        elif recorded is None:
            bad[tile.tile_id] = "missing from the ledger"
        elif hashes[tile.tile_id] != recorded:
            bad[tile.tile_id] = "altered"
    return bad


def _check_by_etag(client, store, state: LedgerState, checked, rows, hashes, *, window, retries, watch) -> set[str]:
    """An object store's tiles checked by listing: each chunk's ETag against the MD5 its writer recorded.

    A tile whose two chunk objects carry exactly the MD5s of the bytes its task encoded, from the
    label and steps it hashed, holds those values: ``hashes`` gets its recorded digest. A tile
    without recorded MD5s (an older build), or whose listing gives no plain MD5, is read back
    and re-hashed row by row as on a directory store. Returns the ids of tiles with a chunk missing.
    """
    etags = {name: atlas_store.chunk_etags(store, name) for name in atlas_store.TILE_VARIABLES}
    missing, unverified = set(), set()
    for tile in checked:
        stored = [etags[name].get(tile.chunk_key, "absent") for name in atlas_store.TILE_VARIABLES]
        if "absent" in stored:
            missing.add(tile.tile_id)
            continue
        recorded = state.chunk_md5_of(tile.tile_id)
        if recorded is not None and tuple(stored) == recorded:
            hashes[tile.tile_id] = state.hash_of(tile.tile_id)
        else:  # no record, no ETag to compare, or an object that differs: decode it and see
            unverified.add(tile.tile_id)
    if unverified:
        calls = _TaskQueue()
        for row in rows.values():
            row_tiles = [tile for tile in row if tile.tile_id in unverified]
            if row_tiles:
                calls.push(_REHASH, (_rehash_task, (store, row_tiles), hashes.update))
        _run_tasks(client, calls, window=window, retries=retries, watch=watch)
    return missing


class _TaskQueue:
    """The calls of :func:`_run_tasks` as a priority queue that results may add to.

    Hands out the lowest class first (:data:`_TILE` ...), in push order within a class. Unlike a
    generator it may run dry and be refilled: :func:`_run_tasks` asks it again after every result.
    """

    def __init__(self):
        self._heap: list[tuple[int, int, tuple]] = []
        self._order = itertools.count()

    def push(self, task_class: int, call: tuple[Callable, tuple, Callable[[Any], None]]) -> None:
        heapq.heappush(self._heap, (task_class, next(self._order), call))

    def __iter__(self) -> _TaskQueue:
        return self

    def __next__(self) -> tuple[Callable, tuple, Callable[[Any], None]]:
        if not self._heap:
            raise StopIteration
        return heapq.heappop(self._heap)[2]


class _NoProgressBar:
    def __enter__(self) -> _NoProgressBar:
        return self

    def __exit__(self, *exc_info) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass


def _progress_bar(progress: bool, *, total: int, initial: int):
    """A tqdm bar over tiles, or a stand-in that draws nothing (tqdm is then never imported)."""
    if not progress:
        return _NoProgressBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="tile", desc="tiles", dynamic_ncols=True)


def _run_tasks(client: Client, calls: Iterable[tuple[Callable, tuple, Callable[[Any], None]]], *, window: int,
               retries: int, watch: ClusterWatch | None = None) -> None:
    """Run ``function(*args)`` for every ``(function, args, on_result)``, at most ``window`` futures in flight.

    Results reach their ``on_result`` in completion order. Never one giant graph: the next futures
    are submitted as each one finishes, up to ``window``; ``calls`` may be a :class:`_TaskQueue`
    that an ``on_result`` adds to. Every wait is bounded:

    - a task that still fails after ``retries`` retries (dask reruns it; a worker that dies under
      it is replaced by another; the in-process pool reruns it in place) cancels the rest and
      raises :class:`TaskFailedError` naming it;
    - a task cancelled because the client lost its scheduler is submitted again once the client
      has reconnected (at most :data:`MAX_RESUBMITS` times);
    - ``watch`` (:class:`~.cluster.ClusterWatch`) raises while nothing finishes if the scheduler
      stays unreachable or without workers past its bounds. The in-process pool
      (:class:`.inprocess.InProcessClient`) has no scheduler: it is not watched.
    """
    calls = iter(calls)
    in_process = isinstance(client, InProcessClient)
    if watch is None and not in_process:
        watch = ClusterWatch(client, worker_timeout=ClusterSpec.worker_timeout)
    submitted: dict[Any, tuple[tuple, int]] = {}

    def submit(call: tuple, resubmits: int = 0):
        function, args, _ = call
        future = client.submit(function, *args, pure=False, retries=retries)
        submitted[future.key] = (call, resubmits)
        return future

    in_flight = _as_completed(client, [submit(call) for call in itertools.islice(calls, window)])
    try:
        while not in_flight.is_empty():
            if not in_flight.has_ready():
                if watch is not None:
                    watch.check()
                with in_flight.thread_condition:
                    in_flight.thread_condition.wait(timeout=0.1)
                continue
            future = next(in_flight)
            call, resubmits = submitted.pop(future.key)
            try:
                if future.cancelled():
                    raise CancelledError
                error = _task_error(future, in_process)
                if error is not None:
                    raise TaskFailedError(
                        f"{_describe(call)} failed on every one of its {retries + 1} attempt(s) ([cluster] "
                        f"retries = {retries}): {type(error).__name__}: {error}"
                    ) from error
                result = future.result(timeout=ANSWER_TIMEOUT)
            # OSError: the scheduler went away while sending the result; TimeoutError (an OSError): its
            # worker died after finishing and the result never came.
            except (CancelledError, OSError) as error:
                if watch is None:  # in-process: nothing is lost with a scheduler
                    raise
                if resubmits >= MAX_RESUBMITS:
                    raise TaskFailedError(f"{_describe(call)} was lost {resubmits + 1} times with the dask "
                                          "scheduler; the build stopped, resumable") from None
                logger.warning("%s was lost with the client's scheduler (%s); submitting it again once the "
                               "scheduler answers", _describe(call), type(error).__name__)
                watch.wait_for_scheduler()
                in_flight.add(submit(call, resubmits + 1))
                continue
            call[2](result)
            # Top the window up: an on_result may have added calls (a _TaskQueue is asked again).
            for next_call in itertools.islice(calls, window - in_flight.count()):
                in_flight.add(submit(next_call))
    except BaseException:
        for future in list(in_flight.futures):
            future.cancel()
        raise


def _task_error(future, in_process: bool) -> BaseException | None:
    """The error a finished, not cancelled future ended with, or ``None``; never waits."""
    if in_process:
        return future.exception()
    return future.exception() if future.status == "error" else None


def _describe(call: tuple) -> str:
    """What a task computes, for error messages: its tile, its row of tiles, or its slice."""
    function, args, _ = call
    for argument in args:
        if isinstance(argument, Tile):
            return f"tile {argument.tile_id!r}"
        if isinstance(argument, GridSlice):
            return f"the margin of slice {argument.slice_id!r}"
        if isinstance(argument, list) and argument and isinstance(argument[0], Tile):
            return f"the re-hash of tiles {argument[0].tile_id!r} to {argument[-1].tile_id!r}"
    return f"task {getattr(function, '__name__', function)!r}"


def _as_completed(client, futures: list):
    """``distributed.as_completed`` over ``futures``, or its twin for the in-process pool."""
    if isinstance(client, InProcessClient):
        return InProcessAsCompleted(futures)
    from distributed import as_completed

    return as_completed(futures, loop=client.loop)  # the build's client is not dask's default (cluster.py)
