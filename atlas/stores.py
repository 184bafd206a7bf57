"""Where an atlas lives: local paths and fsspec URLs, and one clear error when a store cannot be read.

One module over 500 lines: :class:`StoreLocation` and :func:`store_error` call each other.

Shared by the query layer (:func:`atlas.query.open_atlas`) and the pipeline's store checks, so a
missing store, an unknown protocol or a missing fsspec backend reads the same everywhere.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import os
import re
import urllib.error
import urllib.request
import warnings
from datetime import timedelta
from pathlib import Path

from ..kernels.errors import BasinAtlasError

__all__ = [
    "DAMAGE_ADVICE",
    "MANIFEST_NAME",
    "METADATA_ADVICE",
    "PROTOCOL_EXTRAS",
    "PUBLICATION_ZARR_NAME",
    "StoreLocation",
    "broken_metadata_file",
    "check_label_dtype",
    "chunk_error",
    "damaged_store_error",
    "decoded_or_named",
    "ignoring_build_files",
    "ignores_range_requests",
    "is_publication_location",
    "is_url",
    "open_store_dataset",
    "parse_storage_options",
    "range_request_error",
    "reader_store",
    "reading_store",
    "store_error",
]

logger = logging.getLogger(__name__)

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


def open_store_dataset(target, *, consolidated: bool = True, missing_only: bool = False, chunks=None,
                       storage_options: dict | None = None):
    """The zarr store ``target`` as an xarray Dataset, from its consolidated metadata where it has it, else read directly.

    The build's own files beside the metadata are ignored (:func:`ignoring_build_files`).

    Args:
        target: what ``xarray.open_zarr`` reads (a path, a URL, a zarr store; see :func:`reader_store`).
        consolidated: try the consolidated metadata first; False reads the store directly.
        missing_only: fall back to the direct read only where the consolidated metadata is missing;
            by default any KeyError or ValueError of the consolidated open (damaged consolidated
            metadata over intact arrays) falls back too.
        chunks: ``xarray.open_zarr``'s ``chunks`` (None: lazily indexed, without dask).
        storage_options: fsspec options of a URL (credentials, endpoint).

    Returns:
        ``(dataset, whether it was opened from the consolidated metadata)``.
    """
    import xarray as xr

    with ignoring_build_files():
        if consolidated:
            try:
                return xr.open_zarr(target, consolidated=True, chunks=chunks, storage_options=storage_options), True
            except (KeyError, ValueError) as error:
                if missing_only and "consolidated" not in str(error).lower():
                    raise
                logger.debug("no consolidated metadata in %s (%s); reading it directly", target, error)
        return xr.open_zarr(target, consolidated=False, chunks=chunks, storage_options=storage_options), False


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
    damaged = damaged_store_error(location, error, "its metadata")
    if damaged is not None:
        return damaged
    if isinstance(error, (KeyError, ValueError)):
        return BasinAtlasError(f"store={location!r} is a zarr store but not an atlas built by basin-atlas ({error!r})")
    return None


#: What to do about a damaged store, said once (every damaged-store error ends with it).
DAMAGE_ADVICE = ("run `basin-atlas verify {store}` to list the damaged parts; delete the damaged chunk files and "
                 "rerun `basin-atlas build` on the store to recompute those tiles, or re-publish (copy) the atlas "
                 "from an intact source")
#: What to do when a store's metadata or coordinates are damaged: a build does not rewrite them.
METADATA_ADVICE = ("run `basin-atlas verify {store}` to list the damaged parts; a build does not rewrite metadata or "
                   "coordinates, so re-publish (copy) the atlas from an intact source, or rebuild it into a new --store")


@contextlib.contextmanager
def reading_store(location, what: str):
    """Turn an error from decoding a damaged store into one line naming the file and what to do.

    ``what`` names what was being read (e.g. "the label slice at {...}"); a chunk that cannot be
    decoded is then located and named by its key (``label/c/1/0/0/0/0/0/0/0``). Errors that are
    not damage (and the project's own errors) pass through unchanged.
    """
    try:
        yield
    except BasinAtlasError:
        raise
    except Exception as error:  # noqa: BLE001 - translated only where it is damage
        translated = damaged_store_error(str(getattr(location, "url", location)), error, what)
        if translated is None:
            raise
        raise translated from None


#: An ``http(s)://`` URL inside a location, chained (``zip::https://host/atlas.zarr.zip``) or not.
_HTTP_URL = re.compile(r"(?:^|::)(https?://.+)$")
#: Seconds the range probe waits for the server.
_PROBE_TIMEOUT = 10.0


def ignores_range_requests(location: str) -> str | None:
    """The probed URL if the HTTP server behind ``location`` ignores byte-range requests, else None.

    It asks for ``Range: bytes=0-0`` of the location's first file (the zip itself, or the store's root
    ``zarr.json``): a server that honours ranges answers 206 with one byte; ``python -m http.server`` answers 200
    with the whole file. zarr reads shards (their index at the end) and fsspec reads zips by byte ranges, so
    such a server makes every read come back wrong. None too for a location that is not HTTP, or when the
    probe itself fails (then the original error stands).
    """
    match = _HTTP_URL.search(str(location))
    if match is None:
        return None
    url = match[1]
    if not url.lower().endswith(".zip"):
        url = url.rstrip("/") + "/zarr.json"
    request = urllib.request.Request(url, headers={"Range": "bytes=0-0"})
    try:
        with urllib.request.urlopen(request, timeout=_PROBE_TIMEOUT) as response:  # noqa: S310 - the user's URL
            status, length = response.status, len(response.read(2))
    except (OSError, ValueError, urllib.error.URLError):
        return None
    return url if status == 200 and length > 1 else None


def range_request_error(location: str, error: BaseException) -> BasinAtlasError | None:
    """The one line naming the cause when ``error`` comes from an HTTP server that ignores range requests, else None."""
    url = ignores_range_requests(location)
    if url is None:
        return None
    return BasinAtlasError(
        f"store={location!r}: the HTTP server ignores byte-range requests (it answered 'Range: bytes=0-0' for "
        f"{url} with the whole file), so zarr's ranged reads of shards and zips come back wrong "
        f"({type(error).__name__}: {str(error)[:120]}); host the publication on a server that honours range requests "
        "(nginx, Apache, an object store such as S3; `python -m http.server` does not), or download it and open "
        "the local copy")


def damaged_store_error(location: str, error: BaseException, what: str = "the store") -> BasinAtlasError | None:
    """The one-line error for a damaged store (unreadable metadata, an undecodable chunk), or None if it is not damage.

    Metadata is judged by parsing every ``zarr.json`` of a local store (only on this error path):
    an edited field makes zarr fail with a TypeError or KeyError that does not say which file. Over HTTP, a
    server that ignores range requests (:func:`range_request_error`) is named as the cause before any damage.
    """
    # Only errors a whole file in place of a byte range produces: a checksum or codec failure, fsspec's own notice.
    if _HTTP_URL.search(str(location)) and (_is_decode_error(error) or "range" in str(error).lower()
                                            or "checksum" in str(error).lower()):
        ranged = range_request_error(str(location), error)
        if ranged is not None:
            return ranged
    broken = broken_metadata_file(location) if not isinstance(error, (MemoryError, RecursionError)) else None
    if broken is not None or isinstance(error, json.JSONDecodeError) or _is_metadata_error(error):
        advice = METADATA_ADVICE.format(store=location)
        where = repr(broken) if broken else "a zarr.json metadata file"
        return BasinAtlasError(f"store={location!r}: {where} is not valid zarr metadata ({type(error).__name__}: "
                               f"{error}) while reading {what}; the store is damaged: {advice}")
    if _is_decode_error(error):
        advice = DAMAGE_ADVICE.format(store=location)
        return BasinAtlasError(f"store={location!r}: {what} cannot be decoded ({type(error).__name__}: {error}); "
                               f"a chunk file is damaged or its metadata was edited: {advice}")
    return None


def check_label_dtype(dtype, location):
    """Refuse a ``label`` whose stored data type is not the schema's int8 (its metadata was edited)."""
    import numpy

    if numpy.dtype(dtype) != numpy.int8:
        raise BasinAtlasError(
            f"store={location!r}: 'label' has data type {numpy.dtype(dtype)} in its metadata (label/zarr.json); "
            f"an atlas stores int8 labels, so the metadata was edited or damaged: {METADATA_ADVICE.format(store=location)}"
        )


