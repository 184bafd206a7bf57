"""Where tiles compute: the ``[cluster]`` settings, dask clients and clusters, the cores available.

Execution settings are never part of the spec hash (:mod:`.spec`), so an atlas started on a
laptop can be resumed on a cluster. ``distributed`` and ``dask_jobqueue`` are imported only
when a client is made, so reading a spec or verifying a store does not pay for them.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..kernels.errors import BasinAtlasError

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["CONNECT_TIMEOUT", "ClusterSpec", "SlurmSpec", "available_cores", "dask_client", "slurm_cluster"]

logger = logging.getLogger(__name__)

#: Seconds to wait for an existing scheduler before giving up with one clear error.
CONNECT_TIMEOUT = 10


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
        slurm: options of the SLURM cluster.
    """

    kind: str = "local"
    workers: int | None = None
    scheduler: str | None = None
    retries: int = 2
    slurm: SlurmSpec = field(default_factory=SlurmSpec)




@contextlib.contextmanager
def dask_client(cluster: ClusterSpec, *, workers: int | None = None, scheduler: str | None = None) -> Iterator[Client]:
    """A dask client for a build: an existing scheduler, a SLURM cluster, or the embedded LocalCluster.

    Precedence: ``scheduler`` argument, then ``[cluster] scheduler``, then ``[cluster] kind``. The
    local cluster is one in-process worker with ``workers`` threads (default: one per core); the
    kernels release the GIL, so threads run tiles in parallel.
    """
    from distributed import Client, LocalCluster

    address = scheduler or cluster.scheduler
    if address:
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as error:  # ValueError: a malformed address
            raise BasinAtlasError(
                f"scheduler={address!r}: could not connect to a dask scheduler within {CONNECT_TIMEOUT} s ({error}); "
                "check the address (tcp://host:8786) and that the scheduler is running"
            ) from None
        with client:
            logger.info("using the dask scheduler at %s", address)
            _log_dashboard(client)
            yield client
        return
    if cluster.kind == "slurm":
        with slurm_cluster(cluster.slurm) as slurm, Client(slurm) as client:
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
    with LocalCluster(n_workers=1, threads_per_worker=threads, processes=False, dashboard_address=":0") as local, \
            Client(local) as client:
        logger.info("local dask cluster: %d thread(s) computing tiles", threads)
        _log_dashboard(client)
        yield client


def _log_dashboard(client) -> None:
    # distributed serves the link without bokeh too, but then the page only says to install it.
    hint = "" if importlib.util.find_spec("bokeh") else " (install bokeh to use it)"
    logger.info("dask dashboard: %s%s", client.dashboard_link, hint)


def slurm_cluster(slurm: SlurmSpec):
    """A dask-jobqueue ``SLURMCluster`` from ``[cluster.slurm]``; workers get ``NUMBA_NUM_THREADS=1``.

    ``slurm_cluster(spec.cluster.slurm).job_script()`` shows the batch script without submitting it.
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
        "job_script_prologue": ["export NUMBA_NUM_THREADS=1"],
        "local_directory": slurm.local_directory,
        "log_directory": slurm.log_directory,
    }
    return SLURMCluster(**{key: value for key, value in options.items() if value is not None})
