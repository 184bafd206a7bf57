"""The build pipeline: spec, tile plan, dask scheduling, store writes, ledger, resume, finalize, verify.

Names are imported on first use, so reading a spec or verifying a store never loads
dask.distributed (which only :mod:`.schedule` and :mod:`.cluster` clients need).
"""

from ..kernels.lazy import attach

#: Public name -> (submodule, attribute).
_LAZY = {
    "BuildReport": ("driver", "BuildReport"),
    "IncompleteAtlasError": ("errors", "IncompleteAtlasError"),
    "SpecMismatchError": ("errors", "SpecMismatchError"),
    "StoreStateError": ("errors", "StoreStateError"),
    "TaskFailedError": ("errors", "TaskFailedError"),
    "build": ("driver", "build"),
    "HeadStart": ("head_start", "HeadStart"),
    "compute_tile_eagerly": ("tasks", "compute_tile_eagerly"),
    "ClusterSpec": ("cluster", "ClusterSpec"),
    "SchedulerLostError": ("cluster", "SchedulerLostError"),
    "SlurmSpec": ("cluster", "SlurmSpec"),
    "available_cores": ("cluster", "available_cores"),
    "dask_client": ("cluster", "dask_client"),
    "slurm_cluster": ("cluster", "slurm_cluster"),
    "BuilderLockedError": ("locks", "BuilderLockedError"),
    "BuildEstimate": ("estimate", "BuildEstimate"),
    "PlanTooLargeError": ("estimate", "PlanTooLargeError"),
    "estimate_build": ("estimate", "estimate_build"),
    "StoreLocation": ("..atlas.stores", "StoreLocation"),
    "GridSlice": ("plan", "GridSlice"),
    "Tile": ("plan", "Tile"),
    "TilePlan": ("plan", "TilePlan"),
    "AtlasSpec": ("spec", "AtlasSpec"),
    "SpecError": ("spec", "SpecError"),
    "load_spec": ("spec", "load_spec"),
    "parse_spec": ("spec", "parse_spec"),
    "StoreStatus": ("verify", "StoreStatus"),
    "VerifyReport": ("verify", "VerifyReport"),
    "store_status": ("verify", "store_status"),
    "verify_store": ("verify", "verify_store"),
}

__all__ = sorted(_LAZY)
__getattr__, __dir__ = attach(__name__, _LAZY)
