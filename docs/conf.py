"""Sphinx configuration of the basin-atlas documentation (``sphinx-build -W --keep-going docs docs/_build/html``).

The pages are MyST Markdown; the tutorials are MyST notebooks that myst-nb executes on every build.
The API reference is generated at build time from the ``__all__`` of ``basin_atlas`` and each of
its packages (``_ext/basin_atlas_docs.py``), so a new public name appears without editing a page.
The build runs offline (no intersphinx): references into numpy, xarray, dask, zarr, matplotlib
and the standard library are left as plain text (``nitpick_ignore_regex``), while every
reference to a ``basin_atlas`` name must resolve (``nitpicky``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import basin_atlas

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "basin-atlas"
author = "The basin-atlas developers"
copyright = "2026, The basin-atlas developers"
release = basin_atlas.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "myst_nb",
    "sphinx_click",
    "basin_atlas_docs",
]

exclude_patterns = ["_build", "jupyter_execute", ".jupyter_cache", "**.ipynb_checkpoints", "README.md"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb"}
root_doc = "index"

# Warnings are errors in CI (-W); every reference to the project's own API must resolve.
nitpicky = True
# No network at build time, so no intersphinx: names of other projects and of the standard library stay
# unlinked. Only these prefixes are forgiven; a basin_atlas name that does not resolve is an error.
_EXTERNAL = [
    r"(np|numpy|xr|xarray|dask|distributed|zarr|numba|fsspec|matplotlib|pystac|click|pathlib|os|typing|collections|"
    r"datetime|concurrent|asyncio|io|logging|subprocess|types|enum|dataclasses|json|abc|tomllib)(\..*)?",
    r"(Path|PathLike|Figure|Axes|Client|Future|Dataset|DataArray|ndarray|ArrayLike|NDArray|DTypeLike|Callable|"
    r"Iterable|Iterator|Sequence|Mapping|MutableMapping|Any|Self|Literal|Union|Optional|TextIO|BinaryIO|"
    r"Generator|Hashable|Group|Array|Store|LocalCluster|SLURMCluster|AbstractFileSystem|FSMap|"
    r"Executor|Logger|Lock|Thread|Event|Queue|TracebackType)",
    r"(int|float|str|bytes|bool|dict|list|tuple|set|frozenset|object|type|None|complex|slice|callable|"
    r"optional|array|array-like|array_like|iterable|mapping|sequence|function|default|"
    r"ValueError|TypeError|KeyError|RuntimeError|OSError|FileNotFoundError|FileExistsError|TimeoutError|"
    r"Exception|BaseException|NotImplementedError|IndexError|ArithmeticError|OverflowError|"
    r"ZeroDivisionError|PermissionError|KeyboardInterrupt|SystemExit|StopIteration|LookupError|"
    r"AttributeError|ImportError|ModuleNotFoundError|UnicodeError|AssertionError|EOFError|"
    r"ConnectionError|BrokenPipeError|InterruptedError|IsADirectoryError|NotADirectoryError|"
    r"float64|int8|int16|int32|int64|uint8|bool_)",
    r".*\[.*",  # pieces of a generic type (tuple[str, ...]) that napoleon splits at its commas
]
nitpick_ignore_regex = [(role, pattern) for role in ("py:class", "py:obj", "py:exc", "py:data", "py:func",
                                                      "py:meth", "py:mod", "py:attr") for pattern in _EXTERNAL]

# autodoc: Google-style docstrings (napoleon), one style throughout the package.
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
autoclass_content = "both"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_attr_annotations = True
python_use_unqualified_type_names = True

# MyST and the executed tutorials.
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath", "amsmath", "substitution"]
myst_heading_anchors = 3
# Every tutorial runs on every build ("force"); a cell that raises fails the build.
nb_execution_mode = os.environ.get("BASIN_ATLAS_DOCS_EXECUTE", "force")
nb_execution_raise_on_error = True
nb_execution_timeout = 600
nb_execution_in_temp = True
nb_merge_streams = True

# Math as MathML, rendered by the browser itself (_ext/basin_atlas_docs.py): MathJax would come from a CDN.
html_math_renderer = "mathml"
html_theme = "pydata_sphinx_theme"
html_title = f"basin-atlas {release}"
html_static_path = ["_static"]
# A favicon of our own: without one the browser asks for /favicon.ico, a 404 in the console.
html_favicon = "_static/favicon.svg"
# The theme's light/dark switch starts from this mode (an empty one is a console error on first load).
html_context = {"default_mode": "auto"}
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "header_links_before_dropdown": 6,
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
    "secondary_sidebar_items": ["page-toc"],
}
html_sidebars = {"index": [], "changelog": []}
html_last_updated_fmt = None
html_show_sourcelink = False
