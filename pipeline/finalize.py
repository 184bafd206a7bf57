"""Compute the pending tiles and finalize: every tile checked, every margin derived, the manifest, consolidation.

:func:`compute_and_finalize` is the second half of a build, under its lock:

1. the pending tiles run longest first in one bounded window (:func:`.schedule.run_tasks`) with
   the checks that follow them: each row of tiles (same slice and x block) is re-hashed from the
   store as soon as its last tile is ledgered, and each slice's derived ``margin`` computed as
   soon as its tiles are, so the checks run beside the last tiles instead of after them;
2. the chunk keys (an object store: their ETags) are listed against the plan; a tile missing or
   altered is invalidated in the ledger and computed once more, with its row's re-hash and its
   slice's margin;
3. the tile-hash manifest (:func:`write_tile_hashes`) and the ``finalized`` ledger record are
   written, and the metadata consolidated last: a reader sees a complete atlas or no
   consolidated metadata.
"""

from __future__ import annotations

import collections
import json
import logging
from dataclasses import dataclass, field
from typing import Any

from ..atlas.progress import tqdm_class
from ..kernels import kernels_fingerprint
from . import store as atlas_store
from . import tasks
from .chunks import TILE_VARIABLES
from .costs import longest_first, tile_inputs
from .errors import IncompleteAtlasError
from .ledger import LedgerState
from .metadata import add_margin_array, consolidate
from .objects import write_store_file
from .plan import GridSlice, Tile
from .run import BuildRun
from .schedule import MARGIN, REHASH, TILE, TaskQueue, prefetched_simulate, run_tasks

__all__ = ["Computed", "Digests", "NoProgressBar", "check_tiles_and_margin", "compute_and_finalize",
           "meaning_attributes", "progress_bar", "write_tile_hashes"]

logger = logging.getLogger(__name__)

@dataclass
class Digests:
    """The digests finalize collects: tile id -> digest as decoded from the store, and "orbit/slice id" -> margin digest."""

    tiles: dict[str, str] = field(default_factory=dict)
    margin: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Computed:
    """What :func:`compute_and_finalize` computed.

    Attributes:
        computed: tile computations run (a tile recomputed after a failed check counts twice).
        redone: tiles the ledger had as done when the run began that finalize found missing or
            altered and computed again: they were not resumed.
    """

    computed: int
    redone: int


def compute_and_finalize(run: BuildRun) -> Computed:
    """Compute ``run``'s pending tiles, check every tile, derive the margin, write the manifest, consolidate.

    Returns:
        the tile computations run and the ledgered tiles redone (:class:`Computed`).

    Raises:
        IncompleteAtlasError: tiles stayed missing or altered after being recomputed.
    """
    if not run.created:  # a store started by an older version may lack the (empty) margin array
        add_margin_array(run.location, run.plan)
    digests = Digests()
    computed = _compute_and_check(run, digests)
    tile_hashes = run.state.tile_hashes()
    write_tile_hashes(run.location, run.spec.spec_hash, tile_hashes, dict(sorted(digests.margin.items())),
                      meaning=meaning_attributes(run.spec))
    run.ledger.append({"event": "finalized", "tiles": len(tile_hashes), "margin": True})
    # Last: readers see a complete atlas or no consolidated metadata.
    consolidate(run.location, history=f"finalized: {len(tile_hashes)} tiles verified, margin derived",
                members=run.members)
    return computed


def meaning_attributes(spec) -> dict:
    """The root attributes that change what the labels mean, as this build wrote them.

    Recorded in the tile-hash manifest beside the digests, so that verify names an edited
    ``kernels_fingerprint``, ``classification``, ``spec_hash`` or ``design_restitution``
    (the tile digests cannot see an attribute). Taken from the spec and the running kernels,
    never read back from the store: a resume refuses a store of other kernels, so they agree.
    """
    meaning = {"spec_hash": spec.spec_hash, "classification": spec.settings.classification,
               "kernels_fingerprint": kernels_fingerprint()}
    design = spec.parameters.design_restitution
    meaning["design_restitution"] = None if design is None else float(design)  # None: the attribute is absent
    return meaning


def write_tile_hashes(store, spec_hash: str, tiles: dict[str, str], margin: dict[str, str], *,
                      meaning: dict | None = None) -> None:
    """Write the tile-hash manifest (:data:`.store.TILE_HASHES_NAME`) whole: every tile's and margin's digest,
    and the ``meaning`` attributes (:func:`meaning_attributes`) when given."""
    payload = atlas_store.tile_hashes_document(spec_hash, tiles, margin)
    if meaning is not None:
        payload["meaning"] = meaning
    write_store_file(store, atlas_store.TILE_HASHES_NAME, json.dumps(payload, indent=1, sort_keys=True))


