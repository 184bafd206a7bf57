"""Whole objects of a store: atomic local writes, concurrent object-store PUTs and GETs, build files as text.

A chunk, a template's metadata document or a build file (ledger, lock, tile hashes) is written
and read here as one whole object: a local file through a temporary and a rename, an object-store
object as one PUT or GET through obstore's client (:meth:`atlas.stores.StoreLocation.object_store`)
or, where that is not available, through the store's fsspec filesystem.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import json
import os
import uuid
from pathlib import Path
from typing import Any

from ..atlas.stores import StoreLocation
from ..kernels.errors import BasinAtlasError

__all__ = [
    "REMOTE_PUT_THREADS",
    "get_objects",
    "put_objects",
    "read_store_file",
    "write_json_atomically",
    "write_store_file",
    "write_text_atomically",
]

#: Concurrent whole-object PUTs and GETs of one batch (a template, a margin slice, a row re-read) through obstore.
REMOTE_PUT_THREADS = 8


def put_objects(where: StoreLocation, items: dict[str, bytes]) -> None:
    """Write whole objects (store-relative key -> bytes), each atomically.

    A local object goes to ``<key>.<uuid>.partial`` and is renamed over the key (zarr's own
    ``LocalStore`` protocol, so :func:`pipeline.store.remove_partial_files` and the listings know
    the leftovers of a killed writer); an object-store PUT is atomic, and a batch goes out
    concurrently.
    """
    if where.remote:
        objects = where.object_store()
        if objects is None:
            filesystem, root = where.filesystem()
            filesystem.pipe({f"{root}/{key}": data for key, data in items.items()})
            return
        import obstore

        def put(item: tuple[str, bytes]) -> None:
            with _obstore_errors(where, item[0]):
                obstore.put(objects, *item)

        if len(items) <= 2:
            for item in items.items():
                put(item)
            return
        # obstore releases the GIL: a batch (a template, a margin slice) goes out concurrently.
        with concurrent.futures.ThreadPoolExecutor(REMOTE_PUT_THREADS) as pool:
            list(pool.map(put, items.items()))
        return
    for key, data in items.items():
        path = os.path.join(where.url, key)
        temporary = f"{path}.{uuid.uuid4().hex}.partial"
        try:
            handle = open(temporary, "wb")
        except FileNotFoundError:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            handle = open(temporary, "wb")
        try:
            with handle:
                handle.write(data)
            os.replace(temporary, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
            raise


@contextlib.contextmanager
def _obstore_errors(where: StoreLocation, key: str):
    """obstore's errors as the OSError subclasses s3fs raises (FileNotFoundError, PermissionError, OSError), naming the object."""
    from obstore import exceptions

    try:
        yield
    except exceptions.NotFoundError:
        raise FileNotFoundError(f"{where.url}/{key}") from None
    except (exceptions.PermissionDeniedError, exceptions.UnauthenticatedError) as error:
        raise PermissionError(f"{where.url}/{key}: {error}".splitlines()[0]) from None
    except exceptions.BaseError as error:
        raise OSError(f"{where.url}/{key}: {type(error).__name__}: {error}".splitlines()[0]) from None


def get_objects(where: StoreLocation, keys: list[str]) -> list[bytes | None]:
    """The bytes of whole objects (store-relative keys), in order; None for an absent one."""
    objects = where.object_store() if where.remote else None
    if objects is not None:
        import obstore

        def fetch(key: str) -> bytes | None:
            try:
                with _obstore_errors(where, key):
                    return obstore.get(objects, key).bytes().to_bytes()
            except FileNotFoundError:
                return None

        if len(keys) <= 2:
            return [fetch(key) for key in keys]
        with concurrent.futures.ThreadPoolExecutor(REMOTE_PUT_THREADS) as pool:
            return list(pool.map(fetch, keys))
    if where.remote:
        filesystem, root = where.filesystem()
        paths = [f"{root}/{key}" for key in keys]
        found = filesystem.cat(paths, on_error="return")
        chunks = []
        for path in paths:
            value = found.get(path, None)
            if isinstance(value, BaseException) and not isinstance(value, FileNotFoundError):
                raise value
            chunks.append(value if isinstance(value, bytes) else None)
        return chunks
    chunks = []
    for key in keys:
        try:
            with open(os.path.join(where.url, key), "rb") as handle:
                chunks.append(handle.read())
        except FileNotFoundError:
            chunks.append(None)
    return chunks


def read_store_file(store, name: str) -> str | None:
    """The text of the file ``name`` (manifest, ledger, a ``zarr.json``) inside a local or fsspec store; None if absent.

    Raises:
        BasinAtlasError: the file is not UTF-8 text (damaged), naming it.
    """
    where = StoreLocation.of(store)
    try:
        if not where.remote:
            path = Path(where.url) / name
            return path.read_text(encoding="utf-8") if path.is_file() else None
        data = get_objects(where, [name])[0] if where.object_store() is not None else _cat_or_none(where, name)
        return None if data is None else data.decode("utf-8")
    except UnicodeDecodeError as error:  # a damaged build file: name it, never a codec traceback
        path = str(Path(where.url) / name) if not where.remote else f"{where.url.rstrip('/')}/{name}"
        raise BasinAtlasError(
            f"{path!r} is damaged (not UTF-8 text: {error.reason} at byte {error.start}); "
            "run basin-atlas verify, and rebuild (or re-publish) the store if it stays damaged"
        ) from None


def _cat_or_none(where: StoreLocation, name: str) -> bytes | None:
    filesystem, _ = where.filesystem()
    try:
        return filesystem.cat_file(where.key(name))
    except FileNotFoundError:
        return None


def write_store_file(store, name: str, text: str) -> None:
    """Write the file ``name`` whole: a fsynced temporary and a rename locally, one PUT on object stores."""
    where = StoreLocation.of(store)
    if not where.remote:
        write_text_atomically(Path(where.url) / name, text)
        return
    put_objects(where, {name: text.encode("utf-8")})


def write_json_atomically(path: Path, payload: Any) -> None:
    """Write JSON to ``path`` through a fsynced temporary file and a rename, so readers never see half of it."""
    write_text_atomically(path, json.dumps(payload, indent=1, sort_keys=True))


def write_text_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a fsynced temporary file and a rename."""
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)
