"""The one home of numba settings for every kernel in the project.

Kernels run under dask *threads*, so they release the GIL (``nogil=True``) and are
cached on disk (``cache=True``).  ``parallel=True`` is never used: numba's workqueue threading layer aborts
when it is entered from several threads at once, and dask already supplies the
parallelism.  ``fastmath`` stays off: strict IEEE arithmetic (no reassociation, no reciprocal
rewrites, no FMA contraction) makes a tile bit-identical on every machine and numba version that
compiles the same code, which a published atlas built across cluster nodes relies on.

Where the compiled kernels are cached (:func:`kernel_cache_directory`): numba checks a cached
function against its *own* source file only, so a kernel that calls a jitted helper of another
module (``tile`` -> ``simulate``) would load stale machine code after that helper changed, and an
upgrade that leaves the caller's file as it was would store values of the old code under the new
kernels fingerprint.  The project's kernels are therefore cached in a directory named by a digest
of every kernel module's source: any change to any kernel module starts a fresh cache.  The base is
``$NUMBA_CACHE_DIR`` when set (put it on node-local disk on a cluster), else
``$XDG_CACHE_HOME/basin-atlas/numba`` or ``~/.cache/basin-atlas/numba``.
"""

import contextlib
import functools
import hashlib
import os
import threading
from pathlib import Path

import numba
from numba.core import config as numba_config

#: Options shared by every compiled kernel.
JIT_OPTIONS = dict(nopython=True, nogil=True, cache=True, fastmath=False, error_model="numpy")

_CACHE_DIR_LOCK = threading.Lock()


#: The directory of the kernel modules whose sources name the cache.
KERNELS_DIRECTORY = Path(__file__).resolve().parent


@functools.cache
def kernel_sources_digest(directory: Path = KERNELS_DIRECTORY) -> str:
    """16 hex characters of sha256 over the name and bytes of every ``*.py`` module in ``directory``."""
    digest = hashlib.sha256()
    for path in sorted(Path(directory).glob("*.py")):
        digest.update(path.name.encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def kernel_cache_directory() -> Path:
    """The directory numba caches the kernels in: ``<base>/kernels-<digest of the kernel sources>``."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    if base:
        root = Path(base).expanduser() / "basin-atlas"
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "basin-atlas" / "numba"
    return root / f"kernels-{kernel_sources_digest()}"


@contextlib.contextmanager
def _kernel_cache():
    # numba's UserProvidedCacheLocator reads config.CACHE_DIR when a dispatcher enables caching (at
    # decoration), so it is set only around the project's own decorations: other libraries' caches stay
    # where numba puts them.
    with _CACHE_DIR_LOCK:
        previous = numba_config.CACHE_DIR
        numba_config.CACHE_DIR = str(kernel_cache_directory())
        try:
            yield
        finally:
            numba_config.CACHE_DIR = previous


def jit(*args, **overrides):
    """``numba.njit`` with the project's settings; ``@jit`` or ``@jit(inline="always")``."""
    options = {**JIT_OPTIONS, **overrides}
    if args and callable(args[0]) and len(args) == 1:
        return _decorate(args[0], (), options)
    return functools.partial(_decorate, signature=args, options=options)


def _decorate(function, signature=(), options=None):
    if not (options or {}).get("cache"):
        return numba.jit(*signature, **options)(function)
    with _kernel_cache():
        return numba.jit(*signature, **options)(function)
