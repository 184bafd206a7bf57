"""The atlas: its schema, the opened-atlas object and its queries."""

from .query import Atlas, AtlasSlice, open_atlas

#: ``atlas.open(path_or_url)``: open an atlas store (see :func:`atlas.query.open_atlas`).
open = open_atlas

__all__ = ["Atlas", "AtlasSlice", "open", "open_atlas"]

# The store schema (dimensions, variables, attributes); figures live in atlas.plots (imported on demand: matplotlib).
from . import schema  # noqa: E402

__all__ += ["schema"]
