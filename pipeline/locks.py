"""The builder lock of a store: one builder at a time, for local and object stores.

Local directory store: an OS file lock (:class:`BuildLock`), released by the kernel when its
holder dies, so a builder killed with SIGKILL leaves no stale lock.

Object store (S3 and any fsspec URL): there is no OS lock. The lock is one object
:data:`.store.LOCK_NAME` (``build.lock``) created with a conditional PUT (:class:`ObjectLock`),
holding its owner (pid, host, a token) and a lease that a background thread renews with
``If-Match`` on the object's ETag. A second builder is refused, naming the holder and whether
its lease has run out; a dead builder's lock is taken over only explicitly (``break_lock`` /
``--break-lock``), itself with ``If-Match``, so two breakers cannot both win. A builder whose
lock was taken over finds out at its next renewal or ledger segment write (both conditional)
and stops with :class:`BuilderLockedError`; it never writes a ledger record after losing the
lock (:mod:`.ledger`).
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import socket
import threading
import time
import uuid
from pathlib import Path

from ..atlas.stores import StoreLocation
from ..kernels.errors import BasinAtlasError
from .store import LOCK_NAME

__all__ = ["LOCK_LEASE_SECONDS", "BuildLock", "BuilderLockedError", "ObjectLock", "builder_lock"]

#: Default lease of an object-store lock [s]; renewed every third of it. Override with the
#: environment variable BASIN_ATLAS_LOCK_LEASE_S (tests use a short one).
LOCK_LEASE_SECONDS = 60.0

logger = logging.getLogger(__name__)


class BuilderLockedError(BasinAtlasError):
    """Another builder holds the store's lock."""


