"""Errors translated at the command line's boundary: one line that names the path or URL and says what to do.

The library raises :class:`basin_atlas.BasinAtlasError` for bad input it recognises. What it does
not own arrives as a foreign exception: an ``OSError`` from the file system (no space, a name too
long, no permission, a file where a folder should be), an fsspec / botocore / aiohttp error from an
object store or an HTTP server (no credentials, an unreachable endpoint, a bad bucket name), a
decoding error (a spec that is not UTF-8), a zarr or JSON error from damaged data. :func:`translate`
maps each of them, found anywhere in the exception's cause chain, to one message and an exit code:

==========  =========================================================================
exit code   meaning
==========  =========================================================================
0           success
1           bad input or environment: one ``Error:`` line says what and what to do
2           a usage error found by click (unknown option, missing argument); click prints usage
3           an internal error (a bug): one ``Internal error:`` line; ``--log-level debug`` shows the traceback
130         interrupted (Ctrl-C); finished tiles are kept
==========  =========================================================================

The types are recognised by their module and name, so that this module imports none of
botocore, aiohttp, fsspec or zarr (``basin-atlas --help`` stays fast).
"""

from __future__ import annotations

import errno
import json
import tomllib

from ..kernels.errors import BasinAtlasError

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_USAGE", "translate"]

EXIT_BAD_INPUT = 1
#: click's own exit code for usage errors (it is kept for them alone).
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

#: errno -> (what happened, what to do), for an OSError on ``{path}``.
_OS_ERRORS = {
    errno.ENOSPC: ("no space is left on the device holding {path}", "free space there or write somewhere else"),
    errno.EDQUOT: ("the disk quota is exceeded writing {path}", "free space or write somewhere else"),
    errno.ENAMETOOLONG: ("the file name {path} is too long for the file system", "give a shorter name"),
    errno.EACCES: ("permission denied for {path}", "give a path you may write (or read)"),
    errno.EPERM: ("the operation is not permitted on {path}", "give another path"),
    errno.EROFS: ("{path} is on a read-only file system", "write somewhere else"),
    errno.ENOTDIR: ("a part of the path {path} is a file, not a folder", "give a path whose folders exist"),
    errno.EISDIR: ("{path} is a folder", "give a file path"),
    errno.EEXIST: ("{path} exists (a file where a folder should be created, or the reverse)",
                   "give a new path or remove what is there"),
    errno.ENOENT: ("no such file or folder: {path}", "check the path"),
    errno.EIO: ("an input/output error on {path}", "check the device; the file may be damaged"),
    errno.EMFILE: ("too many open files while opening {path}", "raise the open-file limit (ulimit -n)"),
    errno.ETXTBSY: ("{path} is busy", "close the program that holds it"),
}


def _chain(error: BaseException):
    """``error`` and its causes / contexts, outermost first (at most 12, no repeats)."""
    seen = []
    while error is not None and error not in seen and len(seen) < 12:
        seen.append(error)
        error = error.__cause__ or error.__context__
    return seen


def _module(error: BaseException) -> str:
    return type(error).__module__ or ""


def _names(error: BaseException) -> set[str]:
    return {cls.__name__ for cls in type(error).__mro__}


def _where(arguments: list[str], remote: bool) -> str:
    """The URL (or path) arguments of the command, for an error that does not name its target."""
    urls = [arg for arg in arguments if "://" in arg]
    if remote and urls:
        return " for " + ", ".join(repr(url) for url in urls)
    return ""


def _os_error(error: OSError, arguments: list[str]) -> str:
    path = error.filename if error.filename is not None else None
    if isinstance(path, bytes):
        path = path.decode(errors="replace")
    shown = repr(path if len(str(path)) <= 120 else f"{str(path)[:60]}...{str(path)[-40:]}") if path else "a file"
    if error.errno in _OS_ERRORS:
        what, advice = _OS_ERRORS[error.errno]
        return f"{what.format(path=shown)}; {advice}"
    if isinstance(error, TimeoutError):
        return f"timed out{_where(arguments, True)} ({error}); check the address and that the server runs"
    if isinstance(error, ConnectionError):
        return f"could not connect{_where(arguments, True)} ({error}); check the address and that the server runs"
    return f"{error.strerror or error} ({shown}); check the path and the device"


