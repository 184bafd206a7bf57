"""Where a build's tasks run and how many at once: the executor and the bounded task window.

- :func:`runs_in_process` is the rule between the in-process thread pool
  (:class:`.inprocess.InProcessClient`) and a dask cluster; :func:`start_executor` starts the one
  it picks (a dask cluster on a thread of its own, see :class:`BuildExecutor`), so the cluster
  comes up while the driver writes the template.
- :func:`prefetch_first_tiles` starts an in-process build's first kernels before its template exists.
- :func:`run_tasks` runs task calls in a window of at most ``window`` futures fed from
  ``as_completed``, never as one giant graph; :class:`TaskQueue` orders them (tiles, then margins,
  then row re-hashes) and may be refilled by results.

The task bodies are in :mod:`.tasks`; this module only schedules them.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import heapq
import itertools
import logging
import math
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import CancelledError
from typing import TYPE_CHECKING, Any

from ..atlas.compilation import install_compile_notice
from ..kernels.errors import BasinAtlasError
from . import tasks
from .cluster import (
    ANSWER_TIMEOUT,
    EXECUTORS,
    ClusterSpec,
    ClusterWatch,
    available_cores,
    bounded_call,
    dask_client,
)
from .costs import longest_first, tile_inputs
from .errors import TaskFailedError
from .inprocess import InProcessAsCompleted, InProcessClient
from .plan import GridSlice, Tile, TilePlan
from .run import BuildOptions
from .spec import AtlasSpec

if TYPE_CHECKING:  # distributed is imported only when a build runs on a dask cluster
    from distributed import Client

__all__ = [
    "FUTURES_PER_THREAD",
    "IN_PROCESS_POINTS_PER_THREAD",
    "MARGIN",
    "MAX_RESUBMITS",
    "MIN_WINDOW",
    "PREFETCH_PER_THREAD",
    "REHASH",
    "TILE",
    "BuildExecutor",
    "TaskQueue",
    "cluster_watch",
    "prefetch_first_tiles",
    "prefetched_simulate",
    "run_tasks",
    "runs_in_process",
    "start_executor",
    "window_size",
]

logger = logging.getLogger(__name__)
install_compile_notice()  # a fresh install waits seconds on numba before the first tile: say so

#: Futures in flight per worker thread, and at least this many in all: enough to keep every thread
#: busy across the driver's round trips, few enough that the scheduler never holds a giant graph.
FUTURES_PER_THREAD = 4
MIN_WINDOW = 16
#: A local build of at most this many grid points per thread runs on an in-process thread pool
#: (:class:`.inprocess.InProcessClient`) instead of a LocalCluster: below it, importing and
#: starting a LocalCluster is a sizeable share of the build (the measurement behind the figure
#: is in ``benchmarks/pipeline.py``); above it, its dashboard starts to be worth watching. The
#: task functions, hence the atlas, are the same either way.
IN_PROCESS_POINTS_PER_THREAD = 2**22
#: How often one task is submitted again after the client lost its scheduler and cancelled it.
MAX_RESUBMITS = 3
#: Tiles per pool thread whose kernels start before the template exists: an object store's
#: template (tens of PUTs) takes as long as a few tiles; a directory's, a few milliseconds.
PREFETCH_PER_THREAD = 2
#: Task classes, in the order :class:`TaskQueue` hands them out: tiles (longest first) before
#: margins (one per slice, the longer checks) before row re-hashes.
TILE, MARGIN, REHASH = range(3)


def runs_in_process(spec: AtlasSpec, plan: TilePlan, *, workers: int | None = None, scheduler: str | None = None,
                    client: Client | None = None, executor: str = "auto") -> bool:
    """Whether ``build`` runs this plan on the in-process thread pool rather than on dask.

    The rule: a build on this machine (no client, no scheduler address, ``[cluster] kind =
    "local"``) of at most :data:`IN_PROCESS_POINTS_PER_THREAD` grid points per thread, into a
    directory or an object store alike (the pool's threads write their chunks through the same
    store calls a dask worker makes). It is decided on the whole plan, so a resumed build runs
    where it started.
    """
    if executor not in EXECUTORS:
        raise BasinAtlasError(f"executor={executor!r} is not one of {EXECUTORS}")
    if executor == "dask" or client is not None or scheduler or spec.cluster.scheduler or spec.cluster.kind != "local":
        return False
    return math.prod(plan.shape) <= IN_PROCESS_POINTS_PER_THREAD * local_threads(spec, workers)


def local_threads(spec: AtlasSpec, workers: int | None) -> int:
    """Threads of a local build: ``workers``, else the spec's ``[cluster] workers``, else one per core."""
    threads = workers or spec.cluster.workers or available_cores()
    if threads < 1:
        raise BasinAtlasError(f"workers={threads!r} is invalid; give at least 1 tile at once")
    return threads


