"""A build's store before its first tile: may this path be built into, the template, and the resume checks.

- :func:`check_store_before_writing` refuses, before anything is written, a path or prefix that
  holds something basin-atlas build did not start;
- :func:`initialize_atomically` writes a directory store's template beside it and renames it into
  place, so a store either holds a complete template or does not exist;
  :func:`initialize_remote` writes an object store's under the lock, its ledger record last;
- :func:`check_resumable` checks that an existing store holds this spec's atlas, written by
  these kernels, and removes partial files.
"""

from __future__ import annotations

import difflib
import itertools
import logging
import os
import shutil
import uuid
from pathlib import Path

from ..atlas.stores import StoreLocation
from ..kernels import kernels_fingerprint, orbit_catalogue
from . import store as atlas_store
from .certificates import spec_certificates
from .errors import SpecMismatchError, StoreStateError
from .ledger import BuildLedger, LedgerState, open_ledger
from .metadata import append_history, initialize_store, read_root_attrs
from .objects import read_store_file, write_store_file
from .plan import TilePlan
from .spec import AtlasSpec

__all__ = [
    "INIT_MARKER",
    "check_resumable",
    "check_store_before_writing",
    "has_template",
    "initialize_atomically",
    "initialize_remote",
    "template_catalogues",
]

logger = logging.getLogger(__name__)

#: The object a remote build writes first (under its lock), before the template: it marks the prefix as ours.
INIT_MARKER = f"{atlas_store.LEDGER_PREFIX}/init.json"


def has_template(location: StoreLocation) -> bool:
    """Whether the store holds its root ``zarr.json`` (an object store: one GET; only then is it asked)."""
    if location.remote:
        return read_store_file(location, "zarr.json") is not None
    return (Path(location.url) / "zarr.json").exists()


def check_store_before_writing(location: StoreLocation) -> None:
    """Refuse a store that a build must not write into (an object store is also checked reachable)."""
    if location.remote:
        atlas_store.check_reachable(location)
        _check_remote_store(location)
    else:
        _check_store_path(Path(location.url))


def _check_store_path(store: Path) -> None:
    if store.exists() and not store.is_dir():
        raise StoreStateError(f"--store {str(store)!r} is a file; a store is a directory (new, or an atlas to resume)")
    if store.is_dir() and not (store / "zarr.json").exists() and any(store.iterdir()):
        raise StoreStateError(
            f"--store {str(store)!r} exists and is not an atlas (it holds {sorted(p.name for p in store.iterdir())[:5]}); "
            "choose a new path"
        )
    if (store / "zarr.json").exists() and not (store / atlas_store.LEDGER_NAME).exists():
        # Checked before the lock is taken, so nothing is written into a store that is not ours.
        raise StoreStateError(
            f"--store {str(store)!r} holds a zarr store that basin-atlas build did not write (it has no "
            f"{atlas_store.LEDGER_NAME}); a build never writes into it. Choose a new path"
        )


def _check_remote_store(location: StoreLocation) -> None:
    """Refuse, before any write, an object-store prefix that holds something basin-atlas build did not start."""
    filesystem, root = location.filesystem()
    try:
        names = [name.rsplit("/", 1)[-1] for name in filesystem.ls(root, detail=False, refresh=True)]
    except FileNotFoundError:
        return
    ours = read_store_file(location, INIT_MARKER) is not None
    if names and not ours and set(names) - {atlas_store.LOCK_NAME}:
        raise StoreStateError(
            f"--store {location.url!r} already holds objects that basin-atlas build did not write "
            f"({sorted(names)[:5]}); a build never writes into them. Choose a new prefix"
        )


