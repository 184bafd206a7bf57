"""A fingerprint of the code that decides the labels, so an atlas is never built by two versions.

A published atlas must be reproducible bit for bit.  The label of a grid point depends on the
kernel source (and on strict IEEE arithmetic, see ``kernels._numba``), so the pipeline records this
fingerprint in the store, refuses to resume a store built by different kernels, and refuses tile
results from a worker whose kernels differ from the driver's.
"""

import functools
import hashlib
from pathlib import Path

#: Modules whose source decides a label or a step count.
LABEL_MODULES = ("_numba.py", "labels.py", "params.py", "trajectory.py", "designs.py", "simulate.py", "tile.py")


@functools.lru_cache(maxsize=1)
def kernels_fingerprint():
    """SHA-256 (hex, first 16 characters) over the source of :data:`LABEL_MODULES`."""
    digest = hashlib.sha256()
    folder = Path(__file__).resolve().parent
    for name in LABEL_MODULES:
        digest.update(name.encode())
        digest.update((folder / name).read_bytes())
    return digest.hexdigest()[:16]
