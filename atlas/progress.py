"""Which tqdm progress bar to draw: ``tqdm.auto``'s choice, without its "IProgress not found" warning.

``tqdm.auto`` picks the notebook widget inside any Jupyter kernel and, where ipywidgets is not installed
(a kernel run by nbclient, VS Code, ``jupyter console``), warns "IProgress not found. Please update jupyter
and ipywidgets" before falling back to the text bar. :func:`tqdm_class` makes the same choice by asking
first: the widget where a kernel runs and ipywidgets can be imported, the text bar (on stderr) elsewhere.
tqdm is optional (the ``[build]`` extra): callers import-guard this function's ImportError.
"""

from __future__ import annotations

import importlib.util
import sys

__all__ = ["in_notebook_kernel", "tqdm_class"]


def in_notebook_kernel() -> bool:
    """Whether this process is a Jupyter kernel (IPython loaded, running under an ``IPKernelApp``)."""
    ipython = sys.modules.get("IPython")
    get_ipython = getattr(ipython, "get_ipython", None)
    shell = get_ipython() if get_ipython else None
    return shell is not None and "IPKernelApp" in getattr(shell, "config", {})


def tqdm_class():
    """The tqdm class to draw a bar with: ``tqdm.notebook.tqdm`` in a kernel with ipywidgets, else ``tqdm.std.tqdm``.

    Raises:
        ImportError: tqdm is not installed.
    """
    if in_notebook_kernel() and importlib.util.find_spec("ipywidgets") is not None:
        from tqdm.notebook import tqdm
    else:
        from tqdm.std import tqdm
    return tqdm
