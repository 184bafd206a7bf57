"""The build pipeline: spec, tile plan, dask scheduling, store writes, ledger, resume, finalize, verify."""

from .driver import (
    BuildReport,
    IncompleteAtlasError,
    SpecMismatchError,
    StoreStateError,
    build,
    compute_tile_eagerly,
    dask_client,
    slurm_cluster,
)
from .ledger import BuilderLockedError
from .plan import GridSlice, Tile, TilePlan
from .spec import AtlasSpec, SpecError, load_spec, parse_spec
from .verify import StoreStatus, VerifyReport, store_status, verify_store

__all__ = [
    "GridSlice",
    "AtlasSpec",
    "BuildReport",
    "BuilderLockedError",
    "IncompleteAtlasError",
    "SpecError",
    "SpecMismatchError",
    "StoreStateError",
    "StoreStatus",
    "Tile",
    "TilePlan",
    "VerifyReport",
    "build",
    "compute_tile_eagerly",
    "dask_client",
    "load_spec",
    "parse_spec",
    "slurm_cluster",
    "store_status",
    "verify_store",
]
