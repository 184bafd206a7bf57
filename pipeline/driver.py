"""The build driver: template, bounded window of tile futures, ledger, resume, finalize.

``build(spec, store)`` is the whole workflow (ARCHITECTURE.md "Data flow"):

1. take the store's builder lock, then initialize the template (``mode="w-"``) or, on an
   existing store, check that its spec hash is this spec's;
2. skip the tiles in the ledger, delete stray ``*.partial`` files, and submit one future per
   pending tile in a bounded window fed from ``as_completed``; each task computes its tile with
   ``kernels.simulate_tile``, writes its own chunks and returns only its id, digest and counts;
3. the driver, the ledger's only writer, appends and fsyncs one line per finished tile;
4. finalize: list the chunk keys against the plan, re-hash every decoded tile against the ledger
   (recomputing any that is missing or altered, once), compute the derived ``margin``, write the
   tile-hash manifest, and consolidate the metadata last.

The eager twin of a tile task is :func:`compute_tile_eagerly`.
"""

from __future__ import annotations

import contextlib
import difflib
import itertools
import logging
import os
import shutil
import time
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import CancelledError
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from distributed import Client, as_completed
from tqdm.auto import tqdm

from ..atlas.schema import MARGIN_LIMIT
from ..kernels import LABEL_CODES, LABEL_NAMES, ORBIT_NAMES, kernels_fingerprint
from ..kernels.errors import BasinAtlasError
from . import store as atlas_store
from .cluster import ANSWER_TIMEOUT, ClusterSpec, ClusterWatch, bounded_call, dask_client, inject_test_fault
from .ledger import LedgerState, builder_lock, open_ledger
from .plan import GridSlice, Tile, TilePlan
from .spec import AtlasSpec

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
    atlas_store.write_tile(store, tile, label, steps)
    return {"tile": tile.tile_id, "hash": atlas_store.digest(label, steps),
            "counts": atlas_store.label_counts(label)}


def _rehash_task(store: str, tiles: list[Tile]) -> list[tuple[str, str]]:
    """Dask task: the digests of a row of tiles (same slice and x block) as decoded from the store.

    The row is read with one zarr call per variable (zarr fetches its chunks concurrently), then
    each tile's block is hashed: one call per tile and variable cost more than the hashing.
    """
    first = tiles[0]
    v_start, v_stop = min(t.v_start for t in tiles), max(t.v_stop for t in tiles)
    region = (*first.region[:-1], slice(v_start, v_stop))
    rows = [atlas_store.read_slice(store, name, region).reshape(first.x_stop - first.x_start, v_stop - v_start)
            for name in atlas_store.TILE_VARIABLES]
    return [(tile.tile_id, atlas_store.digest(*(row[:, tile.v_start - v_start:tile.v_stop - v_start] for row in rows)))
            for tile in tiles]


def _margin_task(store: str, grid_slice: GridSlice, shape: tuple[int, int]) -> list[tuple[str, str]]:
    """Dask task: the ``margin`` of every orbit over one (parameters, phase) slice; returns (id, digest) per orbit.

    One task per slice reads the labels once; it is the only writer of that slice's margin chunks.
    """
    from ..kernels import membership_table

    basin_margin = _margin_kernel()
    labels = atlas_store.read_slice(store, "label", grid_slice.region).reshape(shape)
    margins = np.stack([basin_margin(labels, membership_table((LABEL_CODES[orbit],)), MARGIN_LIMIT)
                        for orbit in ORBIT_NAMES])
    stored_shape = (len(ORBIT_NAMES),) + (1,) * 6 + shape
    atlas_store.write_slice(store, "margin", (slice(None), *grid_slice.region), margins.reshape(stored_shape))
    return [(f"{orbit}/{grid_slice.slice_id}", atlas_store.digest(margin)) for orbit, margin in zip(ORBIT_NAMES, margins)]


def _margin_kernel() -> Callable | None:
    """The derived-variable hook: ``kernels.basin_margin`` if the kernels provide it, else ``None``."""
    try:
        from ..kernels import basin_margin
    except ImportError:
        return None
    return basin_margin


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
        lock = builder_lock(location, break_lock=break_lock)
    else:
        _check_store_path(Path(location.url))
        if not (Path(location.url) / "zarr.json").exists():
            _initialize_atomically(spec, plan, Path(location.url))
        lock = builder_lock(location)
    with lock:
        ledger = open_ledger(location)
        ledger.lock = lock if location.remote else None
        try:
            state = ledger.state(plan)
            if location.remote and state.template_hash is None:
                _initialize_remote(spec, plan, location, ledger)
                state = ledger.state(plan)
            resumed = _check_resumable(spec, plan, location, state)
            if location.remote and resumed:
                ledger.compact()
            # The template is fixed from here on: every process may cache its opened arrays for this run.
            location = location.with_token(uuid.uuid4().hex)
            with contextlib.ExitStack() as stack:
                if client is None:
                    client = stack.enter_context(dask_client(spec.cluster, workers=workers, scheduler=scheduler))
                bounded_call(client.run, atlas_store.configure_process, what="the dask workers (configure_process)")
                atlas_store.configure_process()
                computed, margin = _compute_and_finalize(client, spec, plan, location, ledger, state, progress,
                                                         simulate)
        finally:
            ledger.close()
    counts = state.total_counts()
    fractions = {LABEL_NAMES[code]: float(count) / float(counts.sum()) for code, count in zip(LABEL_NAMES, counts)}
    report = BuildReport(location.url, spec.spec_hash, len(plan.tiles), computed, resumed, fractions, margin,
                         time.perf_counter() - started)
    logger.info("atlas %s complete: %d tiles (%d computed, %d resumed) in %.1f s",
                location.url, report.tiles_total, computed, resumed, report.seconds)
    return report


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