class BuildExecutor:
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
    def in_background(cls, context: Callable[[], contextlib.AbstractContextManager]) -> BuildExecutor:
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
        """The client, once it is up; raises what stopped it from starting."""
        return self._ready.result()

    def ready_client(self):
        """The client if it is up already (a given client, the in-process pool), else None; never waits."""
        return self._ready.result() if self._ready.done() and self._ready.exception() is None else None

    def close(self) -> None:
        """Leave the cluster (or shut the pool down), waiting for running tasks; a second call does nothing."""
        close, self._close = self._close, None
        if close is not None:
            close()
        self._release.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            self._closed.result()


def start_executor(spec: AtlasSpec, plan: TilePlan, options: BuildOptions) -> BuildExecutor:
    """The executor :func:`runs_in_process` picks for this build, started (a dask cluster: in the background).

    ``options`` gives the build's ``client``, ``workers``, ``scheduler`` and ``executor``.
    """
    if options.client is not None:
        return BuildExecutor(options.client)
    workers, scheduler = options.workers, options.scheduler
    if runs_in_process(spec, plan, workers=workers, scheduler=scheduler, executor=options.executor):
        threads = local_threads(spec, workers)
        logger.info("in-process thread pool: %d thread(s) computing tiles", threads)
        pool = InProcessClient(threads)
        return BuildExecutor(pool, close=pool.close)
    if spec.cluster.kind == "slurm" and not (scheduler or spec.cluster.scheduler):
        # dask-jobqueue installs signal handlers when imported, which only the main thread may do;
        # it is imported here, not at module level, because it is an optional extra ([slurm]).
        with contextlib.suppress(ImportError):  # a missing [slurm] extra is reported by slurm_cluster
            import dask_jobqueue  # noqa: F401
    return BuildExecutor.in_background(lambda: dask_client(spec.cluster, workers=workers, scheduler=scheduler))


def window_size(client) -> int:
    """The bounded window of a build on ``client``: :data:`FUTURES_PER_THREAD` per thread, at least :data:`MIN_WINDOW`."""
    return max(MIN_WINDOW, FUTURES_PER_THREAD * sum(bounded_call(client.nthreads).values()))


def cluster_watch(spec: AtlasSpec, client) -> ClusterWatch | None:
    """The bounds on a dask cluster's faults; None for the in-process pool, which has no scheduler to lose."""
    if isinstance(client, InProcessClient):
        return None
    return ClusterWatch(client, worker_timeout=spec.cluster.worker_timeout)


def prefetch_first_tiles(spec: AtlasSpec, plan: TilePlan, pool: InProcessClient,
                         simulate: Callable | None) -> dict[str, concurrent.futures.Future]:
    """Start the kernels of the tiles a fresh in-process build runs first, before its template exists.

    A kernel touches no store, so the pool's threads need not idle while the driver writes the
    template, takes the lock and opens the ledger (on an object store, tens of PUTs). The tile
    tasks take these results (:func:`prefetched_simulate`) and write them under the lock as
    usual: the store sees exactly what it would have seen. Results the build never asks for (it
    fails first, or another builder got there) are dropped with the pool.
    """
    first = longest_first(spec, list(plan.tiles))[:PREFETCH_PER_THREAD * sum(pool.nthreads().values())]
    return {tile.tile_id: pool.submit(simulate or tasks.simulate, *tile_inputs(spec, tile)) for tile in first}


def prefetched_simulate(future: concurrent.futures.Future, simulate: Callable | None) -> Callable:
    """A ``simulate`` for one tile task: the prefetched result, or a fresh computation if that failed."""
    def result(*inputs):
        try:
            return future.result()
        except Exception:  # noqa: BLE001 - computed again here, so a real kernel error fails this task as usual
            return (simulate or tasks.simulate)(*inputs)
    return result


#: One task call: ``(function, args, on_result)``.
Call = tuple[Callable, tuple, Callable[[Any], None]]


