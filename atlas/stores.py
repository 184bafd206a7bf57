"""Where an atlas lives: local paths and fsspec URLs, and one clear error when a store cannot be read.

Shared by the query layer (:func:`atlas.query.open_atlas`) and the pipeline's store checks, so a
missing store, an unknown protocol or a missing fsspec backend reads the same everywhere.
"""

from __future__ import annotations

import contextlib
import warnings

from ..kernels.errors import BasinAtlasError

__all__ = ["PROTOCOL_EXTRAS", "ignoring_build_files", "is_url", "reader_store", "store_error"]

#: URL protocol -> how to install its fsspec backend.
PROTOCOL_EXTRAS = {
    "s3": "pip install 'basin-atlas[s3]' (s3fs)",
    "http": "pip install 'basin-atlas[http]' (aiohttp, requests)",
    "https": "pip install 'basin-atlas[http]' (aiohttp, requests)",
    "gs": "pip install gcsfs",
    "gcs": "pip install gcsfs",
    "az": "pip install adlfs",
    "abfs": "pip install adlfs",
}


def is_url(store) -> bool:
    """Whether ``store`` is an fsspec URL (``s3://...``, ``https://...``) rather than a local path."""
    return "://" in str(store)


@contextlib.contextmanager
def ignoring_build_files():
    """Silence zarr's warning about the build's own files (ledger, lock, manifest) inside a store.

    They are deliberate: a build keeps everything its resume needs inside the store, beside the
    zarr metadata, and zarr reads past them.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Object at .* is not recognized as a component", UserWarning)
        yield


def store_error(location: str, error: BaseException) -> BasinAtlasError | None:
    """The one-line error for ``error`` met while opening the store at ``location``, or None if it is not ours.

    Covers a missing store, a store that is not a zarr group or not an atlas, an unknown URL
    protocol and a protocol whose fsspec backend is not installed.
    """
    import zarr.errors

    protocol = location.split("://", 1)[0] if is_url(location) else None
    if isinstance(error, ImportError) and protocol:
        hint = PROTOCOL_EXTRAS.get(protocol, f"install the fsspec backend of {protocol!r}")
        return BasinAtlasError(f"store={location!r}: reading {protocol}:// URLs needs a package that is not "
                               f"installed ({error}); {hint}")
    if isinstance(error, ValueError) and protocol and "protocol" in str(error).lower():
        return BasinAtlasError(f"store={location!r}: {protocol!r} is not a known fsspec protocol ({error})")
    if isinstance(error, (FileNotFoundError, zarr.errors.NodeNotFoundError)):
        return BasinAtlasError(f"store={location!r} holds no zarr group; give the path or URL of an atlas")
    if isinstance(error, (KeyError, ValueError)):
        return BasinAtlasError(f"store={location!r} is a zarr store but not an atlas built by basin-atlas ({error!r})")
    return None


def reader_store(location: str):
    """What ``xarray.open_zarr`` should read for ``location``: a zarr ``ZipStore`` for a local ``.zip``
    file, the ``atlas.zarr`` inside a publication directory (``basin-atlas publish``), else ``location``.
    """
    import os

    if not is_url(location):
        if os.path.isfile(location) and location.lower().endswith(".zip"):
            import zarr.storage

            return zarr.storage.ZipStore(location, mode="r")
        inner = os.path.join(location, "atlas.zarr")
        if not os.path.exists(os.path.join(location, "zarr.json")) and os.path.exists(os.path.join(inner, "zarr.json")):
            return inner
    return location