def _compute_and_check(run: BuildRun, digests: Digests) -> Computed:
    """Compute the pending tiles and check them all; a tile that fails its check is computed once more."""
    pending, checked = run.state.pending(), list(run.plan.tiles)
    ledgered = {tile.tile_id for tile in checked} - {tile.tile_id for tile in pending}
    redone: set[str] = set()
    total = len(run.plan.tiles)
    computed = 0
    for _attempt in range(2):
        with progress_bar(run.options.progress, total=total, initial=total - len(pending)) as bar:
            bad = check_tiles_and_margin(run, pending, checked, digests, bar)
        computed += len(pending)
        if not bad:
            return Computed(computed, len(redone))
        redone |= ledgered & set(bad)  # done in an earlier run, but its chunks were not there: not resumed
        pending = checked = _invalidate(run, bad)
    raise IncompleteAtlasError(f"tiles still missing or altered after recomputing them: {sorted(bad)}")


def _invalidate(run: BuildRun, bad: dict[str, str]) -> list[Tile]:
    """Record the ``bad`` tiles as invalid (ledger and state); return them, to be computed and checked again."""
    for tile_id, reason in bad.items():
        logger.warning("tile %s is %s; computing it again", tile_id, reason)
        run.ledger.append({"event": "invalid", "tile": tile_id, "reason": reason})
        run.state.add({"event": "invalid", "tile": tile_id})
    by_id = run.plan.by_id()
    return [by_id[tile_id] for tile_id in sorted(bad)]


def _row_key(tile: Tile) -> tuple:
    return tile.parameter_index, tile.phase_index, tile.x_block


class _FollowingChecks:
    """The checks that follow the tiles in one window: a row's re-hash once its last pending tile is in, a slice's margin once its last one is.

    Each is pushed onto ``calls`` (a :class:`.schedule.TaskQueue`), whose results land in ``digests``.
    """

    def __init__(self, run: BuildRun, pending: list[Tile], checked: list[Tile], digests: Digests, calls: TaskQueue):
        self.run, self.digests, self.calls = run, digests, calls
        self.rows: dict[tuple, list[Tile]] = {}
        for tile in checked:
            self.rows.setdefault(_row_key(tile), []).append(tile)
        self.slices = {tile.grid_slice for tile in checked}
        self.rows_waiting = collections.Counter(_row_key(tile) for tile in pending)
        self.slices_waiting = collections.Counter(tile.grid_slice for tile in pending)
        self.shape = (run.spec.grid_x.n, run.spec.grid_v.n)
        # An object store's tiles are checked by their ETags after the tasks (one listing instead of a
        # GET per chunk); a directory's are re-read row by row beside the last tiles.
        self.by_etag = run.location.remote

    def push_complete(self) -> None:
        """Push the checks of the rows and slices that have no pending tile."""
        for row in self.rows:
            if not self.rows_waiting[row]:
                self._rehash(row)
        for grid_slice in sorted(self.slices, key=lambda grid_slice: grid_slice.slice_id):
            if not self.slices_waiting[grid_slice]:
                self._margin(grid_slice)

    def tile_done(self, tile: Tile) -> None:
        """Count ``tile`` as done; push its row's re-hash and its slice's margin if it was their last."""
        row = _row_key(tile)
        self.rows_waiting[row] -= 1
        if not self.rows_waiting[row]:
            self._rehash(row)
        grid_slice = tile.grid_slice
        self.slices_waiting[grid_slice] -= 1
        if not self.slices_waiting[grid_slice]:
            self._margin(grid_slice)

    def _rehash(self, row: tuple) -> None:
        if not self.by_etag:
            self.calls.push(REHASH, (tasks.rehash_task, (self.run.location, self.rows[row]), self.digests.tiles.update))

    def _margin(self, grid_slice: GridSlice) -> None:
        arguments = (self.run.location, grid_slice, self.shape, self.run.kept, self.run.plan.orbits)
        self.calls.push(MARGIN, (tasks.margin_task, arguments, self.digests.margin.update))