def template_catalogues(spec: AtlasSpec, pool=None) -> tuple[dict, dict | None]:
    """The orbit catalogue of every parameter combination, and (classification "certified") its certificates.

    ``pool``: the build's client; a sweep's uncached certificates are proven on it, one task a point.
    An [excitation] spec's catalogue is its orbit branches (``spec.branches``, MODEL.md 10), without certificates.
    """
    if spec.excitation is not None:
        return spec.branches, None
    catalogues = {index: orbit_catalogue(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()}
    certificates = None
    if spec.settings.classification == "certified":
        # The proofs the tiles decide by, through the caches; the template stores them for the workers.
        certificates = spec_certificates(spec, pool)
    return catalogues, certificates


def initialize_remote(spec: AtlasSpec, plan: TilePlan, location: StoreLocation,
                      ledger: BuildLedger) -> dict[str, dict]:
    """Write the template of an object store under the lock: marker, template (overwriting a killed attempt's), record.

    There is no rename on object stores, so the ``template`` ledger record, written last, is what
    says the template is complete; a store with the marker but without that record is the partial
    template of a killed initialization, removed and written again.

    Returns:
        the template's array metadata (path -> zarr.json document), for the consolidation at finalize.
    """
    filesystem, root = location.filesystem()
    if read_store_file(location, INIT_MARKER) is not None:
        # A killed initialization: remove its partial template (never the ledger or the lock), then redo it.
        leftovers = [path for path in filesystem.ls(root, detail=False, refresh=True)
                     if path.rsplit("/", 1)[-1] not in (atlas_store.LEDGER_PREFIX, atlas_store.LOCK_NAME)]
        if leftovers:
            logger.info("removing the partial template of a killed initialization of %s", location.url)
            filesystem.rm(leftovers, recursive=True)
    else:
        write_store_file(location, INIT_MARKER, f'{{"spec_hash": "{spec.spec_hash}"}}\n')
    members = initialize_store(location, spec, plan, *template_catalogues(spec),
                               beside_build_files=True)
    ledger.append({"event": "template", "spec_hash": spec.spec_hash, "tiles": len(plan.tiles)})
    ledger.flush()
    return members


def initialize_atomically(spec: AtlasSpec, plan: TilePlan, store: Path, pool=None) -> bool:
    """Write the template (``mode="w-"``) and its ledger record beside the store, then rename it into place.

    A store therefore either holds a complete template or does not exist. If another builder
    renamed its template in first, the rename fails and this one goes on as a resume.  ``pool``:
    where a sweep's uncached certificates are proven (:func:`template_catalogues`).

    Returns:
        whether this call created the store (``False``: another builder did, and this one resumes it).
    """
    store.parent.mkdir(parents=True, exist_ok=True)
    staging = store.with_name(f".{store.name}.{uuid.uuid4().hex[:8]}.init")
    initialize_store(staging, spec, plan, *template_catalogues(spec, pool))
    ledger = open_ledger(staging)
    ledger.append({"event": "template", "spec_hash": spec.spec_hash, "tiles": len(plan.tiles)})
    ledger.close()
    try:
        os.rename(staging, store)  # replaces at most an empty directory
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)
        if not (store / "zarr.json").exists():
            raise
        logger.info("another builder initialized %s first; resuming it", store)
        return False
    return True


def check_resumable(spec: AtlasSpec, plan: TilePlan, store, state: LedgerState, *, created: bool = False) -> int:
    """Check that the store holds this spec's atlas; remove partial files; return how many tiles are done.

    A store this build has just ``created`` holds its own template and no partial file: nothing to
    check or remove (its ledger ``state`` holds the template record and no tile).
    """
    if not created:
        _check_store_is_ours(spec, store, state)
        atlas_store.remove_partial_files(store)
    done = state.done_count
    if done:
        logger.info("resuming %s: %d of %d tiles already done", store, done, len(plan.tiles))
        append_history(store, f"resumed with {done} of {len(plan.tiles)} tiles done (basin-atlas build)")
    return done


def _check_store_is_ours(spec: AtlasSpec, store, state: LedgerState) -> None:
    stored = read_root_attrs(store)
    stored_hash = stored.get("spec_hash")
    if stored_hash != spec.spec_hash:
        diff = "\n".join(itertools.islice(difflib.unified_diff(
            str(stored.get("spec_toml", "")).splitlines(), spec.to_toml().splitlines(),
            "stored spec", "given spec", lineterm="", n=0), 2, 22))
        raise SpecMismatchError(
            f"store {str(store)!r} holds the atlas of spec hash {str(stored_hash)[:12]}, but the given spec hashes "
            f"to {spec.spec_hash[:12]}; a store is never overwritten. Build into a new --store, or resume with "
            f"the spec the store was built from (its 'spec_toml' attribute). Differences:\n{diff}"
        )
    stored_kernels = stored.get("kernels_fingerprint")
    if stored_kernels != kernels_fingerprint():
        raise StoreStateError(
            f"store {str(store)!r} was built by kernels with fingerprint {stored_kernels!r}, but this basin-atlas "
            f"has {kernels_fingerprint()!r}: its labels could differ, and an atlas must come from one version. "
            "Resume it with the basin-atlas version that started it (its 'basin_atlas_version' attribute is "
            f"{stored.get('basin_atlas_version')!r}), or build into a new --store."
        )
    if state.template_hash != spec.spec_hash:
        raise StoreStateError(
            f"store {str(store)!r} has no template record in its ledger ({atlas_store.LEDGER_NAME}); it was not "
            "written by basin-atlas build. Build into a new --store."
        )
