"""A fingerprint of the code behind every value an atlas stores, so an atlas is never built by two versions.

A published atlas must be reproducible bit for bit.  Its stored values depend on the kernel code
(and on strict IEEE arithmetic, see ``kernels._numba``), so the pipeline records this fingerprint
in the store, refuses to resume a store built by different kernels, and refuses tile results from
a worker whose kernels differ from the driver's.

The fingerprint hashes the *code*, not the bytes of the files: each module is parsed with
:mod:`ast`, its docstrings (every bare string statement, which is a no-op) are dropped, and the
dump of the tree is hashed.  Comments, docstrings, blank lines and line breaks inside an
expression therefore leave it unchanged, while any change to a statement, a name or a constant
changes it.  The dump's format belongs to the Python version, so a store built under another
minor version of Python may be refused (the safe side).
"""

import ast
import functools
import hashlib
from pathlib import Path

#: The modules whose code decides a stored value: ``label`` and ``steps`` (the simulation:
#: ``tile`` -> ``simulate``, on the paddles of ``designs``/``trajectory``, with the codes of
#: ``labels``, the defaults of ``params`` and the numba settings of ``_numba``), the derived
#: ``margin`` (``interpolate.basin_margin``), and the orbit catalogue variables (``catalogue``,
#: which also runs ``balls.impact_sequence``).  Not listed, because no stored value depends on
#: them: ``errors`` (the exception class), ``chaos`` (attractor studies, not stored in an atlas),
#: ``fingerprint``, ``__init__`` and ``_lazy`` (lazy re-exports).  A test checks that the list is closed under
#: the modules' relative imports, apart from those.
FINGERPRINT_MODULES = (
    "_numba.py",
    "labels.py",
    "params.py",
    "trajectory.py",
    "designs.py",
    "simulate.py",
    "tile.py",
    "interpolate.py",
    "balls.py",
    "catalogue.py",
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


def code_digest(source, filename="<source>"):
    """The normalized code of one module's ``source`` text: ``ast.dump`` of its tree without docstrings.

    Raises:
        SyntaxError: ``source`` is not valid Python (naming ``filename``).
    """
    return ast.dump(_without_docstrings(ast.parse(source, filename=filename)), include_attributes=False)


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


@functools.lru_cache(maxsize=1)
def kernels_fingerprint():
    """The fingerprint of this installation's kernels: :func:`code_fingerprint` of :data:`FINGERPRINT_MODULES`."""
    return code_fingerprint(Path(__file__).resolve().parent, FINGERPRINT_MODULES)
