"""Helpers of the cluster tests: real dask scheduler/worker processes, injected faults, atlas comparison."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from basin_atlas.pipeline.cluster import TEST_FAULTS_VARIABLE
from basin_atlas.pipeline.store import TILE_HASHES_NAME

from conftest import read_arrays


def assert_same_atlas(store_a, store_b) -> None:
    """Every decoded array and every tile and margin digest of two stores are equal."""
    arrays_a, arrays_b = read_arrays(store_a), read_arrays(store_b)
    assert arrays_a.keys() == arrays_b.keys() and "label" in arrays_a
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
    hashes_a, hashes_b = (json.loads((Path(store) / TILE_HASHES_NAME).read_text()) for store in (store_a, store_b))
    assert hashes_a["tiles"] == hashes_b["tiles"]
    assert hashes_a["margin"] == hashes_b["margin"]


class Faults:
    """The JSON file that ``BASIN_ATLAS_TEST_FAULTS`` names (see ``pipeline.cluster.inject_test_fault``)."""

    def __init__(self, folder: Path):
        self.path = folder / "faults.json"
        self.log = folder / "attempts.log"
        self.set()

    def set(self, *, delay: float = 0.0, fail: dict[str, int] | None = None) -> None:
        self.log.write_text("")
        self.path.write_text(json.dumps({"log": str(self.log), "delay": delay, "raise": fail or {}}))

    def env(self) -> dict[str, str]:
        return {TEST_FAULTS_VARIABLE: str(self.path)}

    def attempts(self) -> list[tuple[str, int]]:
        """(tile id, pid) of every tile task started so far, in order."""
        return [(tile, int(pid)) for tile, pid, *_ in (line.split() for line in self.log.read_text().splitlines())]

    def jobs(self) -> list[tuple[str, str]]:
        """(tile id, SLURM job id or "-") of every tile task started so far, in order."""
        return [(fields[0], fields[3]) for fields in (line.split() for line in self.log.read_text().splitlines())]

    def wait_for_attempts(self, count: int, timeout: float = 300) -> list[tuple[str, int]]:
        deadline = time.monotonic() + timeout
        while len(attempts := self.attempts()) < count:
            assert time.monotonic() < deadline, f"fewer than {count} tile tasks started within {timeout} s"
            time.sleep(0.02)
        return attempts


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class DaskProcesses:
    """A real ``dask scheduler`` on 127.0.0.1 and single-threaded ``dask worker`` processes (no nanny)."""

    def __init__(self, folder: Path, *, workers: int, env: dict[str, str], port: int | None = None):
        self.folder, self.env = folder, {**os.environ, "NUMBA_NUM_THREADS": "1", **env}
        self.port = port or free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.start_scheduler()
        self.start_workers(workers)

    def _spawn(self, module: str, *arguments: str) -> subprocess.Popen:
        log = open(self.folder / f"{module.rsplit('.', 1)[-1]}-{time.monotonic_ns()}.log", "w")
        return subprocess.Popen([sys.executable, "-m", module, *arguments, "--no-dashboard"], env=self.env,
                                stdout=log, stderr=subprocess.STDOUT)

    def start_scheduler(self) -> None:
        self.scheduler = self._spawn("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
                                     str(self.port))

    def start_workers(self, count: int) -> None:
        self.workers += [self._spawn("distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny",
                                     "--host", "127.0.0.1") for _ in range(count)]
        from distributed import Client

        # Wait for the new ones only: after a scheduler restart an old worker may still be exiting
        # (counted as alive here, yet never to join), or may rejoin; either way ``count`` suffice.
        with Client(self.address, timeout=60, set_as_default=False) as client:
            client.wait_for_workers(count, timeout=120)

    def kill_scheduler(self) -> None:
        self.scheduler.send_signal(signal.SIGKILL)
        self.scheduler.wait(timeout=30)

    def close(self) -> None:
        for process in (*self.workers, self.scheduler):
            if process is not None and process.poll() is None:
                process.terminate()
        for process in (*self.workers, self.scheduler):
            if process is not None:
                try:
                    process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
