"""The build pipeline: spec, tile plan, dask scheduling, store writes, ledger, resume, finalize, verify.

Names are imported on first use, so reading a spec or verifying a store never loads
dask.distributed (which only :mod:`.driver` and :mod:`.cluster` clients need).
"""

import importlib

#: Public name -> submodule that defines it.
_LAZY = {
    "BuildReport": "driver",
    "IncompleteAtlasError": "driver",
    "SpecMismatchError": "driver",
    "StoreStateError": "driver",
    "build": "driver",
    "compute_tile_eagerly": "driver",
    "ClusterSpec": "cluster",
    "SlurmSpec": "cluster",
    "available_cores": "cluster",
    "dask_client": "cluster",
    "slurm_cluster": "cluster",
    "BuilderLockedError": "ledger",
    "GridSlice": "plan",
    "Tile": "plan",
    "TilePlan": "plan",
    "AtlasSpec": "spec",
    "SpecError": "spec",
    "load_spec": "spec",
    "parse_spec": "spec",
    "StoreStatus": "verify",
    "VerifyReport": "verify",
    "store_status": "verify",
    "verify_store": "verify",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted({*globals(), *_LAZY})
