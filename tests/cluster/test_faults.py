"""Worker faults (issue 10, item 4): killed workers, tiles that raise, a lost or restarted scheduler.

Real ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1; faults are injected through the
test-only ``BASIN_ATLAS_TEST_FAULTS`` file (``pipeline.cluster.inject_test_fault``).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections import Counter

import pytest
from cluster_helpers import DaskProcesses, Faults, assert_same_atlas

from basin_atlas.pipeline import SchedulerLostError, TaskFailedError, TilePlan, build, parse_spec, verify_store
from basin_atlas.pipeline.cluster import TEST_FAULTS_VARIABLE, bounded_call, inject_test_fault

from conftest import SMALL_SPEC


@pytest.fixture
def faults(tmp_path):
    return Faults(tmp_path)


@pytest.fixture
def processes(tmp_path, faults):
    started = []

    def start(workers: int = 2, **options) -> DaskProcesses:
        started.append(DaskProcesses(tmp_path, workers=workers, env=faults.env(), **options))
        return started[-1]

    yield start
    for cluster in started:
        cluster.close()


def tile_ids(spec) -> list[str]:
    return [tile.tile_id for tile in TilePlan.from_spec(spec).tiles]


def test_fault_injection_is_inert_without_its_variable(monkeypatch):
    monkeypatch.delenv(TEST_FAULTS_VARIABLE, raising=False)
    inject_test_fault("any tile")  # nothing set: no file read, no delay, no error


def test_a_blocking_call_is_bounded():
    started = time.monotonic()
    with pytest.raises(SchedulerLostError, match=r"the test's call did not answer within 0.2 s"):
        bounded_call(time.sleep, 5, timeout=0.2, what="the test's call")
    assert time.monotonic() - started < 2
    assert bounded_call(sum, [1, 2]) == 3


def test_a_raising_tile_is_retried_then_fails_the_build_naming_it(small_spec, small_store, tmp_path, faults,
                                                                   monkeypatch):
    # In-process threads: the quick version of the process test below.
    monkeypatch.setenv(TEST_FAULTS_VARIABLE, str(faults.path))
    first, second = tile_ids(small_spec)[:2]
    faults.set(fail={first: 2})  # fails twice; retries = 2 gives it a third attempt
    report = build(small_spec, tmp_path / "retried.zarr", workers=2, progress=False)
    assert report.tiles_computed == 8
    assert Counter(tile for tile, _ in faults.attempts())[first] == 3
    assert_same_atlas(small_store, tmp_path / "retried.zarr")

    once = parse_spec(SMALL_SPEC + "\n[cluster]\nretries = 1\n")
    faults.set(fail={second: 99})
    with pytest.raises(TaskFailedError, match=rf"tile '{second}' failed on every one of its 2 attempt.*injected fault"):
        build(once, tmp_path / "failed.zarr", workers=2, progress=False)
    assert Counter(tile for tile, _ in faults.attempts())[second] == 2
    assert not verify_store(tmp_path / "failed.zarr").ok


def test_a_scheduler_without_workers_fails_in_bounded_time(small_spec, tmp_path):
    from distributed import Client, LocalCluster

    spec = parse_spec(SMALL_SPEC + "\n[cluster]\nworker_timeout = 1\n")
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cluster, Client(cluster, set_as_default=False) as client:
        started = time.monotonic()
        with pytest.raises(SchedulerLostError, match=r"has had no worker for \d+ s \(\[cluster\] worker_timeout = 1\)"):
            build(spec, tmp_path / "none.zarr", client=client, progress=False)
    assert time.monotonic() - started < 60


@pytest.mark.slow
def test_sigkill_of_a_worker_mid_build_completes_bit_identical(small_spec, small_store, tmp_path, faults, processes):
    faults.set(delay=0.4)
    cluster = processes(workers=2)
    killed: list[tuple[str, int]] = []

    def kill_one_busy_worker():
        tile, pid = faults.wait_for_attempts(3)[-1]  # this worker started ``tile`` just now, it is in its delay
        os.kill(pid, signal.SIGKILL)
        killed.append((tile, pid))

    killer = threading.Thread(target=kill_one_busy_worker)
    killer.start()
    report = build(small_spec, tmp_path / "killed.zarr", scheduler=cluster.address, progress=False)
    killer.join()
    (tile, pid), = killed
    assert sum(process.poll() is not None for process in cluster.workers) == 1
    attempts = faults.attempts()
    assert (tile, pid) in attempts and any(t == tile and p != pid for t, p in attempts), "the killed tile was redone"
    assert report.tiles_computed == 8
    assert_same_atlas(small_store, tmp_path / "killed.zarr")
    assert verify_store(tmp_path / "killed.zarr").ok


@pytest.mark.slow
def test_worker_processes_retry_a_raising_tile_then_fail_naming_it(small_spec, small_store, tmp_path, faults,
                                                                  processes):
    cluster = processes(workers=2)
    first, second = tile_ids(small_spec)[2:4]
    faults.set(fail={first: 1})
    build(small_spec, tmp_path / "retried.zarr", scheduler=cluster.address, progress=False)
    assert_same_atlas(small_store, tmp_path / "retried.zarr")
    assert len({pid for tile, pid in faults.attempts()}) == 2  # both worker processes computed tiles
    assert Counter(tile for tile, _ in faults.attempts())[first] == 2

    faults.set(fail={second: 99})
    with pytest.raises(TaskFailedError, match=rf"tile '{second}' failed on every one of its 3 attempt.*RuntimeError"):
        build(small_spec, tmp_path / "failed.zarr", scheduler=cluster.address, progress=False)
    assert Counter(tile for tile, _ in faults.attempts())[second] == 3


@pytest.mark.slow
def test_a_lost_scheduler_fails_the_build_with_a_clear_message(small_spec, small_store, tmp_path, faults,
                                                               processes, monkeypatch):
    from basin_atlas.pipeline import cluster as cluster_module

    monkeypatch.setattr(cluster_module, "SCHEDULER_LOST_TIMEOUT", 12)
    faults.set(delay=0.4)
    cluster = processes(workers=2)
    threading.Thread(target=lambda: (faults.wait_for_attempts(3), cluster.kill_scheduler())).start()
    started = time.monotonic()
    with pytest.raises(SchedulerLostError, match=r"lost the dask scheduler at tcp://127\.0\.0\.1:\d+: .* resume"):
        build(small_spec, tmp_path / "lost.zarr", scheduler=cluster.address, progress=False)
    assert time.monotonic() - started < 120  # 12 s of reconnecting, then the error; never a hang
    # The finished tiles stay in the ledger: a later build resumes them.
    report = build(small_spec, tmp_path / "lost.zarr", workers=2, progress=False)
    assert report.tiles_resumed + report.tiles_computed == 8
    assert_same_atlas(small_store, tmp_path / "lost.zarr")


@pytest.mark.slow
def test_the_driver_survives_a_scheduler_restart(small_spec, small_store, tmp_path, faults, processes, caplog):
    faults.set(delay=0.4)
    cluster = processes(workers=2)

    def restart():
        faults.wait_for_attempts(3)
        cluster.kill_scheduler()
        cluster.start_scheduler()  # same address; the old workers closed with their scheduler
        cluster.start_workers(2)

    restarter = threading.Thread(target=restart)
    restarter.start()
    report = build(small_spec, tmp_path / "restarted.zarr", scheduler=cluster.address, progress=False)
    restarter.join()
    assert report.tiles_computed == 8
    assert "lost with the client's scheduler" in caplog.text  # the restart hit tasks in flight
    assert_same_atlas(small_store, tmp_path / "restarted.zarr")
    assert verify_store(tmp_path / "restarted.zarr").ok