class TaskQueue:
    """The calls of :func:`run_tasks` as a priority queue that results may add to.

    Hands out the lowest class first (:data:`TILE` ...), in push order within a class. Unlike a
    generator it may run dry and be refilled: :func:`run_tasks` asks it again after every result.
    """

    def __init__(self):
        self._heap: list[tuple[int, int, Call]] = []
        self._order = itertools.count()

    def push(self, task_class: int, call: Call) -> None:
        heapq.heappush(self._heap, (task_class, next(self._order), call))

    def __iter__(self) -> TaskQueue:
        return self

    def __next__(self) -> Call:
        if not self._heap:
            raise StopIteration
        return heapq.heappop(self._heap)[2]


def run_tasks(client: Client, calls: Iterable[Call], *, window: int, retries: int,
              watch: ClusterWatch | None = None) -> None:
    """Run ``function(*args)`` for every ``(function, args, on_result)``, at most ``window`` futures in flight.

    Results reach their ``on_result`` in completion order. Never one giant graph: the next futures
    are submitted as each one finishes, up to ``window``; ``calls`` may be a :class:`TaskQueue`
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
    tasks_window = _Window(client, retries, watch, in_process)
    in_flight = _as_completed(client, [tasks_window.submit(call) for call in itertools.islice(calls, window)])
    tasks_window.in_flight = in_flight
    try:
        while not in_flight.is_empty():
            if not in_flight.has_ready():
                if watch is not None:
                    watch.check()
                with in_flight.thread_condition:
                    in_flight.thread_condition.wait(timeout=0.1)
                continue
            if tasks_window.finish(next(in_flight)):
                # Top the window up: an on_result may have added calls (a TaskQueue is asked again).
                for next_call in itertools.islice(calls, window - in_flight.count()):
                    in_flight.add(tasks_window.submit(next_call))
    except BaseException:
        for future in list(in_flight.futures):
            future.cancel()
        raise


class _Window:
    """The futures :func:`run_tasks` has in flight: what each one runs, and what becomes of it when it finishes."""

    def __init__(self, client, retries: int, watch: ClusterWatch | None, in_process: bool):
        self.client, self.retries, self.watch, self.in_process = client, retries, watch, in_process
        self.submitted: dict[Any, tuple[Call, int]] = {}
        self.in_flight = None  # the as_completed iterator, set once the first futures are submitted

    def submit(self, call: Call, resubmits: int = 0):
        function, args, _ = call
        future = self.client.submit(function, *args, pure=False, retries=self.retries)
        self.submitted[future.key] = (call, resubmits)
        return future

    def finish(self, future) -> bool:
        """Hand a finished future's result to its ``on_result`` (True), or submit it again if it was lost (False)."""
        call, resubmits = self.submitted.pop(future.key)
        try:
            if future.cancelled():
                raise CancelledError
            error = _task_error(future, self.in_process)
            if error is not None:
                raise TaskFailedError(
                    f"{_describe(call)} failed on every one of its {self.retries + 1} attempt(s) ([cluster] "
                    f"retries = {self.retries}): {type(error).__name__}: {error}"
                ) from error
            result = future.result(timeout=ANSWER_TIMEOUT)
        # OSError: the scheduler went away while sending the result; TimeoutError (an OSError): its
        # worker died after finishing and the result never came.
        except (CancelledError, OSError) as error:
            if self.watch is None:  # in-process: nothing is lost with a scheduler
                raise
            if resubmits >= MAX_RESUBMITS:
                raise TaskFailedError(f"{_describe(call)} was lost {resubmits + 1} times with the dask "
                                      "scheduler; the build stopped, resumable") from None
            logger.warning("%s was lost with the client's scheduler (%s); submitting it again once the "
                           "scheduler answers", _describe(call), type(error).__name__)
            self.watch.wait_for_scheduler()
            self.in_flight.add(self.submit(call, resubmits + 1))
            return False
        call[2](result)
        return True


def _task_error(future, in_process: bool) -> BaseException | None:
    """The error a finished, not cancelled future ended with, or ``None``; never waits."""
    if in_process:
        return future.exception()
    return future.exception() if future.status == "error" else None


def _describe(call: Call) -> str:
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
    from distributed import as_completed  # the [build] extra's heavy import, only for a dask build

    return as_completed(futures, loop=client.loop)  # the build's client is not dask's default (cluster.py)
