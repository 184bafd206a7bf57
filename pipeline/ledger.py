"""The build ledger (append-only JSON lines, written by the driver only) and the builder lock.

Every finished tile is one line, flushed and fsynced before the driver counts it, so a build
killed at any instant resumes from exactly the tiles that are on disk in the ledger. A line cut
short by the kill is ignored; that tile is simply computed again (kernels are deterministic, so
redoing it is a harmless overwrite).
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import socket
from pathlib import Path
from typing import Any

from ..kernels.errors import BasinAtlasError

__all__ = ["BuildLock", "BuilderLockedError", "Ledger"]

logger = logging.getLogger(__name__)


class BuilderLockedError(BasinAtlasError):
    """Another builder holds the store's lock."""


class Ledger:
    """An append-only JSON-lines file of build events.

    Records are dicts with an ``event`` key: ``"template"`` (the store was initialized, with its
    ``spec_hash``), ``"tile"`` (``tile``, ``hash``, ``counts``), ``"invalid"`` (a ledgered tile that
    finalize found missing or altered; it is computed again) and ``"finalized"``.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._handle = None

    def records(self) -> list[dict[str, Any]]:
        """Every complete record, in order; a torn last line (from a kill) is skipped with a warning."""
        if not self.path.exists():
            return []
        records = []
        lines = self.path.read_text(encoding="utf-8").splitlines(keepends=True)
        for number, line in enumerate(lines, start=1):
            try:
                if not line.endswith("\n"):
                    raise ValueError("no line end")
                records.append(json.loads(line))
            except ValueError:
                if number == len(lines):
                    logger.warning("ignoring a torn last ledger line (the previous builder was killed while writing it)")
                    continue
                raise BasinAtlasError(f"ledger {str(self.path)!r} line {number} is corrupt: {line[:80]!r}") from None
        return records

    def tiles(self) -> dict[str, dict[str, Any]]:
        """The currently valid tile records by tile id (a later ``invalid`` record cancels a tile)."""
        done: dict[str, dict[str, Any]] = {}
        for record in self.records():
            if record["event"] == "tile":
                done[record["tile"]] = record
            elif record["event"] == "invalid":
                done.pop(record["tile"], None)
        return done

    def template_hash(self) -> str | None:
        """The spec hash of the ``template`` record, or ``None`` if the template was never completed."""
        return next((r["spec_hash"] for r in self.records() if r["event"] == "template"), None)

    def append(self, record: dict[str, Any]) -> None:
        """Append one record and make it durable (flush + fsync) before returning."""
        if self._handle is None:
            self._handle = open(self.path, "a", encoding="utf-8")
            self._repair_torn_tail()
        self._handle.write(json.dumps(record, sort_keys=True) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def _repair_torn_tail(self) -> None:
        # A killed writer may have left a line without its newline; end it so the next record
        # starts on its own line (the torn line stays unparseable and is then skipped).
        size = self.path.stat().st_size
        if size:
            with open(self.path, "rb") as handle:
                handle.seek(size - 1)
                if handle.read(1) != b"\n":
                    self._handle.write("\n")

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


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
