"""An in-process thread pool that runs build tasks through the slice of the dask ``Client`` API the driver uses.

A small local build (:data:`.schedule.IN_PROCESS_POINTS_PER_THREAD`) runs on this instead of an
embedded ``LocalCluster``. The LocalCluster of a local build is one in-process worker whose
threads call the very same task functions, so the pool changes nothing a build guarantees:

- the same task functions (:mod:`.tasks`: ``tile_task``, ``rehash_task``, ``margin_task``) run in
  threads of the driver's process, as they do on the LocalCluster's worker, so the atlas is
  bit-identical (a test compares both with dask worker processes);
- the driver stays the ledger's only writer and still sees results in completion order, so a
  build killed at any instant resumes exactly as on a dask cluster;
- a failed task is run again up to ``retries`` times, like ``client.submit(..., retries=N)``;
- the driver's window still bounds the futures in flight.

What it saves is importing ``distributed`` and starting a scheduler, a worker and their event
loop, which for a build of a few seconds is most of its fixed cost (measured by
``benchmarks/pipeline.py``). It has no dashboard: nobody watches one for a build that short.
"""

from __future__ import annotations

import collections
import itertools
import logging
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from ..kernels.errors import BasinAtlasError

__all__ = ["InProcessAsCompleted", "InProcessClient"]

logger = logging.getLogger(__name__)


def _with_retries(function: Callable, args: tuple, retries: int) -> Any:
    for attempt in range(retries + 1):
        try:
            return function(*args)
        except Exception as error:
            if attempt == retries:
                raise
            logger.warning("task %s failed (%s: %s); running it again (%d of %d retries left)",
                           getattr(function, "__name__", function), type(error).__name__, error,
                           retries - attempt, retries)
    raise AssertionError("unreachable")  # pragma: no cover


class InProcessClient:
    """``threads`` worker threads in this process, with ``submit``/``run``/``nthreads`` like a dask Client.

    Use it as a context manager; leaving it waits for running tasks and cancels queued ones.
    """

    dashboard_link = None

    def __init__(self, threads: int):
        if threads < 1:
            raise BasinAtlasError(f"workers={threads!r} is invalid; give at least 1 tile at once")
        self._threads = threads
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="basin-atlas-task")
        self._keys = itertools.count()

    def submit(self, function: Callable, *args: Any, pure: bool = False, retries: int = 0) -> Future:
        """Run ``function(*args)`` on a pool thread; the future carries a unique ``key`` like a dask future."""
        del pure  # every task is impure (it writes its chunks); the argument is there for API parity
        future = self._pool.submit(_with_retries, function, args, retries or 0)
        future.key = f"{getattr(function, '__name__', 'task')}-{next(self._keys)}"
        return future

    def run(self, function: Callable) -> dict[str, Any]:
        """``function()`` once, in this process (the only "worker"), like ``Client.run``."""
        return {"in-process": function()}

    def nthreads(self) -> dict[str, int]:
        return {"in-process": self._threads}

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> InProcessClient:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


class InProcessAsCompleted:
    """``distributed.as_completed`` for :class:`InProcessClient` futures: yields each once it is done.

    Futures may be added while iterating; iteration ends when every added future was yielded.
    Like distributed's, it has ``count``, ``is_empty``, ``has_ready`` and a ``thread_condition``
    notified whenever a future finishes, so the driver can wait on it with a timeout.
    """

    def __init__(self, futures: Iterable[Future] = ()):
        self.thread_condition = threading.Condition()
        self._ready: collections.deque[Future] = collections.deque()
        self.futures: set[Future] = set()
        for future in futures:
            self.add(future)

    def add(self, future: Future) -> None:
        with self.thread_condition:
            self.futures.add(future)
        future.add_done_callback(self._finished)  # runs at once (here) if it is done already

    def _finished(self, future: Future) -> None:
        with self.thread_condition:
            self._ready.append(future)
            self.thread_condition.notify_all()

    def count(self) -> int:
        """Futures added and not yet yielded."""
        with self.thread_condition:
            return len(self.futures)

    def is_empty(self) -> bool:
        return not self.count()

    def has_ready(self) -> bool:
        """Whether a finished future waits to be yielded."""
        with self.thread_condition:
            return bool(self._ready)

    def __iter__(self) -> InProcessAsCompleted:
        return self

    def __next__(self) -> Future:
        with self.thread_condition:
            if not self.futures:
                raise StopIteration
            while not self._ready:
                self.thread_condition.wait()
            future = self._ready.popleft()
            self.futures.discard(future)
            return future
