"""The build ledger, written by the driver only, for local and object stores.

Local directory store: the ledger is one append-only JSON-lines file (:class:`Ledger`). Every
finished tile is one line, handed to the OS before the driver counts it, so a build killed at
any instant resumes from exactly the tiles that are in the ledger. A line cut short by the
kill is ignored; that tile is simply computed again (kernels are deterministic, so redoing it
is a harmless overwrite).

Object store (S3 and any fsspec URL): objects cannot be appended to. The ledger
(:class:`SegmentLedger`) is a prefix :data:`.store.LEDGER_PREFIX` (``build-ledger/``) of
immutable *segment* objects ``<seq>.jsonl``, each a batch of complete records, created with a
conditional PUT (``If-None-Match: *``). A PUT is atomic, so a reader never sees half a segment;
a killed driver loses at most the records it had not flushed yet (at most
:data:`SEGMENT_SECONDS` of finished tiles), which are simply computed again. Replay lists the
prefix and reads the segments in sequence order. A builder that resumes writes one
``checkpoint-<seq>.jsonl`` holding every record up to ``seq`` and then deletes those segments,
so replay stays a handful of GETs however often a build was resumed. A segment write checks the
builder's lock first (:mod:`.locks`); a builder whose lock was taken over writes nothing more.

Both ledgers answer the one :class:`BuildLedger` interface.

icechunk was considered: its transactions would give the same one-writer rule, but an atlas in
icechunk's format is no longer a plain zarr store that ``xarray.open_zarr(url)`` and the query
layer read, and its conflict model is per commit rather than per tile, so a killed builder would
lose everything since its last commit. Two conditional PUTs per flush keep the plain format.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..atlas.stores import StoreLocation
from ..kernels.errors import BasinAtlasError
from .locks import BuilderLockedError
from .store import LEDGER_NAME, LEDGER_PREFIX

if TYPE_CHECKING:
    from .locks import ObjectLock

__all__ = ["SEGMENT_RECORDS", "SEGMENT_SECONDS", "TILE_FSYNC_INTERVAL", "BuildLedger", "Ledger", "LedgerState",
           "SegmentLedger", "open_ledger"]

#: A segment is written when this many records are buffered, or this many seconds after the last one.
SEGMENT_RECORDS = 2000
SEGMENT_SECONDS = 2.0

logger = logging.getLogger(__name__)


class BuildLedger(Protocol):
    """The interface of a build ledger: :class:`Ledger` (a local file) and :class:`SegmentLedger` (object-store segments).

    Records are dicts with an ``event`` key: ``"template"`` (the store was initialized, with its
    ``spec_hash``), ``"tile"`` (``tile``, ``hash``, ``counts``, on object stores ``chunk_md5``),
    ``"invalid"`` (a ledgered tile that finalize found missing or altered; it is computed again)
    and ``"finalized"``. The queries below are answered from :meth:`records`; both ledgers
    inherit them.

    Attributes:
        lock: the builder lock whose loss stops this ledger's writes (an object store's
            :class:`.locks.ObjectLock`), or None where the OS lock cannot be lost (a local store).
    """

    lock: ObjectLock | None

    def records(self) -> list[dict[str, Any]]:
        """Every complete record, in order."""
        ...

    def append(self, record: dict[str, Any]) -> None:
        """Append one record (durable as each ledger's :meth:`append` says)."""
        ...

    def flush(self) -> None:
        """Make every appended record survive a kill of the builder."""
        ...

    def compact(self) -> None:
        """Fold the records so far into as few stored objects as the ledger allows."""
        ...

    def close(self) -> None:
        """Flush and release the ledger's handles."""
        ...

    def tiles(self) -> dict[str, dict[str, Any]]:
        """The currently valid tile records by tile id (a later ``invalid`` record cancels a tile)."""
        done: dict[str, dict[str, Any]] = {}
        for record in self.records():
            if record["event"] == "tile":
                done[record["tile"]] = record
            elif record["event"] == "invalid":
                done.pop(record["tile"], None)
        return done

    def state(self, plan) -> LedgerState:
        """Replay the ledger into a compact :class:`LedgerState` over ``plan`` (its template hash, tiles, finalized)."""
        return LedgerState.replay(plan, self.records())


#: Longest time [s] between fsyncs of a local ledger's tile records (see :meth:`Ledger.append`).
TILE_FSYNC_INTERVAL = 1.0


class Ledger(BuildLedger):
    """The ledger of a local store: an append-only JSON-lines file of build events (see :class:`BuildLedger`)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.lock = None  # a local store's OS lock dies only with its holder: nothing to check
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

    def append(self, record: dict[str, Any]) -> None:
        """Append one record: flushed to the OS before returning, fsynced as :data:`TILE_FSYNC_INTERVAL` says.

        A flushed record survives a SIGKILL of the builder (it is in the kernel's page cache). For
        power loss, every record but a tile's is fsynced at once, and tile records at most
        :data:`TILE_FSYNC_INTERVAL` seconds apart (and on close): a lost tile record only means the
        tile is computed again on resume, and its chunks were never fsynced either (finalize
        re-hashes every tile). An fsync per tile would put a disk round trip on the driver's thread
        for every tile.
        """
        if self._handle is None:
            self._handle = open(self.path, "a", encoding="utf-8")
            self._repair_torn_tail()
            self._synced = float("-inf")
        self._handle.write(json.dumps(record, sort_keys=True) + "\n")
        self._handle.flush()
        now = time.monotonic()
        if record.get("event") != "tile" or now - self._synced >= TILE_FSYNC_INTERVAL:
            os.fsync(self._handle.fileno())
            self._synced = now

    def _repair_torn_tail(self) -> None:
        # A killed writer may have left a line without its newline; end it so the next record
        # starts on its own line (the torn line stays unparseable and is then skipped).
        size = self.path.stat().st_size
        if size:
            with open(self.path, "rb") as handle:
                handle.seek(size - 1)
                if handle.read(1) != b"\n":
                    self._handle.write("\n")

    def flush(self) -> None:
        """Nothing to do: :meth:`append` hands every record to the OS at once (it survives a kill of the builder)."""

    def compact(self) -> None:
        """Nothing to do: a local ledger is one file however often the build was resumed."""

    def close(self) -> None:
        """Fsync and close the file."""
        if self._handle is not None:
            try:
                os.fsync(self._handle.fileno())
            finally:
                self._handle.close()
                self._handle = None


class LedgerState:
    """The ledger replayed into fixed-size arrays over the plan: memory flat in the number of finished tiles.

    Per planned tile (in plan order): whether it is done, its 32-byte digest and its 12 label
    counts, and on object stores its chunks' MD5s: 169 bytes a tile, allocated once for the plan
    (about 17 MB at 10^5 tiles), however many tiles are finished or how often they were recorded.
    """

    def __init__(self, plan):
        self.plan = plan
        self.grid = tuple(-(-int(size) // int(chunk)) for size, chunk in zip(plan.shape, plan.chunks))
        strides, stride = [], 1
        for extent in reversed(self.grid):
            strides.append(stride)
            stride *= extent
        self._strides = tuple(reversed(strides))
        n = len(plan.tiles)
        self.done = np.zeros(n, dtype=bool)
        self.hashes = np.zeros((n, 32), dtype=np.uint8)
        # Counts of label codes -1..10, or up to the highest orbit code of an [excitation] atlas (MODEL.md 10).
        width = max(12, max((code for _, code in getattr(plan, "orbits", ())), default=0) + 2)
        self.counts = np.zeros((n, width), dtype=np.int64)
        #: An object-store tile's chunk MD5s (label, steps) as its writer recorded them, for the
        #: ETag check at finalize (pipeline.finalize); zero where none was recorded.
        self.chunk_md5 = np.zeros((n, 2, 16), dtype=np.uint8)
        self.template_hash: str | None = None
        self.finalized = False

    @classmethod
    def replay(cls, plan, records) -> LedgerState:
        state = cls(plan)
        for record in records:
            state.add(record)
        return state

    def index(self, tile_id: str) -> int | None:
        """The plan position of ``tile_id``, or None when it is not a tile of this plan."""
        parts = tile_id.split(".")
        if len(parts) != len(self.grid):
            return None
        index = 0
        for part, extent, stride in zip(parts, self.grid, self._strides):
            coordinate = int(part)
            if not 0 <= coordinate < extent:
                return None
            index += coordinate * stride
        return index

    def add(self, record: dict[str, Any]) -> None:
        event = record["event"]
        if event == "tile":
            index = self.index(record["tile"])
            if index is not None:
                self.done[index] = True
                self.hashes[index] = np.frombuffer(bytes.fromhex(record["hash"]), dtype=np.uint8)
                self.counts[index, :len(record["counts"])] = record["counts"]
                md5 = record.get("chunk_md5")
                self.chunk_md5[index] = 0
                if isinstance(md5, dict) and all(isinstance(md5.get(name), str) for name in ("label", "steps")):
                    try:
                        self.chunk_md5[index] = [np.frombuffer(bytes.fromhex(md5[name]), dtype=np.uint8)
                                                 for name in ("label", "steps")]
                    except ValueError:  # not 16 hex bytes: no check by ETag, the chunk is read instead
                        self.chunk_md5[index] = 0
        elif event == "invalid":
            index = self.index(record["tile"])
            if index is not None:
                self.done[index] = False
        elif event == "template":
            self.template_hash = self.template_hash or record["spec_hash"]
        elif event == "finalized":
            self.finalized = True

    def hash_of(self, tile_id: str) -> str | None:
        index = self.index(tile_id)
        return self.hashes[index].tobytes().hex() if index is not None and self.done[index] else None

    def chunk_md5_of(self, tile_id: str) -> tuple[str, str] | None:
        """The recorded (label, steps) chunk MD5s of a done tile, or None."""
        index = self.index(tile_id)
        if index is None or not self.done[index] or not self.chunk_md5[index].any():
            return None
        return tuple(self.chunk_md5[index, k].tobytes().hex() for k in range(2))

    @property
    def done_count(self) -> int:
        return int(self.done.sum())

    def pending(self) -> list:
        """The planned tiles not done, in plan order."""
        tiles = self.plan.tiles
        return [tiles[i] for i in np.flatnonzero(~self.done)]

    def total_counts(self) -> np.ndarray:
        return self.counts[self.done].sum(axis=0)

    def tile_hashes(self) -> dict[str, str]:
        """Tile id -> digest (hex) of every done tile, sorted by id (the manifest's ``tiles``)."""
        tiles = self.plan.tiles
        return dict(sorted((tiles[i].tile_id, self.hashes[i].tobytes().hex()) for i in np.flatnonzero(self.done)))


class SegmentLedger(BuildLedger):
    """The ledger of an object store: immutable segment objects under :data:`.store.LEDGER_PREFIX` (see the module text)."""

    def __init__(self, location: StoreLocation, prefix: str = LEDGER_PREFIX):
        self.location = StoreLocation.of(location)
        self.filesystem, root = self.location.filesystem()
        self.prefix = f"{root.rstrip('/')}/{prefix}"
        self._buffer: list[str] = []
        self._last_flush = 0.0
        self._next_seq: int | None = None
        self.lock: ObjectLock | None = None

    def object_names(self) -> list[str]:
        """The names of the ledger's segment and checkpoint objects, sorted."""
        try:
            names = self.filesystem.ls(self.prefix, detail=False, refresh=True)
        except FileNotFoundError:
            return []
        return sorted(name.rsplit("/", 1)[-1] for name in names if name.endswith(".jsonl"))

    @staticmethod
    def _seq(name: str) -> int:
        return int(name.removeprefix("checkpoint-").removesuffix(".jsonl"))

    def _plan_reading(self) -> tuple[list[str], int]:
        """The objects to read (the newest checkpoint, then later segments, in order) and the last seq."""
        names = self.object_names()
        checkpoints = [name for name in names if name.startswith("checkpoint-")]
        base = max((self._seq(name) for name in checkpoints), default=-1)
        segments = sorted((name for name in names if not name.startswith("checkpoint-") and self._seq(name) > base),
                          key=self._seq)
        last = max([base, *(self._seq(name) for name in segments)])
        return ([f"checkpoint-{base:09d}.jsonl"] if base >= 0 else []) + segments, last

    def records(self) -> list[dict[str, Any]]:
        """Every record, in order (segments are whole objects: there is no torn record to skip)."""
        names, last = self._plan_reading()
        if self._next_seq is None:
            self._next_seq = last + 1
        if not names:
            return []
        paths = [f"{self.prefix}/{name}" for name in names]
        contents = self.filesystem.cat(paths) if len(paths) > 1 else {paths[0]: self.filesystem.cat_file(paths[0])}
        records = []
        for path in paths:
            lines = contents[path].decode("utf-8").splitlines()
            try:  # one parse per object (a segment is whole: PUTs are atomic)
                records += json.loads("[" + ",".join(lines) + "]")
            except ValueError:
                for number, line in enumerate(lines, start=1):
                    try:
                        json.loads(line)
                    except ValueError:
                        raise BasinAtlasError(f"ledger object {path!r} line {number} is corrupt: {line[:80]!r}") from None
                raise
        return records

    def append(self, record: dict[str, Any]) -> None:
        """Buffer one record; write a segment when enough are buffered, time has passed, or it is not a tile."""
        self._buffer.append(json.dumps(record, sort_keys=True))
        if (record["event"] != "tile" or len(self._buffer) >= SEGMENT_RECORDS
                or time.monotonic() - self._last_flush >= SEGMENT_SECONDS):
            self.flush()

    def flush(self) -> None:
        """Write the buffered records as the next segment (conditional create: a second writer is refused)."""
        if not self._buffer:
            return
        if self.lock is not None:
            self.lock.check()
        if self._next_seq is None:
            self._next_seq = self._plan_reading()[1] + 1
        name = f"{self.prefix}/{self._next_seq:09d}.jsonl"
        body = ("\n".join(self._buffer) + "\n").encode("utf-8")
        _create_object(self.filesystem, name, body, what="ledger segment")
        self._next_seq += 1
        self._buffer.clear()
        self._last_flush = time.monotonic()

    def compact(self) -> None:
        """Fold every record so far into one checkpoint object, then delete the segments it covers."""
        names, last = self._plan_reading()
        if len(names) <= 1:
            return
        records = self.records()
        body = "".join(json.dumps(record, sort_keys=True) + "\n" for record in records).encode("utf-8")
        _create_object(self.filesystem, f"{self.prefix}/checkpoint-{last:09d}.jsonl", body, what="ledger checkpoint")
        self.filesystem.rm([f"{self.prefix}/{name}" for name in names])
        self._next_seq = last + 1
        logger.info("compacted %d ledger objects into checkpoint %d", len(names), last)

    def close(self) -> None:
        """Write the buffered records."""
        self.flush()


def _create_object(filesystem, path: str, body: bytes, *, what: str) -> None:
    """PUT ``body`` at ``path`` only if nothing is there (If-None-Match: *); another writer's object is an error."""
    try:
        filesystem.pipe_file(path, body, mode="create")
    except FileExistsError:
        raise BuilderLockedError(
            f"{what} {path!r} was written by another builder: this builder's lock was taken over (--break-lock); "
            "it stops without writing more"
        ) from None


def open_ledger(store) -> BuildLedger:
    """The ledger of ``store``: the JSON-lines file of a local store, the segment prefix of an object store."""
    location = StoreLocation.of(store)
    if location.remote:
        return SegmentLedger(location)
    return Ledger(Path(location.url) / LEDGER_NAME)


