"""A fingerprint of the code behind every value an atlas stores, so an atlas is never built by two versions.

A published atlas must be reproducible bit for bit.  Its stored values depend on the kernel code
(and on strict IEEE arithmetic, see ``kernels._numba``), so the pipeline records this fingerprint
in the store, refuses to resume a store built by different kernels, and refuses tile results from
a worker whose kernels differ from the driver's.

The fingerprint hashes the *code*, not the bytes of the files: each module is parsed with
:mod:`ast`, its docstrings (every bare string statement, which is a no-op) are dropped, and the
dump of the tree is hashed.  Comments, docstrings, blank lines and line breaks inside an
expression therefore leave it unchanged, while any change to a statement, a name or a constant
changes it.  The dump leaves out empty node fields, which Python versions add (``type_params``
in 3.12), so the fingerprint is the same on Python 3.11, 3.12 and 3.13 (a test runs it on each
interpreter it finds): a driver and workers on different Pythons agree when their kernels do.
"""

import ast
import functools
import hashlib
import os
import sys
from pathlib import Path

#: The modules whose code decides a stored value: ``label`` and ``steps`` (the simulation:
#: ``tile`` -> ``simulate``, on the paddles of ``designs``/``trajectory``, with the input checks of
#: ``states``, the codes of ``labels``, the defaults of ``params`` and the numba settings of
#: ``_numba``), the derived ``margin`` (``interpolate.basin_margin``), the orbit catalogue
#: variables (``catalogue``, which also runs ``balls.impact_sequence`` and
#: ``states.classify_states``), and the certified regions of classification "certified"
#: (``certify`` with ``interval``, ``interval_map`` and ``certificate``: labels, steps and the
#: certificate variables), and an [excitation] atlas's labels, steps and catalogue (MODEL.md 10:
#: ``sinusoid``'s solver and tile kernel, ``piecewise``'s for explicit pieces, ``excitation``'s paddle,
#: ``orbit_search``'s branches).  Not listed,
#: because no stored value depends on them: ``errors`` (the exception class), ``budget`` and
#: ``arguments`` (refusals of input before any work), ``chaos``
#: (attractor studies, not stored in an atlas), ``continuation``, ``feasibility`` and
#: ``impact_basin`` (the Chapter 2 and 4 studies, not stored either), ``fingerprint``,
#: ``__init__`` and ``lazy`` (lazy re-exports).  A test checks that the list is closed under the
#: modules' relative imports, apart from those.
FINGERPRINT_MODULES = (
    "_numba.py",
    "labels.py",
    "params.py",
    "trajectory.py",
    "designs.py",
    "simulate.py",
    "states.py",
    "tile.py",
    "interpolate.py",
    "balls.py",
    "catalogue.py",
    "interval.py",
    "interval_map.py",
    "certificate.py",
    "certify.py",
    "excitation.py",
    "sinusoid.py",
    "orbit_search.py",
    "piecewise.py",
)

#: Length of the fingerprint in hex characters (64 bits of SHA-256).
FINGERPRINT_LENGTH = 16


def _without_docstrings(tree):
    """``tree`` with every bare string statement removed (docstrings of modules, classes, functions)."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            node.body = [
                statement
                for statement in body
                if not (
                    isinstance(statement, ast.Expr)
                    and isinstance(statement.value, ast.Constant)
                    and isinstance(statement.value.value, str)
                )
            ]
    return tree


def _canonical(node):
    """A text form of an AST that is the same on every Python version that parses the code alike.

    Like ``ast.dump`` but without empty fields: versions add node fields (``type_params=[]`` on
    every function since 3.12), and ``ast.unparse`` chooses f-string quotes by version.
    """
    if isinstance(node, ast.AST):
        fields = ", ".join(f"{name}={_canonical(value)}" for name, value in ast.iter_fields(node)
                           if value is not None and value != [])
        return f"{type(node).__name__}({fields})"
    if isinstance(node, list):
        return "[" + ", ".join(_canonical(item) for item in node) + "]"
    return repr(node)


def code_digest(source, filename="<source>"):
    """The normalized code of one module's ``source`` text: its tree without docstrings, canonically dumped.

    Comments and formatting vanish in the tree; :func:`_canonical` keeps the text independent of
    the Python version, so a driver and workers on different Pythons agree when their kernels do.

    Raises:
        SyntaxError: ``source`` is not valid Python (naming ``filename``).
    """
    return _canonical(_without_docstrings(ast.parse(source, filename=filename)))


def code_fingerprint(folder, modules=FINGERPRINT_MODULES):
    """SHA-256 (hex, first :data:`FINGERPRINT_LENGTH` characters) over the code of ``modules`` in ``folder``.

    Args:
        folder: directory holding the modules (a path).
        modules: file names, hashed in this order together with their names.

    >>> code_fingerprint(Path(__file__).parent) == kernels_fingerprint()
    True
    """
    folder = Path(folder)
    digest = hashlib.sha256()
    for name in modules:
        path = folder / name
        digest.update(name.encode() + b"\0")
        digest.update(code_digest(path.read_text(encoding="utf-8"), str(path)).encode() + b"\0")
    return digest.hexdigest()[:FINGERPRINT_LENGTH]


def memoized_fingerprint(folder, modules=FINGERPRINT_MODULES):
    """:func:`code_fingerprint`, memoized in ``folder/__pycache__`` beside numba's cache.

    Parsing and dumping the modules would otherwise add to the start-up of every fresh
    interpreter (the driver and each worker). The memo is keyed by the SHA-256 of the raw bytes of the modules
    and of this file (which holds the algorithm) and by the interpreter's cache tag, so any
    edit, even a comment, makes a new memo; an unreadable or unwritable memo just means the
    fingerprint is computed.
    """
    folder = Path(folder)
    key = hashlib.sha256()
    for path in (*(folder / name for name in modules), Path(__file__)):
        key.update(path.read_bytes() + b"\0")
    memo = folder / "__pycache__" / f"fingerprint.{sys.implementation.cache_tag}.{key.hexdigest()[:32]}.txt"
    try:
        cached = memo.read_text(encoding="ascii")
        if len(cached) == FINGERPRINT_LENGTH and set(cached) <= set("0123456789abcdef"):
            return cached
    except OSError:
        pass
    fingerprint = code_fingerprint(folder, modules)
    try:
        memo.parent.mkdir(exist_ok=True)
        temporary = memo.with_name(f"{memo.name}.{os.getpid()}.tmp")
        temporary.write_text(fingerprint, encoding="ascii")
        os.replace(temporary, memo)
    except OSError:
        pass
    return fingerprint


@functools.lru_cache(maxsize=1)
def kernels_fingerprint():
    """The fingerprint of this installation's kernels: :func:`code_fingerprint` of :data:`FINGERPRINT_MODULES`.

    Memoized on disk (:func:`memoized_fingerprint`).
    """
    return memoized_fingerprint(Path(__file__).resolve().parent, FINGERPRINT_MODULES)
