"""Sphinx extension of the basin-atlas docs: the API reference and the label-code table, generated from the code.

At ``builder-inited`` it writes ``reference/api/<package>.md`` for ``basin_atlas`` and each of its
packages, one entry per name of the package's ``__all__``. A name exported by several packages
(``basin_atlas.Atlas`` is ``basin_atlas.atlas.Atlas``) is documented once, at the first package
that exports it (the top level first); the others link to it. Constants get the ``#:`` comment
of the module that defines them (found through the package's lazy-import map ``_LAZY``).

It also resolves references written with a defining module's path (``basin_atlas.kernels.params.
ModelParameters`` in a type hint) to the public name documented for the same object, so the
nitpicky build only fails on references that point at nothing public.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
import types
from pathlib import Path

from docutils import nodes
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging

LOGGER = logging.getLogger(__name__)

#: The packages whose ``__all__`` is the public API, in the order a shared name is documented.
PACKAGES = (
    ("basin_atlas", "The top-level package: what most users need."),
    ("basin_atlas.atlas", "Opened atlases, queries, the planner, the studies, figures and the store schema."),
    ("basin_atlas.pipeline", "The build: specs, the tile plan, scheduling, store writes, resume, verify."),
    ("basin_atlas.publication", "Publication of finished atlases as citable datasets."),
    ("basin_atlas.kernels", "Numba kernels: trajectories, the exact impact solver, classification, interpolation."),
    ("basin_atlas.workflows", "The command line (see the CLI reference)."),
)

#: Public object id -> documented public name, filled when the pages are generated.
PUBLIC_NAMES: dict[int, str] = {}
#: Defining ``module.qualname`` -> documented public name.
DEFINED_AS: dict[str, str] = {}


def _defining_module(package, name):
    """The module that defines ``package.name`` according to the package's lazy map, else None."""
    entry = getattr(package, "_LAZY", {}).get(name)
    if entry is None:
        return None
    module = entry[0]
    return importlib.util.resolve_name(module if module.startswith(".") else "." + module, package.__name__)


def _data_comment(package, name) -> str:
    """The ``#:`` comment above ``name``'s assignment in its defining module (empty if none)."""
    module_name = _defining_module(package, name)
    attribute = getattr(package, "_LAZY", {}).get(name, (None, name))[1] or name
    if module_name is None:
        return ""
    try:
        analyzer = ModuleAnalyzer.for_module(module_name)
        analyzer.analyze()
    except Exception:  # a module without source (never in this package): no comment
        return ""
    lines = analyzer.attr_docs.get(("", attribute))
    return "\n".join(lines).strip() if lines else ""


def _kind(obj) -> str:
    if isinstance(obj, types.ModuleType):
        return "module"
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if callable(obj):
        return "function"
    return "data"


def _short_repr(value) -> str:
    text = repr(value)
    return text if len(text) <= 200 else text[:197] + "..."


def _entry(package, name, obj) -> list[str]:
    full = f"{package.__name__}.{name}"
    kind = _kind(obj)
    if kind == "module":
        if obj.__name__.endswith(".cli"):
            return [f"## `{name}`", "", f"```{{eval-rst}}\n.. py:module:: {obj.__name__}\n```", "",
                    f"The module `{obj.__name__}`: the `basin-atlas` command line, documented command by command "
                    "in the {doc}`CLI reference <../cli>`.", ""]
        return [f"## `{name}`", "", f"```{{eval-rst}}\n.. automodule:: {obj.__name__}\n   :members:\n"
                "   :no-show-inheritance:\n```", ""]
    if kind == "data":
        comment = _data_comment(package, name)
        body = "\n".join("   " + line if line else "" for line in comment.splitlines())
        # The page declares its module (py:module), so the name here is relative to it.
        return [f"```{{eval-rst}}\n.. py:currentmodule:: {package.__name__}\n\n.. py:data:: {name}\n"
                f"   :value: {_short_repr(obj)}\n\n{body}\n```", ""]
    directive = {"class": "autoclass", "exception": "autoexception", "function": "autofunction"}[kind]
    options = ""
    if kind in ("class", "exception"):
        options = "\n   :members:\n   :show-inheritance:"
        documented = _attributes_section(obj)
        if documented:
            # Documented by the docstring's Attributes section already (napoleon); once is enough.
            options += "\n   :exclude-members: " + ", ".join(documented)
    return [f"```{{eval-rst}}\n.. {directive}:: {full}{options}\n```", ""]


def _attributes_section(cls) -> list[str]:
    """The names listed in the Attributes section of ``cls``'s Google-style docstring."""
    doc = inspect.getdoc(cls) or ""
    match = re.search(r"^Attributes:\s*\n((?:[ \t]+.*\n?|\s*\n)+)", doc, flags=re.MULTILINE)
    if not match:
        return []
    block = match.group(1)
    indent = min(len(line) - len(line.lstrip()) for line in block.splitlines() if line.strip())
    names = []
    for line in block.splitlines():
        if line.strip() and len(line) - len(line.lstrip()) == indent:
            name = re.match(r"\s*\**([A-Za-z_][A-Za-z0-9_]*)", line)
            if name:
                names.append(name.group(1))
    return names


