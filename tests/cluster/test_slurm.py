"""Builds on a real one-node SLURM cluster (issue 10, item 3), brought up by tests/cluster/slurm-up.sh.

The reference atlas at 256 x 256 (16 tiles of 64 x 64) is built through dask-jobqueue
``SLURMCluster`` jobs and compared bit for bit with the local build; then one worker job is
``scancel``ed mid-build. Skipped, with the script's reason, where SLURM cannot be brought up.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
from cluster_helpers import Faults, assert_same_atlas

from basin_atlas.pipeline import build, parse_spec, verify_store
from basin_atlas.pipeline.cluster import TEST_FAULTS_VARIABLE, slurm_cluster
from basin_atlas.workflows.spec_catalog import builtin_spec_text

SLURM_UP = Path(__file__).with_name("slurm-up.sh")


@pytest.fixture(scope="module")
def slurm():
    """Bring up (or find) the one-node SLURM cluster; skip with the script's reason if it cannot be."""
    if shutil.which("bash") is None:
        pytest.skip("no bash to run tests/cluster/slurm-up.sh")
    try:
        result = subprocess.run(["bash", str(SLURM_UP)], capture_output=True, text=True, timeout=1500)
    except subprocess.TimeoutExpired:
        pytest.skip("tests/cluster/slurm-up.sh did not finish within 1500 s")
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0 or "SKIP:" in output or shutil.which("sbatch") is None:
        pytest.skip(f"no SLURM cluster: {output.splitlines()[-1] if output else result.returncode}")


def reference_256(cluster: str = "") -> str:
    text = builtin_spec_text("reference").replace("n = 512 }", "n = 256 }")
    text = text.replace("x = 256\nv = 256", "x = 64\nv = 64")
    assert text.count("n = 256 }") == 2 and "x = 64\nv = 64" in text
    return text + cluster


def slurm_spec(tmp_path: Path, tag: str):
    logs = tmp_path / "slurm-logs"
    logs.mkdir(exist_ok=True)
    return parse_spec(reference_256(f"""
[cluster]
kind = "slurm"
worker_timeout = 300
[cluster.slurm]
cores = 1
processes = 1
memory = "1GB"
walltime = "00:20:00"
jobs = 2
job_extra_directives = ["--comment={tag}"]
log_directory = "{logs}"
local_directory = "{tmp_path}"
"""), source="reference 256 on SLURM")


@pytest.fixture(scope="module")
def local_256(tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("local") / "reference-256.zarr"
    build(parse_spec(reference_256()), store, workers=2, progress=False)
    return store


def our_jobs(tag: str) -> dict[str, str]:
    """Job id -> state of this test's SLURM jobs (tagged with ``--comment``)."""
    listing = subprocess.run(["squeue", "-h", "-o", "%i %T %k"], capture_output=True, text=True, timeout=30).stdout
    return {job: state for job, state, comment in (line.split(maxsplit=2) for line in listing.splitlines())
            if comment.strip() == tag}


def test_worker_jobs_run_the_drivers_interpreter(tmp_path):
    with slurm_cluster(slurm_spec(tmp_path, "tag").cluster.slurm) as cluster:
        script = cluster.job_script()
    assert f"{sys.executable} -m distributed.cli.dask_worker" in script
    assert "#SBATCH --comment=tag" in script and "export NUMBA_NUM_THREADS=1" in script


@pytest.mark.slow
def test_slurm_build_is_bit_identical_to_the_local_build(slurm, local_256, tmp_path, monkeypatch):
    faults = Faults(tmp_path)  # no faults: the log only records which job computed each tile
    monkeypatch.setenv(TEST_FAULTS_VARIABLE, str(faults.path))  # sbatch exports the environment to the jobs
    tag = f"basin-atlas-test-{uuid.uuid4().hex[:8]}"
    report = build(slurm_spec(tmp_path, tag), tmp_path / "slurm.zarr", progress=False)
    assert report.tiles_computed == 16
    jobs = {job for _, job in faults.jobs()}
    assert "-" not in jobs and len(jobs) >= 1, f"every tile ran in a SLURM job: {faults.jobs()}"
    assert_same_atlas(local_256, tmp_path / "slurm.zarr")
    assert verify_store(tmp_path / "slurm.zarr").ok
    # The build cancels its worker jobs when it ends (slurmctld may list them a moment longer).
    deadline = time.monotonic() + 60
    while (left := {job: state for job, state in our_jobs(tag).items() if state in ("PENDING", "RUNNING")}):
        assert time.monotonic() < deadline, f"worker jobs still queued or running after the build: {left}"
        time.sleep(1)


@pytest.mark.slow
def test_scancel_of_a_worker_job_mid_build_completes_bit_identical(slurm, local_256, tmp_path, monkeypatch):
    faults = Faults(tmp_path)
    faults.set(delay=0.5)
    monkeypatch.setenv(TEST_FAULTS_VARIABLE, str(faults.path))
    tag = f"basin-atlas-test-{uuid.uuid4().hex[:8]}"
    cancelled: list[tuple[str, str, int]] = []

    def cancel_a_busy_job():
        faults.wait_for_attempts(3, timeout=600)
        tile, job = faults.jobs()[-1]  # this job started ``tile`` just now: it is in its delay
        subprocess.run(["scancel", job], check=True, timeout=30)
        cancelled.append((tile, job, len(faults.jobs())))

    canceller = threading.Thread(target=cancel_a_busy_job)
    canceller.start()
    report = build(slurm_spec(tmp_path, tag), tmp_path / "cancelled.zarr", progress=False)
    canceller.join()
    (tile, job, started_then), = cancelled
    assert started_then < 16, "the job was cancelled mid-build"
    assert any(t == tile and j != job for t, j in faults.jobs()), "the cancelled job's tile was redone elsewhere"
    assert report.tiles_computed == 16
    assert_same_atlas(local_256, tmp_path / "cancelled.zarr")
    assert verify_store(tmp_path / "cancelled.zarr").ok
