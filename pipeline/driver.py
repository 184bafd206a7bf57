"""The build driver: ``build(spec, store)`` orchestrates one build (ARCHITECTURE.md "Data flow").

1. check the plan's size against the limits (:mod:`.estimate`) and that the store may be built
   into (:mod:`.initialize`);
2. start the executor (:mod:`.schedule`: an in-process thread pool for a small local build, else
   a dask cluster, started on a thread of its own) and, meanwhile, write the template (a
   directory's atomically, an object store's under its lock); take the builder lock
   (:mod:`.ledger`) and, on an existing store, check that it holds this spec's atlas;
3. compute the pending tiles and finalize (:mod:`.finalize`): the tile, re-hash and margin
   tasks (:mod:`.tasks`) run in a bounded window, the driver ledgers each finished tile, then
   the checks, the tile-hash manifest and the consolidated metadata.

The pieces share one :class:`.run.BuildRun`, made here once the lock is held.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..atlas.schema import label_names
from ..atlas.stores import StoreLocation
from ..kernels.errors import BasinAtlasError
from . import store as atlas_store
from .cluster import bounded_call
from .estimate import check_limits, estimate_build, parse_size
from .finalize import compute_and_finalize
from .head_start import HeadStart
from .initialize import (
    check_resumable,
    check_store_before_writing,
    has_template,
    initialize_atomically,
    initialize_remote,
)
from .inprocess import InProcessClient
from .ledger import BuildLedger, LedgerState, open_ledger
from .locks import builder_lock
from .objects import read_store_file
from .plan import TilePlan
from .run import BuildOptions, BuildRun
from .schedule import (
    BuildExecutor,
    cluster_watch,
    local_threads,
    prefetch_first_tiles,
    runs_in_process,
    start_executor,
    window_size,
)
from .spec import AtlasSpec
from .tasks import KeptLabels

if TYPE_CHECKING:  # distributed is imported only when a build runs on a dask cluster
    from distributed import Client

__all__ = ["BuildReport", "build"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BuildReport:
    """What a build did.

    Attributes:
        store: the store path.
        spec_hash: the atlas's spec hash.
        tiles_total: tiles in the plan.
        tiles_computed: tiles computed by this run (including any recomputed at finalize).
        tiles_resumed: tiles taken from the ledger of an earlier run and found intact (a ledgered tile
            whose chunks finalize found missing or altered is computed again and counts as computed).
        label_fractions: label name -> fraction of all grid points of the atlas.
        margin: whether the derived ``margin`` variable was computed; every finished build derives
            it, so this is always True (kept for readers of the report).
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