def decoded_or_named(location: str, name: str, dims, positions, what: str, read):
    """``read()`` of part of variable ``name``; on damage, one line naming the chunk (local stores) or the variable.

    ``positions`` maps dims to the integer position read along them; other dims are read whole.
    """
    try:
        return read()
    except Exception as error:  # noqa: BLE001 - translated only where it is damage
        general = damaged_store_error(location, error, what)
        if general is None:
            raise
        named = None
        if not is_url(location):
            import zarr

            try:  # naming the chunk is a courtesy: a publication's folder is no zarr group itself
                with ignoring_build_files():
                    array = zarr.open_array(location, path=name, mode="r")
                    region = tuple(slice(positions[d], positions[d] + 1) if d in positions
                                   else slice(0, array.shape[i]) for i, d in enumerate(dims))
                    named = chunk_error(location, array, name, region, what)
            except Exception:  # noqa: BLE001 - the general message stands
                named = None
        raise (named or general) from None


def chunk_error(location: str, array, name: str, region, what: str) -> BasinAtlasError | None:
    """Name the first chunk of ``region`` of zarr ``array`` (called ``name`` in the store) that fails to decode."""
    chunks = array.chunks
    starts = [range(r.start // c, -(-r.stop // c)) for r, c in zip(region, chunks)]
    for block in itertools.product(*starts):
        block_region = tuple(slice(b * c, min((b + 1) * c, n)) for b, c, n in zip(block, chunks, array.shape))
        try:
            array[block_region]
        except Exception as error:  # noqa: BLE001 - only damage is reported
            if not _is_decode_error(error):
                return None
            key = f"{name}/c/" + "/".join(map(str, block))
            return BasinAtlasError(
                f"store={location!r}: the chunk {key!r} of {what} cannot be decoded ({type(error).__name__}: {error}); "
                f"it is damaged: {DAMAGE_ADVICE.format(store=location)}"
            )
    return None


def broken_metadata_file(location) -> str | None:
    """The first ``zarr.json`` of a store (the root's, then each array's) that zarr cannot parse, or None.

    ``location``: a local path, or a :class:`StoreLocation` (an object store's is read through
    its filesystem: one listing and one GET per array). A bare URL string is not read.
    """
    from zarr.core.group import GroupMetadata
    from zarr.core.metadata.v3 import ArrayV3Metadata

    if isinstance(location, StoreLocation) and location.remote:
        documents = _remote_metadata_texts(location)
        target = location.zarr_store(read_only=True)
    else:
        url = location.url if isinstance(location, StoreLocation) else location
        if is_url(url) or not Path(url).is_dir():
            return None
        root = Path(url)
        documents = [(str(path), path.parent == root, _read_or_none(path))
                     for path in [root / "zarr.json", *sorted(root.glob("*/zarr.json"))]]
        target = str(root)
    for name, is_root, text in documents:
        if text is None:
            continue
        try:
            document = json.loads(text)
            parser = GroupMetadata if is_root else ArrayV3Metadata
            if not isinstance(document, dict) or document.get("node_type") != ("group" if is_root else "array"):
                return name
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                parser.from_dict(dict(document))
        except Exception:  # noqa: BLE001 - any failure to parse is damage of this file
            return name
    try:  # the root's consolidated copy of every array's metadata is parsed only when a group opens
        import zarr

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            zarr.open_group(target, mode="r")
    except FileNotFoundError:
        pass
    except Exception:  # noqa: BLE001 - the root zarr.json is what failed to parse
        return documents[0][0]
    return None


def _read_or_none(path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except UnicodeDecodeError:
        return "\x00"  # not text: fails to parse, and is named


def _remote_metadata_texts(location: StoreLocation) -> list[tuple[str, bool, str | None]]:
    """(URL of each ``zarr.json``, is it the root's, its text or None) of an object store, root first."""
    filesystem, root = location.filesystem()
    root = root.rstrip("/")
    children = sorted(path.rsplit("/", 1)[-1] for path in filesystem.ls(root, detail=False, refresh=True)
                      if path.rstrip("/") != root)
    keys = [f"{root}/zarr.json", *(f"{root}/{child}/zarr.json" for child in children if "." not in child)]
    found = filesystem.cat(keys, on_error="omit")
    texts = []
    for key in keys:
        data = found.get(key)
        if data is None and key != keys[0]:
            continue  # not an array (a build file's prefix such as build-ledger/)
        try:
            text = None if data is None else data.decode("utf-8")
        except UnicodeDecodeError:
            text = "\x00"
        texts.append((f"{location.url}/{key[len(root) + 1:]}", key == keys[0], text))
    return texts


def _is_decode_error(error: BaseException) -> bool:
    """Whether ``error`` is what zarr raises for a chunk it cannot decode (a codec failure, a wrong size)."""
    text = str(error).lower()
    if isinstance(error, RuntimeError):
        return any(word in text for word in ("decompress", "zstd", "blosc", "codec", "corrupt"))
    if isinstance(error, ValueError):
        return any(word in text for word in ("reshape", "buffer size", "decompress", "corrupt", "truncated", "codec"))
    return False


def _is_metadata_error(error: BaseException) -> bool:
    import zarr.errors

    return isinstance(error, getattr(zarr.errors, "MetadataValidationError", ()))


#: The read copy's folder name inside a publication directory (``basin-atlas publish``).
PUBLICATION_ZARR_NAME = "atlas.zarr"
#: A publication directory's checksum manifest (``sha256sum -c`` lines for every other file).
MANIFEST_NAME = "MANIFEST.sha256"


def is_publication_location(location, storage_options: dict | None = None) -> bool:
    """Whether ``location`` (a path, URL or :class:`StoreLocation`) is a publication directory.

    A publication directory (``basin-atlas publish``) has no root ``zarr.json`` and holds a
    :data:`MANIFEST_NAME` or an ``atlas.zarr/zarr.json``: a build store has its ``zarr.json`` at
    the root, a publication keeps its zarr copy one level down. False where the location cannot
    be read.
    """
    try:
        filesystem, root = StoreLocation.of(location, storage_options).filesystem()
        if filesystem.exists(f"{root}/zarr.json"):
            return False
        return (filesystem.exists(f"{root}/{MANIFEST_NAME}")
                or filesystem.exists(f"{root}/{PUBLICATION_ZARR_NAME}/zarr.json"))
    except (BasinAtlasError, OSError):
        return False


def reader_store(location: str):
    """What ``xarray.open_zarr`` should read for ``location``: a zarr ``ZipStore`` for a local ``.zip``
    file, the ``atlas.zarr`` inside a local publication directory (:func:`is_publication_location`),
    else ``location``.
    """
    if not is_url(location):
        if os.path.isfile(location) and location.lower().endswith(".zip"):
            import zarr.storage

            return zarr.storage.ZipStore(location, mode="r")
        if is_publication_location(location):
            return os.path.join(location, PUBLICATION_ZARR_NAME)
    return location


#: Seconds an object-store request may wait for a connection or a read, and how many times botocore
#: tries it, unless the user's storage options say otherwise: an unreachable endpoint must fail in
#: seconds with one clear line, never hang in a retry loop.
S3_CONNECT_TIMEOUT = 5
S3_READ_TIMEOUT = 60
S3_MAX_ATTEMPTS = 3
#: (url, storage options) -> :meth:`StoreLocation.object_store` (None: s3fs), one client per process.
_OBJECT_STORES: dict = {}


def parse_storage_options(pairs) -> dict:
    """``["key=value", ...]`` (the CLI's ``--storage-option``) as fsspec keyword arguments.

    A value that reads as JSON (``true``, ``3``, ``{"region_name": "eu-west-1"}``) is taken as
    that; any other value is a string.
    """
    options = {}
    for pair in pairs or ():
        key, separator, value = str(pair).partition("=")
        if not separator or not key.strip():
            raise BasinAtlasError(f"--storage-option {pair!r} is not key=value (e.g. endpoint_url=http://host:9000)")
        try:
            options[key.strip()] = json.loads(value)
        except ValueError:
            options[key.strip()] = value
    return options


class StoreLocation:
    """Where a store lives, resolved once, picklable for workers: an absolute local path or an fsspec URL.

    ``storage_options`` (credentials, endpoint) travel with the location to the workers but never
    into the spec or its hash; ``repr`` shows their keys only.
    """

    __slots__ = ("url", "storage_options", "token")

    def __init__(self, url: str, storage_options: dict | None = None, token: str | None = None):
        self.url = url
        self.storage_options = dict(storage_options or {})
        #: Set by a build run (a fresh id each run): the store's array metadata is fixed while it
        #: runs, so processes may cache opened arrays under it (pipeline.chunks); None: no caching.
        self.token = token

    @classmethod
    def of(cls, store, storage_options: dict | None = None) -> StoreLocation:
        """``store`` (path, URL or location) resolved: a local path made absolute, ``file://`` made a path."""
        if isinstance(store, StoreLocation):
            return store if storage_options is None else cls(store.url, {**store.storage_options, **storage_options})
        text = os.fspath(store) if not isinstance(store, str) else store
        if text.startswith("file://"):
            text = text[len("file://"):]
        if is_url(text):
            if not text.split("://", 1)[1].strip("/"):  # "s3://" would become a local folder "s3:"
                raise BasinAtlasError(f"store={text!r} names no bucket or host; give e.g. s3://bucket/atlas.zarr")
            return cls(text.rstrip("/"), storage_options)
        return cls(os.path.abspath(os.path.expanduser(text)), storage_options)

    def __getstate__(self):
        return (self.url, self.storage_options, self.token)

    def __setstate__(self, state):
        self.url, self.storage_options, self.token = state

    def __eq__(self, other):
        return isinstance(other, StoreLocation) and (self.url, self.storage_options, self.token) == (
            other.url, other.storage_options, other.token)

    def with_token(self, token: str | None) -> StoreLocation:
        """This location with a build run's cache token (see :attr:`token`)."""
        return StoreLocation(self.url, self.storage_options, token)

    def __hash__(self):
        return hash(self.url)

    def __str__(self) -> str:
        return self.url

    def __fspath__(self) -> str:
        if self.remote:
            raise TypeError(f"store {self.url!r} is a URL, not a local path")
        return self.url

    def __repr__(self) -> str:
        return f"StoreLocation({self.url!r}, storage options {sorted(self.storage_options)})"

    @property
    def remote(self) -> bool:
        """Whether the store is a URL (object storage) rather than a local directory."""
        return is_url(self.url)

    @property
    def protocol(self) -> str | None:
        return self.url.split("://", 1)[0] if self.remote else None

    def fsspec_options(self) -> dict:
        """The storage options with this project's bounded timeouts and retries filled in for s3://."""
        options = dict(self.storage_options)
        if self.protocol in ("s3", "s3a"):
            config = dict(options.get("config_kwargs") or {})
            config.setdefault("connect_timeout", S3_CONNECT_TIMEOUT)
            config.setdefault("read_timeout", S3_READ_TIMEOUT)
            config.setdefault("retries", {"max_attempts": S3_MAX_ATTEMPTS, "mode": "standard"})
            options["config_kwargs"] = config
        return options

    def filesystem(self):
        """``(fsspec filesystem, root path)`` of the store (a local store gets fsspec's local filesystem)."""
        import fsspec

        if not self.remote:
            return fsspec.filesystem("file"), self.url
        try:
            return fsspec.core.url_to_fs(self.url, **self.fsspec_options())
        except (ImportError, ValueError) as error:
            raise store_error(self.url, error) from None

    def zarr_store(self, read_only: bool = False):
        """A zarr v3 store object for this location (``LocalStore`` or ``FsspecStore``)."""
        import zarr.storage

        if not self.remote:
            return zarr.storage.LocalStore(self.url, read_only=read_only)
        try:
            return zarr.storage.FsspecStore.from_url(self.url, storage_options=self.fsspec_options(),
                                                     read_only=read_only)
        except (ImportError, ValueError) as error:
            raise store_error(self.url, error) from None

    def object_store(self):
        """An ``obstore`` store of this ``s3://`` location for whole-object chunk I/O, or None (use :meth:`filesystem`).

        The build's tile, margin and template objects go through obstore's Rust client where it
        is installed: a fraction of s3fs's CPU per request (benchmarks/chunk_io.py), which the
        build's threads otherwise spend beside the kernels. Only storage options whose
        meaning is certain here are translated (key, secret, token, anon, endpoint_url, region,
        this project's timeouts and retries); any other option, an ``AWS_PROFILE`` (which
        obstore does not read), or AWS itself with no region given (s3fs finds a bucket's region,
        obstore does not) keeps s3fs for everything. obstore reads the standard AWS
        environment variables itself, ``AWS_ENDPOINT_URL`` included.
        """
        if self.protocol not in ("s3", "s3a"):
            return None
        cache_key = (self.url, repr(sorted(self.storage_options.items())))
        if cache_key in _OBJECT_STORES:
            return _OBJECT_STORES[cache_key]
        store = None
        try:
            import obstore.store
        except ImportError:
            obstore = None
        options = self.fsspec_options()
        client_kwargs = dict(options.get("client_kwargs") or {})
        config = dict(options.get("config_kwargs") or {})
        understood = (not set(options) - {"key", "secret", "token", "anon", "endpoint_url", "client_kwargs", "config_kwargs"}
                      and not set(client_kwargs) - {"endpoint_url", "region_name"}
                      and not set(config) - {"connect_timeout", "read_timeout", "retries"}
                      and not (os.environ.get("AWS_PROFILE") and not options.get("key")))
        if obstore is not None and understood:
            bucket, _, prefix = self.url.split("://", 1)[1].partition("/")
            endpoint = (options.get("endpoint_url") or client_kwargs.get("endpoint_url")
                        or os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL"))
            credentials = {name: options[key] for key, name in
                           (("key", "access_key_id"), ("secret", "secret_access_key"), ("token", "session_token"))
                           if options.get(key)}
            if options.get("anon"):
                credentials["skip_signature"] = True
            if endpoint:
                credentials["endpoint"] = endpoint
            attempts = int((config.get("retries") or {}).get("max_attempts", S3_MAX_ATTEMPTS))
            region = (client_kwargs.get("region_name") or os.environ.get("AWS_REGION")
                      or os.environ.get("AWS_DEFAULT_REGION"))
            if region is None and not endpoint:
                # AWS itself, region unknown: s3fs finds the bucket's region, obstore would not.
                _OBJECT_STORES[cache_key] = None
                return None
            try:
                store = obstore.store.S3Store(
                    bucket, prefix=prefix or None, region=region or "us-east-1",
                    client_options={"connect_timeout": f"{int(config.get('connect_timeout', S3_CONNECT_TIMEOUT))}s",
                                    "timeout": f"{int(config.get('read_timeout', S3_READ_TIMEOUT))}s",
                                    "allow_http": bool(endpoint and endpoint.startswith("http://"))},
                    retry_config={"max_retries": max(attempts - 1, 0),
                                  "backoff": {"init_backoff": timedelta(seconds=0.1), "max_backoff": timedelta(seconds=2),
                                              "base": 2.0},
                                  "retry_timeout": timedelta(seconds=3 * S3_READ_TIMEOUT)},
                    **credentials)
            except Exception:  # noqa: BLE001 - anything obstore cannot take keeps s3fs, which reports it clearly
                store = None
        _OBJECT_STORES[cache_key] = store
        return store

    def key(self, name: str) -> str:
        """The filesystem path of ``name`` inside the store (for :meth:`filesystem`)."""
        _, root = self.filesystem()
        return f"{root.rstrip('/')}/{name}"
