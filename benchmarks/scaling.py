"""Benchmark: scaling efficiency of 2 workers against 1 on a 2048 x 2048 build (``python -m benchmarks.scaling``).

Builds the reference spec (workflows/specs/reference.toml) on an ``--n`` x ``--n`` grid (default
2048: 64 tiles of 256 x 256), end to end (template, tiles, finalize), with 1 and with 2 workers:

- ``bare``: the baseline, no pipeline: k processes take the same tiles (longest first, as the
  build orders them) from a shared counter and only run the kernel (``compute_tile_eagerly``);
  this is what the machine's cores give;
- ``threads``: ``pipeline.build(workers=k)``, on the executor the build chooses: the in-process
  pool of k threads (up to 2**22 points per thread, so 2048 x 2048 on 1 thread included), else the
  embedded LocalCluster of k threads;
- ``processes``: k real single-threaded ``dask worker`` processes on a ``dask scheduler``,
  ``pipeline.build(scheduler=...)``, started with the settings the README recommends for your own
  workers (``pipeline.cluster.compute_dask_environment``: distributed's profiler off, its health
  and system checks at 1-2 s; the build gives its own LocalCluster and SLURM jobs the same);
- ``stock``: the same processes with distributed's default settings.

Each dask cluster is started for its own measurement and closed after it, so no idle cluster shares
the cores with the build. Its start-up and first-use costs are paid before the timing, as on a
long-lived cluster: every worker runs a 64 x 64 build (numba loads its kernels from the cache, the
store modules are imported), then a 512 x 512 build goes through the scheduler (it imports
basin-atlas to unpickle the tasks and opens its connections).

Scaling efficiency = T(1 worker) / (2 x T(2 workers)). The rounds are interleaved (each mode's 1-
and 2-worker builds run back to back, the order reversed every other round), and the headline
figure is the median over the ``--runs`` rounds of each round's own ratio: this host's speed drifts
by 10-25 % over minutes, which moves both builds of a round alike but a median of each alone
apart. The efficiency of the two medians is printed beside it. A fresh store each time. Prints a Markdown table, with the CPU seconds of each build (the
driver, scheduler and worker processes, from psutil): on a shared machine the wall times carry
the other users' load, while CPU(2 workers) ~ CPU(1 worker) shows that the parallel work itself
is not inflated.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import multiprocessing
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import psutil

from basin_atlas.pipeline.cluster import available_cores, compute_dask_environment
from basin_atlas.pipeline.driver import build
from basin_atlas.pipeline.spec import load_spec, parse_spec

from ._timing import timed_runs

REFERENCE_SPEC = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"


def _spec(n: int):
    spec = load_spec(REFERENCE_SPEC)
    text = spec.to_toml()
    for axis in (spec.grid_x, spec.grid_v):
        text = text.replace(f"n = {axis.n} }}", f"n = {n} }}")
    return parse_spec(text)


class _WorkerProcesses:
    """A ``dask scheduler`` and ``count`` single-threaded ``dask worker`` processes on 127.0.0.1."""

    def __init__(self, count: int, folder: Path, environment: dict[str, str] | None = None):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        self.address = f"tcp://127.0.0.1:{port}"
        env = {**os.environ, "NUMBA_NUM_THREADS": "1", **(environment or {})}
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
        self.processes = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                            "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet)]
        self.processes += [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                             "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                                             "--local-directory", str(folder)], **quiet) for _ in range(count)]
        from distributed import Client

        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(self.address, timeout=10) as client:
                    client.wait_for_workers(count, timeout=120)
                    client.run(_warm_worker)
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise

    def warm(self, folder: Path) -> None:
        """A 512 x 512 build through the scheduler: its first tasks make it import basin-atlas (to
        unpickle them) and open its connections, as a long-lived cluster would have done."""
        build(_spec(512), folder / f"warm-{uuid.uuid4().hex}.zarr", scheduler=self.address, progress=False)

    def pids(self) -> list[int]:
        """The scheduler's and the workers' process ids."""
        return [process.pid for process in self.processes]

    def close(self) -> None:
        for process in self.processes[::-1]:
            process.terminate()
            process.wait(timeout=30)


def _warm_worker() -> None:
    """Run on each worker before the timing: a 64 x 64 build there loads every numba kernel from its
    cache and imports the store's modules, once per process, as a long-lived cluster would have."""
    with tempfile.TemporaryDirectory(prefix="basin-atlas-warm-") as folder:
        build(_spec(64), Path(folder) / "warm.zarr", workers=1, progress=False)


class _BareProcesses:
    """``count`` processes that, once :meth:`run` starts them together, compute every tile's kernel."""

    def __init__(self, count: int, spec):
        context = multiprocessing.get_context("spawn")  # the driver may hold threads: no fork
        self.counter, self.start, self.answers = context.Value("l", 0), context.Event(), context.Queue()
        self.processes = [context.Process(target=_bare_kernels, args=(spec, self.counter, self.start, self.answers))
                          for _ in range(count)]
        for process in self.processes:
            process.start()
        for _ in self.processes:
            self.answers.get(timeout=300)  # each has loaded the kernels

    def run(self) -> None:
        self.start.set()
        for _ in self.processes:
            self.answers.get(timeout=3600)

    def pids(self) -> list[int]:
        return [process.pid for process in self.processes]

    def close(self) -> None:
        for process in self.processes:
            process.join(timeout=30)