def _initialize_remote(spec: AtlasSpec, plan: TilePlan, location, ledger) -> None:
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
    atlas_store.initialize_store(location, spec, plan, *_template_catalogues(spec), beside_build_files=True)
    ledger.append({"event": "template", "spec_hash": spec.spec_hash, "tiles": len(plan.tiles)})
    ledger.flush()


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


def _initialize_atomically(spec: AtlasSpec, plan: TilePlan, store: Path) -> None:
    """Write the template (``mode="w-"``) and its ledger record beside the store, then rename it into place.

    A store therefore either holds a complete template or does not exist. If another builder
    renamed its template in first, the rename fails and this one goes on as a resume.
    """
    store.parent.mkdir(parents=True, exist_ok=True)
    staging = store.with_name(f".{store.name}.{uuid.uuid4().hex[:8]}.init")
    atlas_store.initialize_store(staging, spec, plan, *_template_catalogues(spec))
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


def _check_resumable(spec: AtlasSpec, plan: TilePlan, store, state: LedgerState) -> int:
    """Check that the store holds this spec's atlas; remove partial files; return how many tiles are done."""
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
    atlas_store.remove_partial_files(store)
    done = state.done_count
    if done:
        logger.info("resuming %s: %d of %d tiles already done", store, done, len(plan.tiles))
        atlas_store.append_history(store, f"resumed with {done} of {len(plan.tiles)} tiles done (basin-atlas build)")
    return done


def _compute_and_finalize(client, spec, plan, store, ledger, state, progress, simulate=None) -> tuple[int, bool]:
    window = max(MIN_WINDOW, FUTURES_PER_THREAD * sum(bounded_call(client.nthreads).values()))
    retries = spec.cluster.retries
    watch = ClusterWatch(client, worker_timeout=spec.cluster.worker_timeout)
    computed = 0
    # A tile finalize finds missing or altered is invalidated and computed once more.
    for _attempt in range(2):
        # Longest first (LPT): with uneven tiles this keeps every worker busy until the end.
        pending = _longest_first(spec, state.pending())
        with tqdm(total=len(plan.tiles), initial=len(plan.tiles) - len(pending), unit="tile",
                  desc="tiles", disable=not progress, dynamic_ncols=True) as bar:
            def record(result: dict[str, Any]) -> None:
                ledger.append({"event": "tile", **result})
                state.add({"event": "tile", **result})
                bar.update(1)

            fingerprint = kernels_fingerprint()
            arguments = ((store, tile, *tile_inputs(spec, tile), fingerprint, simulate) for tile in pending)
            _run_window(client, _tile_task, arguments, window=window, retries=retries, on_result=record,
                        watch=watch)
        computed += len(pending)
        # The re-hash and the derived margin both only read the finished tiles, so they run side by
        # side; a margin computed over a tile found bad is computed again on the next pass.
        if hasattr(ledger, "flush"):
            ledger.flush()  # an object-store ledger: every finished tile durable before finalize reads
        bad, margin_hashes = _check_tiles_and_margin(client, spec, plan, store, state, window, retries, watch)
        if not bad:
            break
        for tile_id, reason in bad.items():
            logger.warning("tile %s is %s; computing it again", tile_id, reason)
            ledger.append({"event": "invalid", "tile": tile_id, "reason": reason})
            state.add({"event": "invalid", "tile": tile_id})
    else:
        raise IncompleteAtlasError(f"tiles still missing or altered after recomputing them: {sorted(bad)}")

    tile_hashes = state.tile_hashes()
    atlas_store.write_manifest(store, {
        "spec_hash": spec.spec_hash, "algorithm": "pipeline.store.digest: sha256 over dtype, shape and little-endian bytes of label then steps",
        "tiles": tile_hashes, "margin": margin_hashes,
    })
    ledger.append({"event": "finalized", "tiles": len(tile_hashes), "margin": margin_hashes is not None})
    atlas_store.append_history(store, f"finalized: {len(tile_hashes)} tiles verified, margin derived")
    atlas_store.consolidate(store)  # last: readers see a complete atlas or no consolidated metadata
    return computed, margin_hashes is not None