def build(spec: AtlasSpec, store: str | Path, *, workers: int | None = None, scheduler: str | None = None,
          client: Client | None = None, progress: bool = True, storage_options: dict | None = None,
          break_lock: bool = False, simulate: Callable | None = None, max_store_size: int | str | None = None,
          max_memory: int | str | None = None, confirmed: bool = False, executor: str = "auto",
          head_start: HeadStart | None = None) -> BuildReport:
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
            :mod:`pipeline.locks`); a local store's OS lock never outlives its holder.
        simulate: replaces the kernels in the tile tasks (``(x, v, parameters, phase, settings)
            -> (label, steps)``), to measure the driver without computing tiles.
        max_store_size, max_memory: limits on the plan's store size and driver memory (bytes or
            "200GB"; defaults in :mod:`pipeline.estimate`); a plan over either is refused unless
            ``confirmed``.
        executor: "auto" (default: the rule of :func:`.schedule.runs_in_process`: a small build on
            this machine runs on an in-process thread pool, same task functions, same atlas) or
            "dask" (always a dask cluster: the embedded LocalCluster of ``workers`` threads when no
            scheduler is given). A scheduler, SLURM or a given ``client`` always use dask.
        head_start: the pool and first tiles of :func:`.head_start.head_start`, started before this
            module was imported; adopted (and closed by the build) when this build runs on the
            in-process pool of that many threads, else closed here.

    Raises:
        SpecMismatchError: the store holds an atlas of a different spec.
        pipeline.locks.BuilderLockedError: another builder is running on the store.
        StoreStateError: the path holds something that is not a resumable atlas.
        IncompleteAtlasError: tiles stayed missing or altered after being recomputed.
        BasinAtlasError: an object store cannot be reached (missing bucket, refused credentials, no endpoint).
        pipeline.estimate.PlanTooLargeError: the plan exceeds a limit and was not confirmed.
    """
    started = time.perf_counter()
    options = BuildOptions(workers=workers, scheduler=scheduler, client=client, progress=progress,
                           break_lock=break_lock, simulate=simulate, executor=executor)
    location = StoreLocation.of(store, storage_options)
    plan = TilePlan.from_spec(spec)
    _check_limits(spec, plan, max_store_size, max_memory, confirmed)
    check_store_before_writing(location)
    # The executor starts first (a cluster on a thread of its own) and comes up while the template is written;
    # an atlas already finalized for this spec is only re-checked, which needs no cluster.
    tasks_executor = (_finished_atlas_executor(spec, plan, location, options)
                      or _head_start_executor(head_start, spec, plan, location, options)
                      or start_executor(spec, plan, options))
    try:
        prefetched = (dict(head_start.futures) if head_start is not None and head_start.adopted
                      else _prefetch(spec, plan, location, tasks_executor, options.simulate))
        setup = _Setup(spec, plan, location, options, tasks_executor, prefetched)
        outcome = _build_locked(setup)
    finally:
        tasks_executor.close()
    return _report(spec, plan, outcome, started)


def _finished_atlas_executor(spec: AtlasSpec, plan: TilePlan, location: StoreLocation,
                             options: BuildOptions) -> BuildExecutor | None:
    """An in-process pool when the store already holds this spec's finalized atlas (its tile-hash manifest names
    every tile) and the build runs on this machine; else None. A resume then re-checks the tiles without the
    seconds a dask cluster takes to start and stop (``--executor dask`` included)."""
    if options.client is not None or options.scheduler or spec.cluster.scheduler or spec.cluster.kind != "local":
        return None
    try:
        text = read_store_file(location, atlas_store.TILE_HASHES_NAME)
        document = json.loads(text) if text else {}
    except (BasinAtlasError, ValueError, OSError):
        return None  # the build's own checks report a damaged store
    if document.get("spec_hash") != spec.spec_hash or len(document.get("tiles") or ()) != len(plan.tiles):
        return None
    threads = local_threads(spec, options.workers)
    logger.info("%s holds this spec's finalized atlas: re-checking it on an in-process thread pool of %d thread(s), "
                "no dask cluster", location.url, threads)
    pool = InProcessClient(threads)
    return BuildExecutor(pool, close=pool.close)


def _head_start_executor(head: HeadStart | None, spec: AtlasSpec, plan: TilePlan, location: StoreLocation,
                         options: BuildOptions) -> BuildExecutor | None:
    """The head start's pool when this is the fresh in-process build it was made for (same thread count, real
    kernels, no template yet); else None, and a head start that does not fit is closed (its results dropped)."""
    if head is None:
        return None
    if (options.simulate is None and not location.remote and not has_template(location)
            and runs_in_process(spec, plan, workers=options.workers, scheduler=options.scheduler,
                                client=options.client, executor=options.executor)
            and head.threads == local_threads(spec, options.workers) and set(head.futures) <= set(plan.by_id())):
        head.adopted = True
        logger.info("in-process thread pool: %d thread(s) computing tiles, %d started ahead", head.threads,
                    len(head.futures))
        return BuildExecutor(head.pool, close=head.pool.close)
    head.close()
    return None


def _check_limits(spec: AtlasSpec, plan: TilePlan, max_store_size, max_memory, confirmed: bool) -> None:
    """Refuse a plan over the store-size or driver-memory limit unless ``confirmed`` (see :mod:`.estimate`)."""
    check_limits(estimate_build(spec, calibrate=False, plan=plan),
                 max_store_bytes=None if max_store_size is None else parse_size(max_store_size, "max_store_size"),
                 max_memory_bytes=None if max_memory is None else parse_size(max_memory, "max_memory"),
                 confirmed=confirmed)


@dataclass(frozen=True)
class _Setup:
    """What the driver holds before it takes the lock: the spec, its plan, the store, the options, the executor."""

    spec: AtlasSpec
    plan: TilePlan
    location: StoreLocation
    options: BuildOptions
    executor: BuildExecutor
    prefetched: dict


@dataclass(frozen=True)
class _Outcome:
    """What the build under the lock did: the store's URL, its ledger state, tiles computed and resumed."""

    url: str
    state: LedgerState
    computed: int
    resumed: int


