"""The run object: what one build's pieces (scheduling, finalize) share, made once by the driver."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..atlas.stores import StoreLocation
from .cluster import ClusterWatch
from .ledger import BuildLedger, LedgerState
from .plan import TilePlan
from .spec import AtlasSpec
from .tasks import KeptLabels

__all__ = ["BuildOptions", "BuildRun"]


@dataclass(frozen=True)
class BuildOptions:
    """How ``build`` was asked to run: its arguments beyond the spec, the store and the plan limits.

    Attributes:
        workers: tiles computing at once on the local cluster or pool (None: one per core), or
            the number of SLURM jobs.
        scheduler: address of an existing dask scheduler, or None.
        client: an existing dask client, or None.
        progress: show a progress bar over finished tiles.
        break_lock: take over an object store's lock whose builder died.
        simulate: replaces the kernels in the tile tasks (see :func:`.tasks.simulate`), or None.
        executor: "auto" or "dask" (:data:`.cluster.EXECUTORS`).
    """

    workers: int | None = None
    scheduler: str | None = None
    client: Any = None
    progress: bool = True
    break_lock: bool = False
    simulate: Callable | None = None
    executor: str = "auto"


@dataclass(frozen=True)
class BuildRun:
    """One build under its lock: the spec and plan, where the tiles go and how their tasks run.

    Attributes:
        spec: the atlas spec.
        plan: its tile plan.
        location: the store, with this run's token (the template is fixed from here on).
        ledger: the store's ledger; the driver is its only writer.
        state: the ledger replayed over the plan, kept up to date as tiles finish.
        client: where the tasks run (a dask ``Client`` or an :class:`.inprocess.InProcessClient`).
        window: most task futures in flight at once.
        retries: how often a failed task is run again before the build fails.
        watch: the bounds on a dask cluster's faults; None for the in-process pool.
        options: how ``build`` was asked to run (its progress bar and kernel replacement are read here).
        prefetched: tile id -> future of a tile's kernel result started before the template existed.
        kept: the in-process build's :class:`.tasks.KeptLabels`; None on dask.
        created: whether this run wrote the template (a fresh store).
        members: the template's array metadata when this run wrote it (for consolidation), else None.
    """

    spec: AtlasSpec
    plan: TilePlan
    location: StoreLocation
    ledger: BuildLedger
    state: LedgerState
    client: Any
    window: int
    retries: int
    watch: ClusterWatch | None = None
    options: BuildOptions = field(default_factory=lambda: BuildOptions(progress=False))
    prefetched: dict = field(default_factory=dict)
    kept: KeptLabels | None = None
    created: bool = False
    members: dict | None = None
