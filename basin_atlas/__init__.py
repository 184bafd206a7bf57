"""basin-atlas: basin-of-attraction atlases of the ball-on-paddle juggling robot.

This file is the top of the one import package ``basin_atlas``. ``[tool.setuptools.package-dir]``
in pyproject.toml maps the package folders, which stay at the repository root, to
``basin_atlas.kernels``, ``basin_atlas.atlas``, ``basin_atlas.pipeline``, ``basin_atlas.publication``
and ``basin_atlas.workflows``, so they never install as generic top-level modules.

The user-facing surface, imported lazily so that ``import basin_atlas`` costs milliseconds and a
query-only user never loads dask.distributed, click or matplotlib (not run as doctests: building
the reference atlas takes minutes):

>>> import basin_atlas                                        # doctest: +SKIP
>>> spec = basin_atlas.load_spec("reference")                 # doctest: +SKIP
>>> basin_atlas.build(spec, "reference.zarr")                 # doctest: +SKIP
>>> atlas = basin_atlas.open("reference.zarr")                # doctest: +SKIP
>>> atlas.slice(phase=0.75).classify_one(0.1, -0.5, orbit="P11", method="ra")   # doctest: +SKIP
>>> basin_atlas.plan(atlas, "P11,P12A", method="ra", seed=0)  # doctest: +SKIP

``basin_atlas.open`` is deliberately not in ``__all__``: ``from basin_atlas import *`` must not
shadow the builtin ``open``; it exports ``open_atlas`` instead.
"""

from __future__ import annotations

from .kernels.lazy import attach

__version__ = "0.2.0"

#: Public name -> (module relative to this package, attribute).
_LAZY = {
    "open": (".atlas.query", "open_atlas"),
    "open_atlas": (".atlas.query", "open_atlas"),
    "Atlas": (".atlas.query", "Atlas"),
    "AtlasSlice": (".atlas.atlas_slice", "AtlasSlice"),
    "QueryOptions": (".atlas.options", "QueryOptions"),
    "build": (".pipeline.driver", "build"),
    "load_spec": (".pipeline.spec", "load_spec"),
    "parse_spec": (".pipeline.spec", "parse_spec"),
    "verify_store": (".pipeline.verify", "verify_store"),
    "publish": (".publication.publisher", "publish"),
    "plan": (".atlas.planner", "plan"),
    "BasinAtlasError": (".kernels.errors", "BasinAtlasError"),
}

__all__ = sorted({*_LAZY} - {"open"}) + ["__version__"]
__getattr__, __dir__ = attach(__name__, _LAZY)