def _bare_kernels(spec, counter, start, answers) -> None:
    from basin_atlas.kernels import simulate_tile
    from basin_atlas.pipeline.costs import longest_first
    from basin_atlas.pipeline.plan import TilePlan
    from basin_atlas.pipeline.tasks import compute_tile_eagerly

    tiles = longest_first(spec, list(TilePlan.from_spec(spec).tiles))
    simulate_tile([0.5], [0.0])
    answers.put("ready")
    start.wait()
    while True:
        with counter.get_lock():
            index, counter.value = counter.value, counter.value + 1
        if index >= len(tiles):
            break
        compute_tile_eagerly(spec, tiles[index])
    answers.put("done")


# The idle cost that pipeline.cluster.COMPUTE_DASK_CONFIG removes, measured on this project's 2-core
# machine: a stock ``dask worker`` used 4.2 % of a core and its scheduler 2.7 %; with the compute
# settings, 0.4 % and 0.8 %. With two workers on two cores that share comes out of the other
# worker's kernel ("stock" against "processes" below).

#: Mode -> the environment of its dask processes (``None``: no dask processes).
MODES = {"bare": None, "threads": None, "processes": compute_dask_environment, "stock": dict}


def _start(mode: str, k: int, spec, scratch: Path) -> _BareProcesses | _WorkerProcesses | None:
    """The processes one measurement runs on, ready and warm (``None``: the build's own executor)."""
    if mode == "bare":
        return _BareProcesses(k, spec)
    if MODES[mode] is None:
        return None
    cluster = _WorkerProcesses(k, scratch, MODES[mode]())
    try:
        cluster.warm(scratch)
    except BaseException:
        cluster.close()
        raise
    return cluster


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2048, help="grid points per axis")
    parser.add_argument("--runs", type=int, default=3, help="interleaved rounds (medians)")
    parser.add_argument("--modes", default="bare,threads,processes,stock", help=f"comma-separated: {', '.join(MODES)}")
    arguments = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    spec = _spec(arguments.n)
    modes = arguments.modes.split(",")
    if unknown := set(modes) - set(MODES):
        parser.error(f"--modes: unknown {', '.join(sorted(unknown))}; choose from {', '.join(MODES)}")
    counter = itertools.count()
    times: dict[tuple[str, int], list[float]] = {(mode, k): [] for mode in modes for k in (1, 2)}
    cpu: dict[tuple[str, int], list[float]] = {(mode, k): [] for mode in modes for k in (1, 2)}
    with tempfile.TemporaryDirectory(prefix="basin-atlas-scaling-") as scratch:
        build(_spec(64), Path(scratch) / "warm.zarr", workers=1, progress=False)  # numba cache, imports
        for round_number in range(arguments.runs):
            order = [(mode, k) for mode in modes for k in (1, 2)]
            for mode, k in order if round_number % 2 == 0 else order[::-1]:
                store = Path(scratch) / f"atlas-{next(counter)}.zarr"
                processes = _start(mode, k, spec, Path(scratch))
                try:
                    if isinstance(processes, _BareProcesses):
                        run = processes.run
                    else:
                        options = {"scheduler": processes.address} if processes else {"workers": k}
                        run = lambda store=store, options=options: build(spec, store, progress=False, **options)  # noqa: E731
                    pids = [os.getpid(), *(processes.pids() if processes else ())]
                    before = _cpu_seconds(pids)
                    times[mode, k].append(timed_runs(run, 1)[0])
                    cpu[mode, k].append(_cpu_seconds(pids) - before)
                finally:
                    if processes:
                        processes.close()

    tiles = (arguments.n // spec.tile_x) * (arguments.n // spec.tile_v)
    print(f"Machine: {platform.machine()}, {available_cores()} cores available, Python {platform.python_version()}. "
          f"Reference spec at {arguments.n} x {arguments.n} ({tiles} tiles of {spec.tile_x} x {spec.tile_v}), "
          f"`pipeline.build()` end to end; medians of {arguments.runs} interleaved rounds.\n")
    print("| workers | 1 worker: median [s] | 2 workers: median [s] | runs 1 / 2 [s] | scaling efficiency: median of "
          "same-round ratios | of the two medians | CPU 1 / 2 workers: median [s] |")
    print("|---|---|---|---|---|---|---|")
    names = {"bare": "bare kernels on k processes (the baseline)",
             "threads": "threads (`workers=k`, the build's executor)",
             "processes": "`dask worker` processes, the README's settings",
             "stock": "`dask worker` processes, distributed's default settings"}
    for mode in modes:
        one, two = statistics.median(times[mode, 1]), statistics.median(times[mode, 2])
        runs = f"{', '.join(f'{t:.1f}' for t in times[mode, 1])} / {', '.join(f'{t:.1f}' for t in times[mode, 2])}"
        cpus = f"{statistics.median(cpu[mode, 1]):.1f} / {statistics.median(cpu[mode, 2]):.1f}"
        same_round = statistics.median(t1 / (2 * t2) for t1, t2 in zip(times[mode, 1], times[mode, 2]))
        print(f"| {names[mode]} | {one:.2f} | {two:.2f} | {runs} | **{same_round:.1%}** | {one / (2 * two):.1%} "
              f"| {cpus} |")


def _cpu_seconds(pids: list[int]) -> float:
    """User + system CPU seconds of these processes so far (their threads included)."""
    return sum(sum(psutil.Process(pid).cpu_times()[:2]) for pid in pids)


if __name__ == "__main__":
    main()
