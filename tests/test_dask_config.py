"""The dask settings a build gives the clusters it starts (``pipeline.cluster.COMPUTE_DASK_CONFIG``)."""

from __future__ import annotations

import re

import dask.config

from basin_atlas.pipeline.cluster import (
    COMPUTE_DASK_CONFIG,
    ClusterSpec,
    compute_dask_config,
    compute_dask_environment,
    dask_client,
)

from conftest import REPOSITORY


def test_compute_settings_give_way_to_the_users_own_config(monkeypatch):
    assert compute_dask_config() == COMPUTE_DASK_CONFIG
    # A DASK_* variable names the key: the user's, even at distributed's default value.
    monkeypatch.setenv("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", "True")
    assert "distributed.worker.profile.enabled" not in compute_dask_config()
    monkeypatch.delenv("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED")
    with dask.config.set({"distributed.admin.tick.interval": "50ms"}):
        assert set(compute_dask_config()) == set(COMPUTE_DASK_CONFIG) - {"distributed.admin.tick.interval"}
    assert compute_dask_environment() == {
        "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
        "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "1s",
        "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL": "2s",
        "DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL": "1s",
    }


def test_the_environment_variables_set_what_they_name(monkeypatch):
    """dask reads each variable back as the key and value it stands for."""
    for name, value in compute_dask_environment().items():
        monkeypatch.setenv(name, value)
    read = dask.config.collect()
    for key, value in COMPUTE_DASK_CONFIG.items():
        assert dask.config.get(key, config=read) == value, key


def _worker_settings(dask_worker) -> dict:
    return {"profiling": "profile" in dask_worker.periodic_callbacks,
            "tick_s": dask_worker._tick_interval,
            "monitor_ms": dask_worker.periodic_callbacks["monitor"].callback_time}


def test_the_embedded_local_cluster_runs_with_the_compute_settings():
    with dask_client(ClusterSpec(), workers=1) as client:
        settings, = client.run(_worker_settings).values()
    assert settings == {"profiling": False, "tick_s": 1.0, "monitor_ms": 2000}
    # Set for the cluster's start only: the process's own dask config is unchanged.
    assert dask.config.get("distributed.worker.profile.enabled") is True


def test_the_docs_give_the_same_settings_for_your_own_workers():
    section = (REPOSITORY / "docs" / "howto" / "own-cluster.md").read_text()
    exports = dict(re.findall(r"^export (DASK_\w+)=(\S+)$", section, flags=re.MULTILINE))
    assert exports == compute_dask_environment()