def write_api_pages(app) -> None:
    """Write ``reference/api/*.md`` from the packages' ``__all__``."""
    out = Path(app.srcdir) / "reference" / "api"
    out.mkdir(parents=True, exist_ok=True)
    PUBLIC_NAMES.clear()
    DEFINED_AS.clear()
    pages = []
    for package_name, summary in PACKAGES:
        package = importlib.import_module(package_name)
        lines = [f"# `{package_name}`", "", summary, "", f"```{{eval-rst}}\n.. py:module:: {package_name}\n```", "",
                 f"Every name in `{package_name}.__all__`, in alphabetical order.", ""]
        elsewhere = []
        for name in sorted(package.__all__, key=str.lower):
            obj = getattr(package, name)
            documented = PUBLIC_NAMES.get(id(obj)) if not isinstance(obj, (int, float, str, tuple)) else None
            if documented is not None:
                elsewhere.append(f"- `{name}`: the same object as {{py:obj}}`{documented}`")
                continue
            full = f"{package_name}.{name}"
            if not isinstance(obj, (int, float, str, bool, tuple, type(None))):
                PUBLIC_NAMES[id(obj)] = full
            if hasattr(obj, "__module__") and hasattr(obj, "__qualname__"):
                DEFINED_AS.setdefault(f"{obj.__module__}.{obj.__qualname__}", full)
            if isinstance(obj, types.ModuleType):
                DEFINED_AS.setdefault(obj.__name__, obj.__name__)
            lines += _entry(package, name, obj)
        if elsewhere:
            lines += ["## Also exported here", "", *elsewhere, ""]
        page = package_name.replace("basin_atlas", "basin_atlas").replace(".", "-")
        _write_if_changed(out / f"{page}.md", "\n".join(lines))
        pages.append(page)
    index = ["# API reference", "",
             "Generated from the docstrings of every name in the `__all__` of `basin_atlas` and of each package. "
             "Docstrings are Google style; units are stated in each argument's description.", "",
             "```{toctree}", ":maxdepth: 1", "", *pages, "```", ""]
    _write_if_changed(out / "index.md", "\n".join(index))


def _write_if_changed(path: Path, text: str) -> None:
    # Unchanged pages keep their mtime, so incremental builds stay incremental.
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def _lookup(path: str):
    """The object at dotted ``path`` (a module, then attributes), or raise LookupError."""
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for part in parts[cut:]:
                obj = getattr(obj, part)
        except AttributeError as error:
            raise LookupError(path) from error
        return obj
    raise LookupError(path)


def _docstring_owner(node) -> str | None:
    """The dotted name of the object whose docstring holds ``node`` (from docutils' source line)."""
    while node is not None:
        source = node.get("source") if hasattr(node, "get") else None
        source = source or getattr(node, "source", None)
        if source and "docstring of " in source:
            return source.rsplit("docstring of ", 1)[1]
        node = node.parent
    return None


#: References that point at a real but non-public object: rendered as code, no link (listed at the end).
UNLINKED: set[str] = set()


