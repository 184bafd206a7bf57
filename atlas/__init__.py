"""The atlas: its schema, the opened-atlas object and its queries, the studies, the planner, figures.

Names are imported on first use, so ``import basin_atlas.atlas`` stays cheap and figures
(matplotlib) load only when asked for.
"""

from ..kernels.lazy import attach

#: Public name -> (submodule, attribute).
_LAZY = {
    "Atlas": ("query", "Atlas"),
    "AtlasSlice": ("atlas_slice", "AtlasSlice"),
    "QueryOptions": ("options", "QueryOptions"),
    "open_atlas": ("query", "open_atlas"),
    # ``atlas.open(path_or_url)``; not in __all__, so ``from basin_atlas.atlas import *`` keeps the builtin.
    "open": ("query", "open_atlas"),
    "atlas_model": ("model", "atlas_model"),
    "export_slice": ("export", "export_slice"),
    "atlas_metrics": ("metrics", "atlas_metrics"),
    "slice_metrics": ("basin_metrics", "slice_metrics"),
    "bifurcation_diagram": ("bifurcation", "bifurcation_diagram"),
    "sweep_basins": ("bifurcation", "sweep_basins"),
}

__all__ = ["Atlas", "AtlasSlice", "QueryOptions", "atlas_metrics", "atlas_model", "bifurcation_diagram", "export_slice",
           "open_atlas", "schema", "slice_metrics", "sweep_basins"]
__getattr__, __dir__ = attach(__name__, _LAZY)