def check_tiles_and_margin(run: BuildRun, pending: list[Tile], checked: list[Tile], digests: Digests,
                           bar) -> dict[str, str]:
    """Compute the ``pending`` tiles; re-hash the ``checked`` ones and compute their slices' ``margin``, all in one window.

    Each finished tile is appended to the run's ledger and its replayed state, and counted on
    ``bar``. The digests land in ``digests``. Then the ledger is flushed (an object store's
    buffered segment) and the chunk keys are listed against the checked tiles.

    Returns:
        tile id -> "missing" / "missing from the ledger" / "altered" for the checked tiles that fail.
    """
    calls = TaskQueue()
    follow = _FollowingChecks(run, pending, checked, digests, calls)
    by_id = {tile.tile_id: tile for tile in pending}

    def record(result: dict[str, Any]) -> None:
        run.ledger.append({"event": "tile", **result})
        run.state.add({"event": "tile", **result})
        bar.update(1)
        follow.tile_done(by_id[result["tile"]])

    fingerprint = kernels_fingerprint()
    # Longest first (LPT): with uneven tiles this keeps every worker busy until the end.
    for tile in longest_first(run.spec, pending):
        future = run.prefetched.pop(tile.tile_id, None)
        simulate = run.options.simulate if future is None else prefetched_simulate(future, run.options.simulate)
        arguments = (run.location, tile, tile_inputs(run.spec, tile), fingerprint, simulate, run.kept)
        calls.push(TILE, (tasks.tile_task, arguments, record))
    follow.push_complete()
    run_tasks(run.client, calls, window=run.window, retries=run.retries, watch=run.watch)
    run.ledger.flush()  # every finished tile durable before the manifest is written

    if follow.by_etag:
        missing = check_by_etag(run, checked, follow.rows, digests)
    else:
        missing = {tile.tile_id for tile in atlas_store.missing_tiles(run.location, checked)}
    return _verdicts(run.state, checked, missing, digests.tiles)


def _verdicts(state: LedgerState, checked: list[Tile], missing: set[str], hashes: dict[str, str]) -> dict[str, str]:
    """What is wrong with each checked tile that fails: missing chunks, no ledger record, or another digest."""
    bad = {}
    for tile in checked:
        recorded = state.hash_of(tile.tile_id)
        if tile.tile_id in missing:
            bad[tile.tile_id] = "missing"
        elif recorded is None:
            bad[tile.tile_id] = "missing from the ledger"
        elif hashes[tile.tile_id] != recorded:
            bad[tile.tile_id] = "altered"
    return bad


def check_by_etag(run: BuildRun, checked: list[Tile], rows: dict[tuple, list[Tile]], digests: Digests) -> set[str]:
    """An object store's tiles checked by listing: each chunk's ETag against the MD5 its writer recorded.

    A tile whose two chunk objects carry exactly the MD5s of the bytes its task encoded, from the
    label and steps it hashed, holds those values: ``digests`` gets its recorded digest. A tile
    without recorded MD5s, or whose listing gives no plain MD5, is read back and re-hashed row by
    row as on a directory store. Returns the ids of tiles with a chunk missing.
    """
    etags = {name: atlas_store.chunk_etags(run.location, name) for name in TILE_VARIABLES}
    missing, unverified = set(), set()
    for tile in checked:
        stored = [etags[name].get(tile.chunk_key, "absent") for name in TILE_VARIABLES]
        if "absent" in stored:
            missing.add(tile.tile_id)
            continue
        recorded = run.state.chunk_md5_of(tile.tile_id)
        if recorded is not None and tuple(stored) == recorded:
            digests.tiles[tile.tile_id] = run.state.hash_of(tile.tile_id)
        else:  # no record, no ETag to compare, or an object that differs: decode it and see
            unverified.add(tile.tile_id)
    if unverified:
        calls = TaskQueue()
        for row in rows.values():
            row_tiles = [tile for tile in row if tile.tile_id in unverified]
            if row_tiles:
                calls.push(REHASH, (tasks.rehash_task, (run.location, row_tiles), digests.tiles.update))
        run_tasks(run.client, calls, window=run.window, retries=run.retries, watch=run.watch)
    return missing


class NoProgressBar:
    """A stand-in for a tqdm bar that draws nothing."""

    def __enter__(self) -> NoProgressBar:
        return self

    def __exit__(self, *exc_info) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass


def progress_bar(progress: bool, *, total: int, initial: int):
    """A tqdm bar over tiles, or a :class:`NoProgressBar` (tqdm is then never imported)."""
    if not progress:
        return NoProgressBar()
    tqdm = tqdm_class()  # tqdm, an optional dependency, is imported only when a bar is drawn

    return tqdm(total=total, initial=initial, unit="tile", desc="tiles", dynamic_ncols=True)
