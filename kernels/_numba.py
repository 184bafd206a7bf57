"""The one home of numba settings for every kernel in the project.

Kernels run under dask *threads*, so they release the GIL (``nogil=True``) and are
cached on disk (``cache=True``; point ``NUMBA_CACHE_DIR`` at node-local disk on a
cluster).  ``parallel=True`` is never used: numba's workqueue threading layer aborts
when it is entered from several threads at once, and dask already supplies the
parallelism.  ``fastmath`` stays off: strict IEEE arithmetic (no reassociation, no reciprocal
rewrites, no FMA contraction) makes a tile bit-identical on every machine and numba version that
compiles the same code, which a published atlas built across cluster nodes relies on.
"""

import numba

#: Options shared by every compiled kernel.
JIT_OPTIONS = dict(nopython=True, nogil=True, cache=True, fastmath=False, error_model="numpy")


def jit(*args, **overrides):
    """``numba.njit`` with the project's settings; ``@jit`` or ``@jit(inline="always")``."""
    options = {**JIT_OPTIONS, **overrides}
    if args and callable(args[0]) and len(args) == 1:
        return numba.jit(**options)(args[0])
    return numba.jit(*args, **options)