def _prefetch(spec: AtlasSpec, plan: TilePlan, location, executor: BuildExecutor, simulate: Callable | None) -> dict:
    """The first tiles' kernels, started on a fresh in-process build's pool before its template exists."""
    pool = executor.ready_client()
    if isinstance(pool, InProcessClient) and not has_template(location):
        return prefetch_first_tiles(spec, plan, pool, simulate)
    return {}


def _build_locked(setup: _Setup) -> _Outcome:
    """A local store's template written atomically, then the rest of the build under the builder lock."""
    location = setup.location
    created = False
    if location.remote:
        lock = builder_lock(location, break_lock=setup.options.break_lock)
    else:
        created = not has_template(location) and initialize_atomically(
            setup.spec, setup.plan, Path(location.url), pool=setup.executor.ready_client())
        lock = builder_lock(location)
    with lock:
        ledger = open_ledger(location)
        if location.remote:
            ledger.lock = lock  # a segment write after losing the lock is refused
        try:
            return _build_under_lock(setup, ledger, created)
        finally:
            try:
                setup.executor.close()  # inside the lock: no task of this build runs on after it is released
            finally:
                ledger.close()


def _build_under_lock(setup: _Setup, ledger: BuildLedger, created: bool) -> _Outcome:
    """An object store's template, the resume checks, the run object, then compute and finalize."""
    spec, plan, location = setup.spec, setup.plan, setup.location
    state = ledger.state(plan)
    members = None  # the template's array metadata, when this run wrote it (consolidation)
    if location.remote and state.template_hash is None:
        members = initialize_remote(spec, plan, location, ledger)
        state = ledger.state(plan)
        created = True
    resumed = check_resumable(spec, plan, location, state, created=created)
    if resumed:
        ledger.compact()
    # The template is fixed from here on: every process may cache its opened arrays for this run.
    location = location.with_token(uuid.uuid4().hex)
    client = setup.executor.client()
    bounded_call(client.run, atlas_store.configure_process, what="the dask workers (configure_process)")
    atlas_store.configure_process()
    run = BuildRun(spec=spec, plan=plan, location=location, ledger=ledger, state=state, client=client,
                   window=window_size(client), retries=spec.cluster.retries, watch=cluster_watch(spec, client),
                   options=setup.options, prefetched=setup.prefetched,
                   kept=KeptLabels() if isinstance(client, InProcessClient) else None, created=created,
                   members=members)
    computed = compute_and_finalize(run)
    # A ledgered tile that finalize found missing or altered was computed again, not resumed.
    return _Outcome(location.url, state, computed.computed, resumed - computed.redone)


def _report(spec: AtlasSpec, plan: TilePlan, outcome: _Outcome, started: float) -> BuildReport:
    counts = outcome.state.total_counts()
    names = label_names(plan.orbits if spec.excitation is not None else None)  # an excitation's own orbits
    fractions = {names[code]: float(counts[code + 1]) / float(counts.sum()) for code in names}
    report = BuildReport(outcome.url, spec.spec_hash, len(plan.tiles), outcome.computed, outcome.resumed, fractions,
                         True, time.perf_counter() - started)
    logger.info("atlas %s complete: %d tiles (%d computed, %d resumed) in %.1f s",
                outcome.url, report.tiles_total, outcome.computed, outcome.resumed, report.seconds)
    return report