class BuildLock:
    """An exclusive, non-blocking lock on the store's lock file, held for a whole build.

    ``filelock`` takes an OS lock (``flock`` on POSIX, ``msvcrt.locking`` on Windows) that the
    kernel releases when its holder dies, so a builder killed with SIGKILL leaves no stale lock.
    Who holds it (pid, host, start time) is written to a separate ``<lock>.owner`` file, only to
    explain a refusal: the lock file itself may be truncated by the next contender's open.
    (An OS lock is per host: run one driver per store, as a cluster build always does.)
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.owner_path = self.path.with_name(self.path.name + ".owner")
        import filelock  # the [build] extra; verify and the query layer never take the lock

        self._timeout = filelock.Timeout
        self._lock = filelock.FileLock(self.path, timeout=0)

    def acquire(self) -> BuildLock:
        try:
            self._lock.acquire()
        except self._timeout:
            try:
                holder = self.owner_path.read_text(encoding="utf-8").strip()
            except OSError:
                holder = ""
            raise BuilderLockedError(
                f"another builder is running on this store ({holder or 'unknown holder'}); wait for it to "
                f"finish, or stop it: its lock is {str(self.path)!r}"
            ) from None
        started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        self.owner_path.write_text(f"pid {os.getpid()} on host {socket.gethostname()}, started {started}\n",
                                   encoding="utf-8")
        return self

    def release(self) -> None:
        if self._lock.is_locked:
            self.owner_path.unlink(missing_ok=True)
            self._lock.release()

    def __enter__(self) -> BuildLock:
        return self.acquire()

    def __exit__(self, *exc_info) -> None:
        self.release()


def _now() -> float:
    return time.time()


def _iso(seconds: float) -> str:
    return datetime.datetime.fromtimestamp(seconds, datetime.UTC).isoformat(timespec="seconds")


class ObjectLock:
    """The builder lock of an object store: one :data:`.store.LOCK_NAME` object with an owner and a renewed lease.

    Args:
        location: the store.
        break_lock: take over a lock another builder holds (a dead builder's; see the module text).
        lease_seconds: how long the lock stays valid without renewal (default
            :data:`LOCK_LEASE_SECONDS`, or the environment variable ``BASIN_ATLAS_LOCK_LEASE_S``).
    """

    def __init__(self, location: StoreLocation, *, break_lock: bool = False, lease_seconds: float | None = None):
        self.location = StoreLocation.of(location)
        self.filesystem, root = self.location.filesystem()
        self.path = f"{root.rstrip('/')}/{LOCK_NAME}"
        self.break_lock = break_lock
        self.lease = float(lease_seconds or os.environ.get("BASIN_ATLAS_LOCK_LEASE_S") or LOCK_LEASE_SECONDS)
        self.token = uuid.uuid4().hex
        self.owner = f"pid {os.getpid()} on host {socket.gethostname()}"
        self.started = _now()
        self._etag: str | None = None
        self._lost: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._s3 = self.location.protocol in ("s3", "s3a")

    def _body(self) -> bytes:
        now = _now()
        return json.dumps({"owner": self.owner, "token": self.token, "started": _iso(self.started),
                           "renewed": _iso(now), "expires": now + self.lease, "lease_seconds": self.lease}).encode()

    def _put(self, body: bytes, *, if_match: str | None = None, create: bool = False) -> str | None:
        """One conditional PUT; returns the new ETag (S3) or None."""
        if self._s3:
            bucket, key = self.path.split("/", 1)
            condition = {"IfNoneMatch": "*"} if create else ({"IfMatch": if_match} if if_match else {})
            try:
                return self.filesystem.call_s3("put_object", Bucket=bucket, Key=key, Body=body, **condition)["ETag"]
            except FileExistsError:
                raise
            except OSError as error:
                if "pre-condition" in str(error).lower() or "precondition" in str(error).lower():
                    raise FileExistsError(str(error)) from None
                raise
        # Other fsspec backends: exclusive create where supported; renewals overwrite (weaker, documented).
        self.filesystem.pipe_file(self.path, body, **({"mode": "create"} if create else {}))
        return None

    def _holder(self) -> tuple[dict, str | None]:
        try:
            info = self.filesystem.info(self.path, refresh=True) if self._s3 else {}
            return json.loads(self.filesystem.cat_file(self.path)), info.get("ETag")
        except FileNotFoundError:
            return {}, None
        except ValueError:
            return {"owner": "an unreadable lock object"}, None

    def acquire(self) -> ObjectLock:
        try:
            self._etag = self._put(self._body(), create=True)
        except FileExistsError:
            holder, etag = self._holder()
            expires = float(holder.get("expires", 0))
            state = (f"its lease ran out at {_iso(expires)}, so it is probably dead" if expires < _now()
                     else f"its lease is live until {_iso(expires)}")
            who = f"{holder.get('owner', 'unknown holder')}, started {holder.get('started', '?')}"
            if not self.break_lock:
                raise BuilderLockedError(
                    f"another builder holds the lock of {self.location.url!r} ({who}; {state}); wait for it, or, "
                    "if that builder is dead, take the lock over with --break-lock"
                ) from None
            logger.warning("breaking the lock of %s held by %s (%s)", self.location.url, who, state)
            try:
                self._etag = self._put(self._body(), if_match=etag) if self._s3 else self._put(self._body())
            except FileExistsError:
                raise BuilderLockedError(f"the lock of {self.location.url!r} changed while breaking it: another "
                                         "builder took it first") from None
        self._thread = threading.Thread(target=self._renew_loop, name="basin-atlas-lock-lease", daemon=True)
        self._thread.start()
        return self

    def _renew_loop(self) -> None:
        while not self._stop.wait(self.lease / 3.0):
            try:
                if self._s3:
                    self._etag = self._put(self._body(), if_match=self._etag)
                else:
                    holder, _ = self._holder()
                    if holder.get("token") != self.token:
                        raise FileExistsError("token changed")
                    self._put(self._body())
            except FileExistsError:
                self._lost = f"the lock of {self.location.url!r} was taken over by another builder (--break-lock)"
                logger.error("%s; this builder stops", self._lost)
                return
            except Exception as error:  # noqa: BLE001 - a transient failure; the next renewal tries again
                logger.warning("could not renew the lock of %s: %s", self.location.url, error)

    @property
    def lost(self) -> str | None:
        """Why this builder lost its lock (another builder took it over), or None while it holds it."""
        return self._lost

    def check(self) -> None:
        """Raise :class:`BuilderLockedError` when this builder has lost its lock."""
        if self._lost:
            raise BuilderLockedError(f"{self._lost}; this builder stops without writing more")

    def release(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        if self._lost:
            return
        holder, _ = self._holder()
        if holder.get("token") == self.token:
            self.filesystem.rm_file(self.path)

    def __enter__(self) -> ObjectLock:
        return self.acquire()

    def __exit__(self, *exc_info) -> None:
        self.release()


def builder_lock(store, *, break_lock: bool = False, lease_seconds: float | None = None) -> BuildLock | ObjectLock:
    """The builder lock of ``store``: an OS file lock locally (never stale), a leased lock object remotely."""
    location = StoreLocation.of(store)
    if location.remote:
        return ObjectLock(location, break_lock=break_lock, lease_seconds=lease_seconds)
    return BuildLock(Path(location.url) / LOCK_NAME)
