"""A head start for a fresh in-process build: its first tiles compute while the rest of the pipeline is imported.

``basin-atlas build`` reads the spec, then imports the driver (zarr, fsspec, the store and task
modules: about 0.4 s), then the driver writes the template, takes the lock and opens the ledger.
None of that needs a tile, and the tile kernel releases the GIL, so the first tiles can compute on
one core meanwhile.  :func:`head_start` makes the in-process pool the build would make (the same
number of threads, so ``--workers`` still bounds the tiles computing at once) and submits to it the
first tiles the driver would prefetch (:func:`.schedule.prefetch_first_tiles`: the same tiles, in
the same order).  :func:`.driver.build` adopts the pool and these futures when its own rule
(:func:`.schedule.runs_in_process`) picks the in-process pool for this store, and closes them
otherwise.

Nothing changes in what is written: a kernel touches no store, and the tile tasks write these
results under the builder lock exactly as they write a prefetched tile.  A build that fails first
only drops them; no ledgered (finished) tile depends on them.

Its imports stay light (the spec, the plan, the costs, the certificate caches, the pool and the
kernels; no zarr, no dask): importing this module is what the head start runs ahead of.
"""

from __future__ import annotations

import logging
import math
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..kernels import ModelParameters, SimulationSettings, simulate_tile
from .certificates import cached_certificates
from .cluster import available_cores
from .costs import longest_first, tile_inputs
from .inprocess import InProcessClient
from .plan import TilePlan
from .spec import AtlasSpec

__all__ = ["HEAD_START_PER_THREAD", "MAX_POINTS_PER_THREAD", "HeadStart", "head_start", "simulate_plain_tile"]

logger = logging.getLogger(__name__)

#: Tiles per thread started ahead: :data:`.schedule.PREFETCH_PER_THREAD` (a test checks they agree).
HEAD_START_PER_THREAD = 2
#: The in-process pool's limit, :data:`.schedule.IN_PROCESS_POINTS_PER_THREAD` (a test checks they agree):
#: a larger build runs on dask, and a head start would only compute tiles to drop them.
MAX_POINTS_PER_THREAD = 2**22


@dataclass
class HeadStart:
    """An in-process pool and the futures of the first tiles' kernels, started before the driver was imported.

    Attributes:
        pool: the pool (``threads`` worker threads) the build adopts.
        threads: its thread count.
        futures: tile id -> future of the tile's ``(label, steps)``.
        adopted: set by the driver once the pool is its executor (it closes it then).
    """

    pool: InProcessClient
    threads: int
    futures: dict[str, Future] = field(default_factory=dict)
    adopted: bool = False

    def close(self) -> None:
        """Cancel the tiles not yet started and wait for the running ones (their results are dropped)."""
        self.pool.close()


def simulate_plain_tile(x, v, parameters: dict, phase: float, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """A tile's ``(label, steps)`` from :func:`.costs.tile_inputs` (a spec without [excitation]): ``tasks.simulate``'s
    computation, certificates through the same caches (:func:`.certificates.cached_certificates`)."""
    params, simulation = ModelParameters(**parameters), SimulationSettings(**settings)
    if simulation.classification == "certified":
        cached_certificates(params, simulation)
    return simulate_tile(x, v, params, phase, simulation)


def head_start(spec: AtlasSpec, store: str | Path, *, workers: int | None = None, scheduler: str | None = None,
               executor: str = "auto") -> HeadStart | None:
    """The pool of a fresh local in-process build with its first tiles submitted, or None where none applies.

    Args:
        spec: the atlas spec.  store: the build's ``--store`` (a local directory; a URL gets None).
        workers, scheduler, executor: the build's options of the same names.

    None for: a scheduler or a non-local cluster, ``executor`` other than "auto", an [excitation]
    spec, an object store, a store path that exists and is not an empty directory (a resume, or
    something the driver refuses: it need not wait for a tile first), or a plan over the in-process
    pool's size.  The caller closes a head start the driver did not adopt.
    """
    if executor != "auto" or scheduler or spec.cluster.scheduler or spec.cluster.kind != "local":
        return None
    if spec.excitation is not None or "://" in str(store) or not _fresh(Path(store)):
        return None
    threads = workers or spec.cluster.workers or available_cores()
    plan = TilePlan.from_spec(spec)
    if threads < 1 or math.prod(plan.shape) > MAX_POINTS_PER_THREAD * threads:
        return None
    pool = InProcessClient(threads)
    first = longest_first(spec, list(plan.tiles))[:HEAD_START_PER_THREAD * threads]
    futures = {tile.tile_id: pool.submit(simulate_plain_tile, *tile_inputs(spec, tile)) for tile in first}
    logger.debug("head start: %d tile(s) computing on %d thread(s) before the driver starts", len(futures), threads)
    return HeadStart(pool, threads, futures)


def _fresh(store: Path) -> bool:
    """Whether ``store`` does not exist yet or is an empty directory: a build that starts from nothing."""
    try:
        return not store.exists() or (store.is_dir() and not any(store.iterdir()))
    except OSError:
        return False
