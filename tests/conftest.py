"""Shared fixtures: small atlas specs, builds of them, and a real dask scheduler with worker processes."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

#: The repository root holds the package's folders (pyproject package-dir). On sys.path
#: (``python -m pytest`` puts the working directory there) they would also import as
#: top-level ``kernels``, ``pipeline``, ... : the same files under a second name. Remove it, so a
#: stray absolute import fails in the tests exactly as it would for a user of the wheel.
REPOSITORY = Path(__file__).resolve().parents[1]
sys.path[:] = [entry for entry in sys.path if Path(entry or os.getcwd()).resolve() != REPOSITORY]
#: Certified builds cache their certificates in the user cache (pipeline.certificates): the tests, and the
#: CLI processes they start, use a fresh one instead of the user's.
os.environ.setdefault("BASIN_ATLAS_CACHE_DIR", tempfile.mkdtemp(prefix="basin-atlas-test-cache-"))

from basin_atlas.pipeline import build, parse_spec  # noqa: E402

from servers import s3_server  # noqa: E402

#: A 32 x 32 grid in 16 x 16 tiles, two restitution values: 8 tiles, fast on two cores. Mode "model" (the
#: pipeline tests compare with kernels.simulate_tile's default; certified builds are tested in test_certify).
SMALL_SPEC = """
title = "test atlas"
[simulation]
classification = "model"
[grid]
x = { n = 32 }
v = { n = 32 }
[tiles]
x = 16
v = 16
[sweep]
"model.restitution" = [0.75, 0.8]
"""


def read_arrays(store) -> dict[str, np.ndarray]:
    """Every tile-derived array of a store, decoded (label, steps and margin if present)."""
    group = zarr.open_group(str(store), mode="r")
    return {name: group[name][...] for name in ("label", "steps", "margin") if name in group}


@pytest.fixture(scope="module")
def s3_endpoint():
    """``http://127.0.0.1:<free port>`` of a moto S3 server (:func:`servers.s3_server`) running for the module."""
    pytest.importorskip("s3fs")
    pytest.importorskip("moto.server")
    with s3_server() as (endpoint, _requests):
        yield endpoint


@pytest.fixture(scope="session")
def small_spec():
    return parse_spec(SMALL_SPEC, source="SMALL_SPEC")


@pytest.fixture(scope="session")
def small_store(small_spec, tmp_path_factory) -> Path:
    """The small spec built once with one worker; tests must not modify it (copy it first)."""
    store = tmp_path_factory.mktemp("built") / "small.zarr"
    build(small_spec, store, workers=1, progress=False)
    return store


@pytest.fixture(scope="session")
def dask_processes(tmp_path_factory):
    """Address of a real ``dask scheduler`` on 127.0.0.1 with two single-threaded ``dask worker`` processes."""
    scheduler_file = tmp_path_factory.mktemp("dask") / "scheduler.json"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    common = ["--no-dashboard"]
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
         "--scheduler-file", str(scheduler_file), *common],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    workers = None
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists():
            if time.monotonic() > deadline or scheduler.poll() is not None:
                pytest.fail("the dask scheduler did not start")
            time.sleep(0.1)
        workers = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(scheduler_file),
             "--nworkers", "2", "--nthreads", "1", "--host", "127.0.0.1", *common],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        from distributed import Client

        with Client(scheduler_file=str(scheduler_file), timeout=60, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
            yield client.scheduler.address
    finally:
        for process in (workers, scheduler):
            if process is not None:
                process.terminate()
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