def _object_store_error(error: BaseException, arguments: list[str]) -> str | None:
    module, names = _module(error), _names(error)
    where = _where(arguments, True)
    if module.startswith(("botocore", "aiobotocore", "s3fs", "boto3")):
        if "NoCredentialsError" in names or "PartialCredentialsError" in names:
            return (f"no object-store credentials{where}: set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY (and "
                    "AWS_ENDPOINT_URL for a non-AWS endpoint), or pass --storage-option anon=true for a public bucket")
        if "EndpointConnectionError" in names or "ConnectTimeoutError" in names or "ConnectionError" in names:
            return (f"cannot reach the object-store endpoint{where} ({error}); check AWS_ENDPOINT_URL or "
                    "--storage-option endpoint_url=... and the network")
        if "ParamValidationError" in names:
            return f"the object-store request is invalid{where} ({error}); check the bucket name in the URL"
        if "ClientError" in names:
            response = getattr(error, "response", {}) or {}
            code = (response.get("Error") or {}).get("Code", "")
            return f"the object store refused the request{where}: {code or error}; check the bucket, key and credentials"
        return f"object-store error{where}: {type(error).__name__}: {error}"
    if module.startswith("aiohttp"):
        if "ClientResponseError" in names:
            return (f"the HTTP server answered {getattr(error, 'status', '?')} {getattr(error, 'message', '')}"
                    f"{where}; check the URL")
        if "ClientConnectorError" in names or "ServerTimeoutError" in names or "ClientOSError" in names:
            return f"cannot connect to the HTTP server{where} ({error}); check the URL and that the server runs"
        return f"HTTP error{where}: {type(error).__name__}: {error}; check the URL"
    if module.startswith("fsspec") or "FSTimeoutError" in names:
        return f"file-system error{where}: {type(error).__name__}: {error}; check the URL and --storage-option"
    return None


def _damage_error(error: BaseException, arguments: list[str]) -> str | None:
    module = _module(error)
    if module.startswith(("zarr", "numcodecs", "crc32c")) or isinstance(error, json.JSONDecodeError):
        stores = [arg for arg in arguments if not arg.startswith("-")]
        target = f" in {stores[0]!r}" if stores else ""
        return (f"damaged or unreadable zarr data{target} ({type(error).__name__}: {error}); run `basin-atlas verify` "
                "on the store to list the damaged parts, then rebuild or re-publish it from an intact source")
    return None


def translate(error: BaseException, arguments: list[str] | None = None) -> tuple[str, int]:
    """``(message, exit code)`` for an exception that reached the command line.

    ``arguments`` are the command's raw arguments: an error that does not name its path or URL is
    reported with the URL arguments. A BasinAtlasError keeps its message. An exception none of the
    rules knows is an internal error (:data:`EXIT_INTERNAL`).
    """
    arguments = [str(arg) for arg in (arguments or [])]
    chain = _chain(error)
    if isinstance(error, BasinAtlasError):
        return str(error), EXIT_BAD_INPUT
    for link in chain:
        message = _object_store_error(link, arguments)
        if message is not None:
            return message, EXIT_BAD_INPUT
    for link in chain:
        if isinstance(link, UnicodeDecodeError):
            return (f"a file{_where(arguments, False)} is not UTF-8 text (byte {link.start}: "
                    f"{link.object[link.start:link.start + 1]!r}); save it as UTF-8", EXIT_BAD_INPUT)
        if isinstance(link, tomllib.TOMLDecodeError):
            return f"a spec is not valid TOML: {link}", EXIT_BAD_INPUT
        if isinstance(link, OSError):
            return _os_error(link, arguments), EXIT_BAD_INPUT
        if isinstance(link, MemoryError):
            return ("out of memory; lower the sizes in the spec or the options (see docs/reference/errors.md)",
                    EXIT_BAD_INPUT)
        message = _damage_error(link, arguments)
        if message is not None:
            return message, EXIT_BAD_INPUT
        if isinstance(link, ValueError) and "null byte" in str(link):  # click's Path type passes it on
            return "a path argument contains a NUL byte ('\\x00'); no file name can hold one", EXIT_BAD_INPUT
        if isinstance(link, BasinAtlasError):
            return str(link), EXIT_BAD_INPUT
    return (f"{type(error).__name__}: {error} (rerun with --log-level debug for the traceback)", EXIT_INTERNAL)
