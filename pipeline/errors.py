"""The errors a build raises about its store and its tasks (all :class:`~basin_atlas.BasinAtlasError`)."""

from __future__ import annotations

from ..kernels.errors import BasinAtlasError

__all__ = ["IncompleteAtlasError", "SpecMismatchError", "StoreStateError", "TaskFailedError"]


class SpecMismatchError(BasinAtlasError):
    """The store holds the atlas of another spec."""


class StoreStateError(BasinAtlasError):
    """The store path holds something a build cannot resume (not an atlas, or a half-written template)."""


class IncompleteAtlasError(BasinAtlasError):
    """Tiles are still missing or altered after finalize recomputed them."""


class TaskFailedError(BasinAtlasError):
    """A tile (or finalize) task failed on every attempt; the message names the tile."""