def _check_tiles_and_margin(client, spec, plan, store, state: LedgerState, window, retries, watch):
    """Re-hash the stored tiles against the ledger and compute the derived ``margin``, in one window of tasks.

    Returns:
        ``(bad, margin_hashes)``: tile id -> "missing" / "missing from the ledger" / "altered" for
        the tiles that fail, and the margin digests (``None`` without ``kernels.basin_margin``).
    """
    missing = {tile.tile_id for tile in atlas_store.missing_tiles(store, plan.tiles)}
    bad = {tile_id: "missing" for tile_id in missing}
    present = [tile for tile in plan.tiles if tile.tile_id not in missing]
    hashes: dict[str, str] = {}
    rows: dict[tuple, list[Tile]] = {}
    for tile in present:
        rows.setdefault((tile.parameter_index, tile.phase_index, tile.x_block), []).append(tile)
    calls = [(_rehash_task, (store, row), hashes.update) for row in rows.values()]
    margin_hashes: dict[str, str] | None = None
    if _margin_kernel() is None:
        logger.warning("kernels.basin_margin is not available; the atlas is built without 'margin'")
    else:
        atlas_store.add_margin_array(store, plan)
        margin_hashes = {}
        shape = (spec.grid_x.n, spec.grid_v.n)
        # Margin tasks first: one per slice, they are the longest.
        calls = [(_margin_task, (store, grid_slice, shape), margin_hashes.update)
                 for grid_slice in plan.slices()] + calls
    _run_tasks(client, calls, window=window, retries=retries, watch=watch)
    for tile in present:
        recorded = state.hash_of(tile.tile_id)
        if recorded is None:
            bad[tile.tile_id] = "missing from the ledger"
        elif hashes[tile.tile_id] != recorded:
            bad[tile.tile_id] = "altered"
    return bad, (dict(sorted(margin_hashes.items())) if margin_hashes is not None else None)


def _run_window(client: Client, function: Callable, arguments: Iterable[tuple], *, window: int, retries: int,
                on_result: Callable[[Any], None], watch: ClusterWatch | None = None) -> None:
    """Run ``function(*args)`` for every args tuple, at most ``window`` futures in flight (see :func:`_run_tasks`)."""
    _run_tasks(client, ((function, args, on_result) for args in arguments), window=window, retries=retries,
               watch=watch)


def _run_tasks(client: Client, calls: Iterable[tuple[Callable, tuple, Callable[[Any], None]]], *, window: int,
               retries: int, watch: ClusterWatch | None = None) -> None:
    """Run ``function(*args)`` for every ``(function, args, on_result)``, at most ``window`` futures in flight.

    Results reach their ``on_result`` in completion order. Never one giant graph: the next future
    is submitted as each one finishes. Every wait is bounded:

    - a task that still fails after ``retries`` retries (dask reruns it; a worker that dies under
      it is replaced by another) cancels the rest and raises :class:`TaskFailedError` naming it;
    - a task cancelled because the client lost its scheduler is submitted again once the client
      has reconnected (at most :data:`MAX_RESUBMITS` times);
    - ``watch`` (:class:`~.cluster.ClusterWatch`) raises while nothing finishes if the scheduler
      stays unreachable or without workers past its bounds.
    """
    calls = iter(calls)
    watch = watch or ClusterWatch(client, worker_timeout=ClusterSpec.worker_timeout)
    submitted: dict[Any, tuple[tuple, int]] = {}

    def submit(call: tuple, resubmits: int = 0):
        function, args, _ = call
        future = client.submit(function, *args, pure=False, retries=retries)
        submitted[future.key] = (call, resubmits)
        return future

    in_flight = as_completed([submit(call) for call in itertools.islice(calls, window)])
    try:
        while not in_flight.is_empty():
            if not in_flight.has_ready():
                watch.check()
                with in_flight.thread_condition:
                    in_flight.thread_condition.wait(timeout=0.1)
                continue
            future = next(in_flight)
            call, resubmits = submitted.pop(future.key)
            try:
                if future.cancelled():
                    raise CancelledError
                if future.status == "error":
                    error = future.exception()
                    raise TaskFailedError(
                        f"{_describe(call)} failed on every one of its {retries + 1} attempt(s) ([cluster] "
                        f"retries = {retries}): {type(error).__name__}: {error}"
                    ) from error
                result = future.result(timeout=ANSWER_TIMEOUT)
            # OSError: the scheduler went away while sending the result; TimeoutError (an OSError): its
            # worker died after finishing and the result never came.
            except (CancelledError, OSError) as error:
                if resubmits >= MAX_RESUBMITS:
                    raise TaskFailedError(f"{_describe(call)} was lost {resubmits + 1} times with the dask "
                                          "scheduler; the build stopped, resumable") from None
                logger.warning("%s was lost with the client's scheduler (%s); submitting it again once the "
                               "scheduler answers", _describe(call), type(error).__name__)
                watch.wait_for_scheduler()
                in_flight.add(submit(call, resubmits + 1))
                continue
            call[2](result)
            next_call = next(calls, None)
            if next_call is not None:
                in_flight.add(submit(next_call))
    except BaseException:
        for future in list(in_flight.futures):
            future.cancel()
        raise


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
