"""Where tiles compute: the ``[cluster]`` settings, dask clients and clusters, the cores available.

Execution settings are never part of the spec hash (:mod:`.spec`), so an atlas started on a
laptop can be resumed on a cluster. ``distributed`` and ``dask_jobqueue`` are imported only
when a client is made, so reading a spec or verifying a store does not pay for them.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import logging
import os
import socket
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..kernels.errors import BasinAtlasError

if TYPE_CHECKING:
    from distributed import Client

__all__ = [
    "ANSWER_TIMEOUT",
    "EXECUTORS",
    "COMPUTE_DASK_CONFIG",
    "CONNECT_TIMEOUT",
    "SCHEDULER_LOST_TIMEOUT",
    "TEST_FAULTS_VARIABLE",
    "ClusterSpec",
    "ClusterWatch",
    "SchedulerLostError",
    "SlurmSpec",
    "available_cores",
    "bounded_call",
    "compute_dask_config",
    "compute_dask_environment",
    "dask_client",
    "inject_test_fault",
    "slurm_cluster",
]

logger = logging.getLogger(__name__)

#: Seconds to wait for an existing scheduler before giving up with one clear error.
CONNECT_TIMEOUT = 10

#: Seconds the driver waits for a lost scheduler to answer again before the build fails.
SCHEDULER_LOST_TIMEOUT = 60

#: Seconds the driver waits for one answer of the scheduler (a task's result, the workers' threads).
ANSWER_TIMEOUT = 60

#: Seconds between the driver's checks of the cluster while no task finishes.
_CHECK_INTERVAL = 5.0

#: Environment variable naming a JSON file of faults that tile tasks inject: tests only (see
#: :func:`inject_test_fault`). Unset in every real build.
TEST_FAULTS_VARIABLE = "BASIN_ATLAS_TEST_FAULTS"


class SchedulerLostError(BasinAtlasError):
    """The dask scheduler (or every worker) stayed unreachable past its bound; the build stops, resumable."""


#: dask settings for the scheduler and workers a build starts itself (the embedded LocalCluster, a
#: SLURM cluster), and for ``dask worker`` processes started by hand (README, "Your own dask
#: cluster"). A tile task is one long, GIL-free kernel call, so distributed's background sampling
#: tells nothing and costs a share of a core, which with one worker per core comes out of another
#: worker's kernel. What these settings cost: the dashboard's Profile page stays empty, its
#: system plots refresh every 2 s, and the event-loop health check and the worker's memory limit
#: act at 1 s resolution (a tile task holds well under a megabyte). A setting the user's own dask
#: config already gives is left as given (:func:`compute_dask_config`).
COMPUTE_DASK_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def compute_dask_config() -> dict:
    """:data:`COMPUTE_DASK_CONFIG` less every key the user's own dask config gives.

    A key is the user's when their YAML files or ``DASK_*`` variables name it (any value, distributed's
    default included), or when its value differs from distributed's default (``dask.config.set``).
    """
    import dask.config
    import distributed  # noqa: F401  (registers distributed's defaults)

    defaults = dask.config.merge(*dask.config.defaults)
    users = dask.config.collect()  # the YAML files and DASK_* variables, without the defaults
    missing = object()
    return {key: value for key, value in COMPUTE_DASK_CONFIG.items()
            if dask.config.get(key, missing, config=users) is missing
            and dask.config.get(key, None) == dask.config.get(key, None, config=defaults)}


def compute_dask_environment() -> dict[str, str]:
    """:func:`compute_dask_config` as ``DASK_*`` environment variables, for worker processes.

    >>> compute_dask_environment()["DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"]
    'False'
    """
    return {"DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
            for key, value in compute_dask_config().items()}


#: ``build(executor=...)``: "auto" lets ``pipeline.schedule.runs_in_process`` choose (a small local
#: build on an in-process thread pool); "dask" always runs on a dask cluster (the embedded
#: LocalCluster when no scheduler is given), e.g. to watch a small build on the dashboard.
EXECUTORS = ("auto", "dask")

def available_cores() -> int:
    """CPU cores this process may use: its affinity mask where the OS has one, else all cores.

    ``os.process_cpu_count`` (Python 3.13+) and ``os.sched_getaffinity`` (Linux) honour the
    affinity a batch system sets; macOS and Windows have neither, so they fall back to
    ``os.cpu_count``.
    """
    if hasattr(os, "process_cpu_count"):
        return os.process_cpu_count() or 1
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@dataclass(frozen=True)
class SlurmSpec:
    """Options of a dask-jobqueue ``SLURMCluster`` (``[cluster.slurm]``); ``None`` means jobqueue's default.

    ``memory`` is per job ("4GB"), ``walltime`` is "HH:MM:SS", ``jobs`` is how many jobs to start.
    ``queue`` and ``account`` are SLURM's partition and account; ``cores`` and ``processes`` are per
    job (the tile tasks run single-threaded, one per core); ``job_extra_directives`` are further
    ``#SBATCH`` lines; ``local_directory`` is the workers' scratch space (node-local disk) and
    ``log_directory`` where the jobs' logs go.
    """

    queue: str | None = None
    account: str | None = None
    cores: int = 1
    processes: int = 1
    memory: str = "2GB"
    walltime: str = "01:00:00"
    jobs: int = 1
    job_extra_directives: tuple[str, ...] = ()
    local_directory: str | None = None
    log_directory: str | None = None


@dataclass(frozen=True)
class ClusterSpec:
    """Execution settings (``[cluster]``): where tiles compute. Never part of the spec hash.

    Attributes:
        kind: "local" (a LocalCluster of threads) or "slurm" (dask-jobqueue).
        workers: tiles computing at once on the local cluster; ``None`` means one per core.
        scheduler: address of an existing dask scheduler ("tcp://host:8786"); overrides ``kind``.
        retries: how often a failed tile task is retried before the build fails.
        worker_timeout: seconds a build with unfinished tasks waits while the scheduler has no
            worker at all (SLURM jobs still queued, every worker dead) before it fails.
        slurm: options of the SLURM cluster.
    """

    kind: str = "local"
    workers: int | None = None
    scheduler: str | None = None
    retries: int = 2
    worker_timeout: float = 600.0
    slurm: SlurmSpec = field(default_factory=SlurmSpec)


@contextlib.contextmanager
def dask_client(cluster: ClusterSpec, *, workers: int | None = None, scheduler: str | None = None) -> Iterator[Client]:
    """A dask client for a build: an existing scheduler, a SLURM cluster, or the embedded LocalCluster.

    Precedence: ``scheduler`` argument, then ``[cluster] scheduler``, then ``[cluster] kind``. The
    local cluster is one in-process worker with ``workers`` threads (default: one per core); the
    kernels release the GIL, so threads run tiles in parallel.
    """
    import dask.config
    from distributed import Client, LocalCluster

    address = scheduler or cluster.scheduler
    if address:
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:  # ValueError: a malformed address
            raise BasinAtlasError(
                f"scheduler={address!r}: could not connect to a dask scheduler within {CONNECT_TIMEOUT} s ({error}); "
                "check the address (tcp://host:8786) and that the scheduler is running"
            ) from None
        # After a lost connection the client reconnects for its ``timeout``, then closes: give a
        # restarting scheduler the longer SCHEDULER_LOST_TIMEOUT (distributed has no public knob).
        if hasattr(client, "_timeout"):
            client._timeout = max(CONNECT_TIMEOUT, SCHEDULER_LOST_TIMEOUT)
        with client:
            logger.info("using the dask scheduler at %s", address)
            _log_dashboard(client)
            yield client
        return
    if cluster.kind == "slurm":
        with dask.config.set(compute_dask_config()):  # the scheduler, in this process
            slurm = slurm_cluster(cluster.slurm)
        with slurm, Client(slurm, set_as_default=False) as client:
            jobs = workers or cluster.slurm.jobs
            slurm.scale(jobs=jobs)
            logger.info("submitted %d SLURM job(s)", jobs)
            _log_dashboard(client)
            yield client
        return
    threads = workers or cluster.workers or available_cores()
    if threads < 1:
        raise BasinAtlasError(f"workers={threads!r} is invalid; give at least 1 tile at once")
    # A free port: several builds (or other dask clusters) may run on one machine.
    # set_as_default=False everywhere: a build's client must never become the process's default dask
    # scheduler (a later .compute() elsewhere would go to it, and hang once the build closed it).
    # The config is read as the scheduler and worker start; the context need only cover that.
    with dask.config.set(compute_dask_config()):
        local = LocalCluster(n_workers=1, threads_per_worker=threads, processes=False, dashboard_address=":0")
    with local, Client(local, set_as_default=False) as client:
        logger.info("local dask cluster: %d thread(s) computing tiles", threads)
        _log_dashboard(client)
        yield client


def _log_dashboard(client) -> None:
    # distributed serves the link without bokeh too, but then the page only says to install it.
    hint = "" if importlib.util.find_spec("bokeh") else " (install bokeh to use it)"
    logger.info("dask dashboard: %s%s", client.dashboard_link, hint)


def slurm_cluster(slurm: SlurmSpec):
    """A dask-jobqueue ``SLURMCluster`` from ``[cluster.slurm]``; workers get ``NUMBA_NUM_THREADS=1``
    and :func:`compute_dask_environment`.

    ``slurm_cluster(spec.cluster.slurm).job_script()`` shows the batch script without submitting it.
    The jobs run the driver's own interpreter (``sys.executable``, e.g. a virtual environment on a
    shared filesystem), so workers have the driver's basin-atlas and kernels.
    """
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise BasinAtlasError("SLURM builds need dask-jobqueue: pip install 'basin-atlas[slurm]'") from None
    options = {
        "queue": slurm.queue,
        "account": slurm.account,
        "cores": slurm.cores,
        "processes": slurm.processes,
        "memory": slurm.memory,
        "walltime": slurm.walltime,
        "job_extra_directives": list(slurm.job_extra_directives),
        "job_script_prologue": ["export NUMBA_NUM_THREADS=1",
                                *(f"export {name}={value}" for name, value in compute_dask_environment().items())],
        "local_directory": slurm.local_directory,
        "log_directory": slurm.log_directory,
        "python": sys.executable,
        # A free dashboard port: several builds (or other dask clusters) may share a login node.
        "scheduler_options": {"dashboard_address": ":0"},
    }
    return SLURMCluster(**{key: value for key, value in options.items() if value is not None})


def bounded_call(function, *args, timeout: float = ANSWER_TIMEOUT, what: str = "the dask scheduler"):
    """``function(*args)`` (a blocking client call), or :class:`SchedulerLostError` after ``timeout`` seconds."""
    pool = ThreadPoolExecutor(1, thread_name_prefix="basin-atlas-bounded")
    try:
        return pool.submit(function, *args).result(timeout=timeout)
    except FutureTimeout:
        raise SchedulerLostError(
            f"{what} did not answer within {timeout:g} s; check the scheduler and its workers, then run the same "
            "build again (finished tiles are kept and resumed)"
        ) from None
    finally:
        pool.shutdown(wait=False)


class ClusterWatch:
    """The driver's bounds while it waits on tile futures: a lost scheduler, a cluster without workers.

    :meth:`check` is called whenever no future has finished for a while; it raises
    :class:`SchedulerLostError` once the client has been disconnected for ``scheduler_timeout``
    seconds (or closed), or the scheduler has had no worker for ``worker_timeout`` seconds.
    """

    def __init__(self, client, *, worker_timeout: float, scheduler_timeout: float | None = None):
        self.client = client
        self.worker_timeout = worker_timeout
        self.scheduler_timeout = SCHEDULER_LOST_TIMEOUT if scheduler_timeout is None else scheduler_timeout
        self._disconnected_since: float | None = None
        self._no_workers_since: float | None = None
        self._next_check = 0.0
        # Taken while connected: a lost client forgets its scheduler's address.
        self.address = str(getattr(getattr(client, "scheduler", None), "address", None) or "?")

    def check(self) -> None:
        """Raise if the scheduler is gone or workerless past its bound; cheap when called often."""
        now = time.monotonic()
        status = self.client.status
        if status in ("closing", "closed"):
            raise SchedulerLostError(self._lost_message(f"the dask client closed (status {status!r})"))
        if status != "running":
            self._disconnected_since = self._disconnected_since or now
            if now - self._disconnected_since > self.scheduler_timeout:
                raise SchedulerLostError(self._lost_message(f"no answer for {self.scheduler_timeout:.0f} s"))
            return
        self._disconnected_since = None
        if now < self._next_check:
            return
        self._next_check = now + _CHECK_INTERVAL
        try:
            identity = self.client.sync(self.client.scheduler.identity, n_workers=0, callback_timeout=CONNECT_TIMEOUT)
            workers = int(identity.get("n_workers", len(identity.get("workers", ()))))
        except Exception as error:  # the scheduler answered nothing within CONNECT_TIMEOUT
            logger.warning("the dask scheduler at %s did not answer (%s)", self.address, error)
            self._disconnected_since = self._disconnected_since or now
            return
        if workers:
            self._no_workers_since = None
            return
        self._no_workers_since = self._no_workers_since or now
        waited = now - self._no_workers_since
        logger.warning("the dask scheduler has no worker (for %.0f s of at most %.0f s)", waited, self.worker_timeout)
        if waited > self.worker_timeout:
            raise SchedulerLostError(
                f"the dask scheduler at {self.address} has had no worker for {waited:.0f} s "
                f"([cluster] worker_timeout = {self.worker_timeout:g}); start workers (or check that the SLURM "
                "jobs run) and run the same build again: finished tiles are kept and resumed"
            )

    def wait_for_scheduler(self) -> None:
        """Block until the client is connected again (it reconnects on its own), at most ``scheduler_timeout``."""
        deadline = time.monotonic() + self.scheduler_timeout
        while self.client.status != "running":
            if self.client.status in ("closing", "closed") or time.monotonic() > deadline:
                raise SchedulerLostError(self._lost_message(
                    f"no answer for {self.scheduler_timeout:.0f} s" if self.client.status not in ("closing", "closed")
                    else f"the dask client closed (status {self.client.status!r})"))
            time.sleep(0.1)

    def _lost_message(self, what: str) -> str:
        return (f"lost the dask scheduler at {self.address}: {what}. The build stopped; its finished tiles "
                "are in the store's ledger. Restart the scheduler (or the build's cluster) and run the same "
                "build again to resume")


def inject_test_fault(tile_id: str) -> None:
    """Test-only fault injection for tile tasks; does nothing unless ``BASIN_ATLAS_TEST_FAULTS`` is set.

    The variable names a JSON file ``{"log": path, "delay": seconds, "raise": {tile_id: attempts}}``
    (every key optional). Each tile task appends ``tile_id pid host slurm_job_id`` to ``log``, sleeps ``delay``
    seconds, and raises ``RuntimeError`` on the first ``attempts`` attempts at a tile listed in
    ``raise`` (attempts are counted in ``log``, so across worker processes). The tests of worker
    faults use it; nothing in a build sets it.
    """
    path = os.environ.get(TEST_FAULTS_VARIABLE)
    if not path:
        return
    faults = json.loads(Path(path).read_text())
    attempt = 1
    if "log" in faults:
        with open(faults["log"], "a") as log:
            log.write(f"{tile_id} {os.getpid()} {socket.gethostname()} {os.environ.get('SLURM_JOB_ID', '-')}\n")
        attempt = sum(line.split()[0] == tile_id for line in Path(faults["log"]).read_text().splitlines())
    time.sleep(float(faults.get("delay", 0.0)))
    if attempt <= int(faults.get("raise", {}).get(tile_id, 0)):
        raise RuntimeError(f"{TEST_FAULTS_VARIABLE}: injected fault in tile {tile_id} (attempt {attempt})")
