"""Lazy package attributes (PEP 562): a package names its public objects and imports each on first use.

Used by every ``__init__`` of basin_atlas, so ``import basin_atlas`` and ``basin-atlas --help``
load no numba, dask or xarray, and a query-only user never loads dask.distributed or matplotlib.
"""

import importlib

__all__ = ["attach"]


def attach(package, table):
    """``(__getattr__, __dir__)`` for package ``package`` serving ``table``: name -> (submodule, attribute).

    ``submodule`` is relative to the package (``"query"``, ``".atlas.query"`` from the root); an
    ``attribute`` of None serves the submodule itself.
    """

    def __getattr__(name):
        try:
            submodule, attribute = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        module = importlib.import_module(submodule if submodule.startswith(".") else f".{submodule}", package)
        value = module if attribute is None else getattr(module, attribute)
        setattr(importlib.import_module(package), name, value)  # later look-ups skip __getattr__
        return value

    def __dir__():
        return sorted({*vars(importlib.import_module(package)), *table})

    return __getattr__, __dir__
