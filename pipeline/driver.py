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
from .cluster import dask_client
from .ledger import BuildLock, Ledger
from .plan import GridSlice, Tile, TilePlan
from .spec import AtlasSpec

__all__ = [
    "BuildReport",
    "IncompleteAtlasError",
    "SpecMismatchError",
    "StoreStateError",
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


def compute_tile_eagerly(spec: AtlasSpec, tile: Tile) -> tuple[np.ndarray, np.ndarray]:
    """One tile's ``label`` (int8) and ``steps`` (int16) in memory: the eager twin of a tile task."""
    return _simulate(*tile_inputs(spec, tile))


def _simulate(x, v, parameters: dict, phase: float, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    from ..kernels import ModelParameters, SimulationSettings, simulate_tile

    return simulate_tile(x, v, ModelParameters(**parameters), phase, SimulationSettings(**settings))


def _tile_task(store: str, tile: Tile, x, v, parameters: dict, phase: float, settings: dict,
               expected_kernels: str) -> dict[str, Any]:
    """Dask task: compute one tile, write its chunks, return its id, digest and label counts.

    ``expected_kernels`` is the driver's :func:`kernels.kernels_fingerprint`; a worker with other
    kernels refuses the task before writing anything.
    """
    from ..kernels import kernels_fingerprint as worker_kernels

    if worker_kernels() != expected_kernels:
        # A worker running other kernel code must not write into this atlas at all.
        raise StoreStateError(
            f"worker kernels fingerprint {worker_kernels()!r} differs from the driver's {expected_kernels!r}; "
            "install the same basin-atlas version on every worker"
        )
    label, steps = _simulate(x, v, parameters, phase, settings)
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
) -> BuildReport:
    """Build (or resume) the atlas of ``spec`` in the local directory ``store``.

    Args:
        spec: the atlas spec.
        store: the store directory; created if absent, resumed if it holds this spec's atlas.
        workers: tiles computing at once on the local cluster (default: one per core); with a
            ``[cluster] kind = "slurm"`` spec, the number of SLURM jobs.
        scheduler: address of an existing dask scheduler ("tcp://host:8786").
        client: an existing dask client (overrides ``workers`` and ``scheduler``).
        progress: show a progress bar over finished tiles.

    Raises:
        SpecMismatchError: the store holds an atlas of a different spec.
        pipeline.ledger.BuilderLockedError: another builder is running on the store.
        StoreStateError: the path holds something that is not a resumable atlas.
        IncompleteAtlasError: tiles stayed missing or altered after being recomputed.
    """
    started = time.perf_counter()
    store = Path(store)
    _check_store_path(store)
    plan = TilePlan.from_spec(spec)
    if not (store / "zarr.json").exists():
        _initialize_atomically(spec, plan, store)
    with BuildLock(store / atlas_store.LOCK_NAME):
        ledger = Ledger(store / atlas_store.LEDGER_NAME)
        try:
            resumed = _check_resumable(spec, plan, store, ledger)
            with contextlib.ExitStack() as stack:
                if client is None:
                    client = stack.enter_context(dask_client(spec.cluster, workers=workers, scheduler=scheduler))
                client.run(atlas_store.configure_process)
                atlas_store.configure_process()
                computed, margin = _compute_and_finalize(client, spec, plan, store, ledger, progress)
        finally:
            ledger.close()
    counts = np.sum([record["counts"] for record in Ledger(store / atlas_store.LEDGER_NAME).tiles().values()], axis=0)
    fractions = {LABEL_NAMES[code]: float(count) / float(counts.sum()) for code, count in zip(LABEL_NAMES, counts)}
    report = BuildReport(str(store), spec.spec_hash, len(plan.tiles), computed, resumed, fractions, margin,
                         time.perf_counter() - started)
    logger.info("atlas %s complete: %d tiles (%d computed, %d resumed) in %.1f s",
                store, report.tiles_total, computed, resumed, report.seconds)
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


def _initialize_atomically(spec: AtlasSpec, plan: TilePlan, store: Path) -> None:
    """Write the template (``mode="w-"``) and its ledger record beside the store, then rename it into place.

    A store therefore either holds a complete template or does not exist. If another builder
    renamed its template in first, the rename fails and this one goes on as a resume.
    """
    from ..kernels import orbit_catalogue

    store.parent.mkdir(parents=True, exist_ok=True)
    staging = store.with_name(f".{store.name}.{uuid.uuid4().hex[:8]}.init")
    catalogues = {index: orbit_catalogue(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()}
    certificates = None
    if spec.settings.classification == "certified":
        from ..kernels import orbit_certificates

        # The proofs the tiles decide by (each worker proves the same again, deterministically).
        certificates = {index: orbit_certificates(spec.parameters_at(index), spec.settings)
                        for index in spec.parameter_indices()}
    atlas_store.initialize_store(staging, spec, plan, catalogues, certificates)
    ledger = Ledger(staging / atlas_store.LEDGER_NAME)
    ledger.append({"event": "template", "spec_hash": spec.spec_hash, "tiles": len(plan.tiles)})
    ledger.close()
    try:
        os.rename(staging, store)  # replaces at most an empty directory
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)
        if not (store / "zarr.json").exists():
            raise
        logger.info("another builder initialized %s first; resuming it", store)


def _check_resumable(spec: AtlasSpec, plan: TilePlan, store: Path, ledger: Ledger) -> int:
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
    if ledger.template_hash() != spec.spec_hash:
        raise StoreStateError(
            f"store {str(store)!r} has no template record in its ledger ({atlas_store.LEDGER_NAME}); it was not "
            "written by basin-atlas build. Build into a new --store."
        )
    atlas_store.remove_partial_files(store)
    done = len(set(ledger.tiles()) & set(plan.by_id()))
    if done:
        logger.info("resuming %s: %d of %d tiles already done", store, done, len(plan.tiles))
    return done


def _compute_and_finalize(client, spec, plan, store, ledger, progress) -> tuple[int, bool]:
    window = max(MIN_WINDOW, FUTURES_PER_THREAD * sum(client.nthreads().values()))
    retries = spec.cluster.retries
    computed = 0
    # A tile finalize finds missing or altered is invalidated and computed once more.
    for _attempt in range(2):
        done = ledger.tiles()
        # Longest first (LPT): with uneven tiles this keeps every worker busy until the end.
        pending = sorted((tile for tile in plan.tiles if tile.tile_id not in done),
                         key=lambda tile: -_estimated_cost(spec, tile))
        with tqdm(total=len(plan.tiles), initial=len(plan.tiles) - len(pending), unit="tile",
                  desc="tiles", disable=not progress, dynamic_ncols=True) as bar:
            def record(result: dict[str, Any]) -> None:
                ledger.append({"event": "tile", **result})
                bar.update(1)

            arguments = ((str(store), tile, *tile_inputs(spec, tile), kernels_fingerprint()) for tile in pending)
            _run_window(client, _tile_task, arguments, window=window, retries=retries, on_result=record)
        computed += len(pending)
        # The re-hash and the derived margin both only read the finished tiles, so they run side by
        # side; a margin computed over a tile found bad is computed again on the next pass.
        bad, margin_hashes = _check_tiles_and_margin(client, spec, plan, store, ledger.tiles(), window, retries)
        if not bad:
            break
        for tile_id, reason in bad.items():
            logger.warning("tile %s is %s; computing it again", tile_id, reason)
            ledger.append({"event": "invalid", "tile": tile_id, "reason": reason})
    else:
        raise IncompleteAtlasError(f"tiles still missing or altered after recomputing them: {sorted(bad)}")

    tile_hashes = {tile_id: record["hash"] for tile_id, record in sorted(ledger.tiles().items())}
    atlas_store.write_json_atomically(store / atlas_store.TILE_HASHES_NAME, {
        "spec_hash": spec.spec_hash, "algorithm": "pipeline.store.digest: sha256 over dtype, shape and little-endian bytes of label then steps",
        "tiles": tile_hashes, "margin": margin_hashes,
    })
    ledger.append({"event": "finalized", "tiles": len(tile_hashes), "margin": margin_hashes is not None})
    atlas_store.consolidate(store)  # last: readers see a complete atlas or no consolidated metadata
    return computed, margin_hashes is not None


def _check_tiles_and_margin(client, spec, plan, store, ledgered, window, retries):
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
    calls = [(_rehash_task, (str(store), row), hashes.update) for row in rows.values()]
    margin_hashes: dict[str, str] | None = None
    if _margin_kernel() is None:
        logger.warning("kernels.basin_margin is not available; the atlas is built without 'margin'")
    else:
        atlas_store.add_margin_array(store, plan)
        margin_hashes = {}
        shape = (spec.grid_x.n, spec.grid_v.n)
        # Margin tasks first: one per slice, they are the longest.
        calls = [(_margin_task, (str(store), grid_slice, shape), margin_hashes.update)
                 for grid_slice in plan.slices()] + calls
    _run_tasks(client, calls, window=window, retries=retries)
    for tile in present:
        if tile.tile_id not in ledgered:
            bad[tile.tile_id] = "missing from the ledger"
        elif hashes[tile.tile_id] != ledgered[tile.tile_id]["hash"]:
            bad[tile.tile_id] = "altered"
    return bad, (dict(sorted(margin_hashes.items())) if margin_hashes is not None else None)


def _run_window(client: Client, function: Callable, arguments: Iterable[tuple], *, window: int, retries: int,
                on_result: Callable[[Any], None]) -> None:
    """Run ``function(*args)`` for every args tuple, at most ``window`` futures in flight (see :func:`_run_tasks`)."""
    _run_tasks(client, ((function, args, on_result) for args in arguments), window=window, retries=retries)


def _run_tasks(client: Client, calls: Iterable[tuple[Callable, tuple, Callable[[Any], None]]], *, window: int,
               retries: int) -> None:
    """Run ``function(*args)`` for every ``(function, args, on_result)``, at most ``window`` futures in flight.

    Results reach their ``on_result`` in completion order. Never one giant graph: the next future
    is submitted as each one finishes. A task that still fails after ``retries`` retries cancels
    the rest and re-raises its error.
    """
    calls = iter(calls)
    callbacks = {}

    def submit(call: tuple):
        function, args, on_result = call
        future = client.submit(function, *args, pure=False, retries=retries)
        callbacks[future.key] = on_result
        return future

    in_flight = as_completed([submit(call) for call in itertools.islice(calls, window)])
    try:
        for future in in_flight:
            callbacks.pop(future.key)(future.result())
            next_call = next(calls, None)
            if next_call is not None:
                in_flight.add(submit(next_call))
    except BaseException:
        for future in list(in_flight.futures):
            future.cancel()
        raise