def resolve_by_definition(app, env, node, contnode):
    """Resolve a reference to the public name documented for the same object.

    ``basin_atlas.kernels.params.ModelParameters`` (a type hint), ``kernels.orbit_catalogue`` or a bare
    ``ORBIT_NAMES`` in a docstring of ``basin_atlas.kernels.labels`` all point at one object; when that
    object is public the reference links to its entry. When it exists but is not public (a module
    constant a docstring mentions) it is shown as code without a link. Anything else stays unresolved,
    which the nitpicky build reports.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    owner = _docstring_owner(node) or ""
    scopes = [node.get("py:class"), node.get("py:module")]
    owner_parts = owner.split(".")
    scopes += [".".join(owner_parts[:cut]) for cut in range(len(owner_parts), 0, -1)]
    candidates = [target, f"basin_atlas.{target}"] + [f"{scope}.{target}" for scope in scopes if scope]
    for candidate in candidates:
        public = DEFINED_AS.get(candidate)
        if public is None:
            try:
                obj = _lookup(candidate)
            except LookupError:
                continue
            if isinstance(obj, types.ModuleType):
                public = obj.__name__ if obj.__name__ in DEFINED_AS.values() else None
            else:
                public = PUBLIC_NAMES.get(id(obj))
            if public is None:
                owner_name, _, member = candidate.rpartition(".")
                try:
                    holder = _lookup(owner_name)
                except LookupError:
                    holder = None
                if holder is not None and id(holder) in PUBLIC_NAMES:
                    public = f"{PUBLIC_NAMES[id(holder)]}.{member}"
        if public is None:
            if candidate.startswith("basin_atlas"):
                UNLINKED.add(candidate)
                return contnode
            continue
        domain = env.get_domain("py")
        for role in ("obj", "class", "func", "exc", "data", "meth", "attr", "mod"):
            found = domain.resolve_xref(env, node.get("refdoc"), app.builder, role, public, node, contnode)
            if found is not None:
                return found
        UNLINKED.add(candidate)
        return contnode
    return None


_SUBSTITUTION = re.compile(r"(?<![\\`|])\|(?=[^\s|])([^|\n`]*?[^\s|\\])\|(?![`|])")


#: What napoleon may take for an attribute's type: ``int``, ``tuple[str, ...]``, ``str | None``.
_TYPE = re.compile(r"[\w.]+(\[[\w., |\[\]]*\])?( \| [\w.]+(\[[\w., |\[\]]*\])?)*")


def prepare_docstring(app, what, name, obj, options, lines) -> None:
    """Before napoleon: keep math-style ``|x|`` as text, and prose first lines of attributes as prose.

    Docstrings write absolute values and norms as ``|lambda|``, which reStructuredText would read as a
    substitution. Napoleon reads the first line of an attribute's docstring as ``type: description``;
    a first line that is a sentence with a colon is not a type, so it is broken after the colon.
    """
    for index, line in enumerate(lines):
        lines[index] = _SUBSTITUTION.sub(lambda match: "\\|" + match.group(1) + "\\|", line)
    if what in ("attribute", "property", "data") and lines:
        head, colon, _ = lines[0].partition(":")
        if colon and not _TYPE.fullmatch(head.strip()):
            # Napoleon takes "X: y" apart but leaves a line ending in its colon whole; the rest follows on.
            lines[0:1] = [head + colon, lines[0][len(head) + 1:].lstrip()]


def report_unlinked(app, exception) -> None:
    if exception is None and UNLINKED:
        LOGGER.info("references shown without a link (real objects outside the public API): %s",
                    ", ".join(sorted(UNLINKED)))


def label_table() -> str:
    """The label codes as a Markdown table, from ``basin_atlas.kernels.labels``."""
    from basin_atlas.kernels import labels

    meaning = {
        "OUTSIDE": "the initial state is not in the region R (MODEL.md 5); not simulated",
        "UNRESOLVED": "no orbit within `max_impacts` impacts",
        "P11": "one impact per period, apex h1",
        "P12A": "one impact every 2 periods, apex 4 h1, even periods since the join",
        "P12B": "one impact every 2 periods, odd periods",
        "P13A": "one impact every 3 periods, apex 9 h1, periods since the join = 0 mod 3",
        "P13B": "as P13A, = 1 mod 3",
        "P13C": "as P13A, = 2 mod 3",
        "P21": "two impacts per period, two apex heights",
        "OTHER": "another P_l^k orbit, not in the catalogue",
        "REST": "the ball comes to rest on the paddle (two impacts closer than `rest_interval`)",
        "TOO_HIGH": "a flight above `height_limit`",
    }
    rows = ["| code | name | flag meaning | what it means |", "|---|---|---|---|"]
    flags = labels.FLAG_MEANINGS.split()
    for (code, name), flag in zip(labels.LABEL_NAMES.items(), flags):
        what = meaning.get(name, f"the periodic orbit {name} (MODEL.md section 4)")
        rows.append(f"| {code} | `{name}` | `{flag}` | {what} |")
    return "\n".join(rows)


def write_generated_tables(app) -> None:
    out = Path(app.srcdir) / "reference" / "_generated"
    out.mkdir(parents=True, exist_ok=True)
    _write_if_changed(out / "labels.md", label_table() + "\n")


def _mathml(latex: str, display: str) -> str:
    """``latex`` as MathML (browsers render it natively: no MathJax from a CDN, nothing to fetch)."""
    from latex2mathml.converter import convert

    return convert(latex, display=display)


def _visit_inline_math(self, node) -> None:
    self.body.append(_mathml(node.astext(), "inline"))
    raise nodes.SkipNode


def _visit_block_math(self, node) -> None:
    self.body.append(f'<div class="math notranslate nohighlight">{_mathml(node.astext(), "block")}</div>')
    raise nodes.SkipNode


def setup(app):
    # Math as MathML: the site must load with no request leaving 127.0.0.1 (the browser test checks it).
    app.add_html_math_renderer("mathml", (_visit_inline_math, None), (_visit_block_math, None))
    app.connect("builder-inited", write_api_pages)
    app.connect("builder-inited", write_generated_tables)
    app.connect("missing-reference", resolve_by_definition)
    app.connect("autodoc-process-docstring", prepare_docstring, priority=100)
    app.connect("build-finished", report_unlinked)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
