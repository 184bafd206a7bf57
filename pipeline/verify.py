"""Verify a build store: every planned tile present, and every decoded tile matching its recorded hash.

The reference hashes are the manifest finalize wrote (``tile_hashes.json``), or the build ledger
when the build has not finalized yet. Completeness is decided by listing chunk keys, never by
reading (zarr 3.1 reads a missing chunk as the fill value).

A publication directory (``basin-atlas publish``) is checked by
``basin_atlas.publication.verify_publication``; both reports share :class:`IntegrityReport`.
"""

from __future__ import annotations

import itertools
import json
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import zarr

from ..atlas.excitation_schema import excitation_attributes
from ..atlas.schema import margin_id
from ..atlas.stores import (
    StoreLocation,
    broken_metadata_file,
    damaged_store_error,
    ignoring_build_files,
    is_publication_location,
    reading_store,
)
from ..kernels.errors import BasinAtlasError
from . import store as atlas_store
from .chunks import read_plane, read_tile
from .cluster import available_cores
from .initialize import template_catalogues
from .ledger import open_ledger
from .metadata import atlas_catalogue, open_group, read_root_attrs
from .objects import read_store_file
from .plan import Tile, TilePlan
from .spec import AtlasSpec, parse_spec

__all__ = ["IntegrityReport", "StoreStatus", "VerifyReport", "check_contents", "check_metadata", "meaning_problems",
           "store_status", "verify_store"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class StoreStatus:
    """What a store claims to be, from its metadata and key listing (no tile is read).

    Attributes:
        spec: the spec stored in the atlas's ``spec_toml`` attribute.
        plan: the tile plan of that spec.
        missing: ids of planned tiles without a stored chunk.
        finalized: whether finalize wrote the tile-hash manifest.
    """

    spec: AtlasSpec
    plan: TilePlan
    missing: tuple[str, ...]
    finalized: bool

    @property
    def complete_fraction(self) -> float:
        """Fraction of planned tiles whose chunks exist."""
        return 1.0 - len(self.missing) / len(self.plan.tiles)


class IntegrityReport:
    """What a verify returns, of a build store (:class:`VerifyReport`) or of a publication
    (``basin_atlas.publication.PublicationVerifyReport``): whether it is intact, its findings, one summary line.

    Subclasses are frozen dataclasses with the fields ``store``, ``tiles_total``, ``reference``
    (what the hashes were compared with), ``missing``, ``altered`` (item -> why) and ``problems``.
    """

    #: Put before each missing or altered item in :meth:`findings`: a store's items are bare tile
    #: ids, a publication's name themselves ("file README.md", "tile 0.0.0.0.0.0.1.0").
    item_prefix: ClassVar[str] = "tile "
    #: Files present but not listed in a manifest; a build store has no manifest of files, so none.
    extra: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """True when nothing is missing, altered, extra or inconsistent."""
        return not (self.missing or self.altered or self.extra or self.problems)

    def findings(self) -> list[str]:
        """One line per finding, as ``basin-atlas verify`` prints them: MISSING, ALTERED, EXTRA, then PROBLEM."""
        return [*(f"MISSING {self.item_prefix}{item}" for item in self.missing),
                *(f"ALTERED {self.item_prefix}{item}: {why}" for item, why in self.altered.items()),
                *(f"EXTRA {name}: not in the manifest" for name in self.extra),
                *(f"PROBLEM {problem}" for problem in self.problems)]

    def summary(self) -> str:
        """The verdict line: OK or FAILED, what was checked against what, and the counts."""
        return (f"{'OK' if self.ok else 'FAILED'}: {self.tiles_total} tiles checked against {self.reference}, "
                f"{len(self.missing)} missing, {len(self.altered)} altered, {len(self.problems)} other problems")


@dataclass(frozen=True)
class VerifyReport(IntegrityReport):
    """Result of :func:`verify_store`: the tiles (and margin slices) of a build store that are missing or altered.

    Attributes:
        store: the store verified (path or URL).
        tiles_total: tiles in the store's plan.
        reference: what the tiles were checked against (the finalized manifest, or the build ledger).
        missing: tiles (and margin slices) with no chunk in the store.
        altered: tile -> why it differs from its recorded digest.
        problems: any other inconsistency (metadata, coordinates, the stored spec and its hash)."""

    store: str
    tiles_total: int
    reference: str
    missing: tuple[str, ...] = ()
    altered: dict[str, str] = field(default_factory=dict)
    problems: tuple[str, ...] = ()


def store_status(store: str | Path) -> StoreStatus:
    """Read the store's spec and list its chunk keys against that spec's tile plan.

    Raises:
        ValueError: if the path is not an atlas written by basin-atlas (no ``spec_toml`` attribute).
    """
    with reading_store(store, "its root metadata (zarr.json)"):
        atlas_store.check_store_exists(store)
        attrs = read_root_attrs(store)
        open_group(store)  # with its consolidated metadata, which the local chunk listing never reads
    if "spec_toml" not in attrs:
        raise BasinAtlasError(f"store {str(store)!r} has no 'spec_toml' attribute; it is not an atlas built by basin-atlas")
    if not isinstance(attrs["spec_toml"], str):
        raise BasinAtlasError(f"store {str(store)!r}: its 'spec_toml' attribute is {type(attrs['spec_toml']).__name__}, "
                              "not TOML text; the root zarr.json was edited: re-publish the atlas from an intact source")
    spec = parse_spec(attrs["spec_toml"], source=f"{store} spec_toml attribute")
    plan = TilePlan.from_spec(spec)
    with reading_store(store, "its chunk listing"):
        missing = tuple(tile.tile_id for tile in atlas_store.missing_tiles(store, plan.tiles))
    finalized = read_store_file(store, atlas_store.TILE_HASHES_NAME) is not None
    return StoreStatus(spec, plan, missing, finalized)


def verify_store(store: str | Path, threads: int | None = None, *, storage_options: dict | None = None) -> VerifyReport:
    """Recompute every tile's hash from the decoded build store and compare it with the recorded one.

    Args:
        store: the store directory or URL.
        threads: tiles decoded at once (default: one per core).
        storage_options: fsspec options for a URL (endpoint, credentials; or the environment).

    Returns:
        A report naming every missing tile, every altered tile (with why) and any inconsistency
        between the stored spec, its hash and the manifest.

    Raises:
        BasinAtlasError: ``store`` is a publication directory, or no atlas at all.
    """
    store = StoreLocation.of(store, storage_options)
    atlas_store.check_reachable(store)
    _refuse_publication(store)
    status = store_status(store)
    problems = []
    stored_hash = read_root_attrs(store).get("spec_hash")
    if stored_hash != status.spec.spec_hash:
        problems.append(f"the stored spec_hash {stored_hash!r} is not the hash of the stored spec_toml "
                        f"({status.spec.spec_hash!r}): the attributes were edited")
    if status.finalized:
        manifest = _read_manifest(store)
        if manifest.get("spec_hash") != status.spec.spec_hash:
            problems.append(f"the tile-hash manifest belongs to spec hash {manifest.get('spec_hash')!r}")
        recorded, reference = manifest["tiles"], atlas_store.TILE_HASHES_NAME
        margin_recorded = manifest.get("margin")
        problems += meaning_problems(read_root_attrs(store), manifest, "the root attribute")
    else:
        state = open_ledger(store).state(status.plan)
        recorded = state.tile_hashes()
        name = atlas_store.LEDGER_PREFIX + "/" if atlas_store.location(store).remote else atlas_store.LEDGER_NAME
        reference, margin_recorded = name + " (not finalized)", None
    missing = set(status.missing) | {tile.tile_id for tile in status.plan.tiles if tile.tile_id not in recorded}
    present = [tile for tile in status.plan.tiles if tile.tile_id not in missing]
    # One tile decoded at a time per thread: memory holds a few tiles, never the atlas.
    with ThreadPoolExecutor(threads or max(4, available_cores())) as pool:
        found = dict(pool.map(lambda tile: _stored_digest(store, tile), present))
    altered = {}
    for tile_id, found_hash in sorted(found.items()):
        if found_hash != recorded[tile_id]:
            altered[tile_id] = found_hash if found_hash.startswith(atlas_store.UNDECODABLE) else "hash differs"
    if margin_recorded is not None:
        problems += _check_margin(store, status, margin_recorded, reference)
    problems += check_metadata(store, status)
    report = VerifyReport(store.url, len(status.plan.tiles), reference, tuple(sorted(missing)), altered,
                          tuple(problems))
    logger.info("verified %s: %d tiles, %d missing, %d altered", store, report.tiles_total, len(report.missing),
                len(report.altered))
    return report


def meaning_problems(attrs: dict, manifest: dict, what: str) -> list[str]:
    """The meaning attributes in ``attrs`` that differ from those finalize recorded in ``manifest`` (its ``meaning``).

    ``what`` names the attributes' place in messages ("the root attribute"). A store finalized
    before the record existed has no ``meaning``: nothing to compare. A ``None`` value records an
    absent attribute.
    """
    recorded = manifest.get("meaning")
    if recorded is None:
        return []
    if not isinstance(recorded, dict):
        return [f"the 'meaning' record of {atlas_store.TILE_HASHES_NAME} is {type(recorded).__name__}, not a table: "
                "the manifest was edited"]
    problems = []
    for name, value in sorted(recorded.items()):
        found = attrs.get(name)
        if found != value:
            problems.append(f"{what} {name!r} = {found!r} differs from the value recorded at finalize in "
                            f"{atlas_store.TILE_HASHES_NAME} ({value!r}): the attributes were edited, and the labels "
                            "no longer mean what they say; re-publish the atlas from an intact source")
    return problems


def _refuse_publication(store: StoreLocation) -> None:
    """Raise a clear error when ``store`` (local or a URL) is a publication directory rather than a build store."""
    if is_publication_location(store):
        raise BasinAtlasError(f"{store.url!r} is a publication directory (basin-atlas publish), not a build store; "
                              "check it with basin_atlas.publication.verify_publication or `basin-atlas verify "
                              f"{store.url}`")


def _read_manifest(store: str | Path) -> dict:
    """The tile-hash manifest finalize wrote, or one clear error naming it when it is damaged."""
    text = read_store_file(store, atlas_store.TILE_HASHES_NAME)
    try:
        manifest = json.loads(text)
    except ValueError as error:
        manifest = error
    tiles = manifest.get("tiles") if isinstance(manifest, dict) else None
    if not isinstance(tiles, dict) or not all(isinstance(value, str) for value in tiles.values()):
        raise BasinAtlasError(
            f"store {str(store)!r}: its tile-hash manifest {atlas_store.TILE_HASHES_NAME!r} is damaged (not a JSON "
            "object with a 'tiles' table of hashes), so the tiles cannot be checked: re-publish the atlas from an "
            "intact source, or rebuild it into a new --store"
        )
    margin = manifest.get("margin")
    if margin is not None and not isinstance(margin, dict):
        manifest = {**manifest, "margin": {}}  # every margin slice is then reported as not matching
    return manifest


def _stored_digest(store: str | Path, tile: Tile) -> tuple[str, str]:
    try:
        return tile.tile_id, atlas_store.digest(*read_tile(store, tile))
    except Exception as error:  # a corrupted chunk fails in the codec; name it, do not stop
        return tile.tile_id, f"{atlas_store.UNDECODABLE}: {type(error).__name__}: {error}"


def _check_margin(store: str | Path, status: StoreStatus, recorded: dict[str, str], reference: str) -> list[str]:
    problems = []
    shape = (status.spec.grid_x.n, status.spec.grid_v.n)
    for grid_slice in status.plan.slices():
        for position, (orbit, _) in enumerate(status.plan.orbits):
            margin_key = margin_id(orbit, grid_slice.slice_id)
            try:
                leading = (position, *grid_slice.index)
                found = atlas_store.digest(read_plane(store, "margin", leading, shape))
            except Exception as error:  # a corrupted chunk fails in the codec
                found = f"{atlas_store.UNDECODABLE}: {error}"
            if found != recorded.get(margin_key):
                problems.append(f"margin {margin_key} does not match its recorded hash in {reference}")
    return problems


def check_metadata(store: str | Path, status: StoreStatus) -> list[str]:
    """Problems with the store's metadata and coordinates, which the tile hashes do not cover.

    Checks that every array's ``zarr.json`` parses; that ``label`` and ``steps`` have the schema's
    data type, shape and chunks; that every coordinate decodes to exactly the values of the stored
    spec (a deleted or damaged coordinate chunk reads as fill values); and that a finalized store
    has consolidated metadata that agrees with the arrays' own.
    """
    where = atlas_store.location(store)
    store = where.url  # for messages
    target = where.zarr_store(read_only=True) if where.remote else where.url
    problems = []
    broken = broken_metadata_file(where)
    if broken is not None:
        return [f"{broken} is not valid JSON: re-publish the atlas from an intact source"]
    with ignoring_build_files():
        try:
            group = zarr.open_group(target, mode="r", use_consolidated=False)
        except Exception as error:  # noqa: BLE001 - reported, not raised: verify lists every problem
            return [f"the store's metadata cannot be read: {error}"]
        expected_types = {"label": np.int8, "steps": np.int16, "margin": np.int8}
        for name, dtype in expected_types.items():
            if name not in group:
                if name != "margin":  # an unfinalized store may have no margin yet
                    problems.append(f"the {name!r} array is missing ({name}/zarr.json)")
                continue
            array = group[name]
            lead = (len(status.plan.orbits),) if name == "margin" else ()
            shape, chunks = (*lead, *status.plan.shape), (*(1,) * len(lead), *status.plan.chunks)
            if array.dtype != dtype:
                problems.append(f"{name}/zarr.json has data type {array.dtype}; an atlas stores {np.dtype(dtype)}")
            # A margin chunk is one whole slice (orbit, slice, x, v), not a tile.
            if tuple(array.shape) != shape or (name != "margin" and tuple(array.chunks) != chunks):
                problems.append(f"{name}/zarr.json has shape {array.shape} and chunks {array.chunks}; the stored "
                                f"spec plans {shape} in chunks {chunks}")
        expected = status.spec.coordinates()
        for dim in status.plan.dims:
            if dim not in group:
                problems.append(f"the {dim!r} coordinate is missing ({dim}/zarr.json)")
                continue
            try:
                values = np.asarray(group[dim][...], dtype=np.float64)
            except Exception as error:  # noqa: BLE001 - a damaged coordinate chunk fails in the codec
                if damaged_store_error(str(store), error) is None:
                    raise
                problems.append(f"the {dim!r} coordinate chunk ({dim}/c/0) cannot be decoded: {error}")
                continue
            if values.shape != np.shape(expected[dim]) or not np.array_equal(values, np.asarray(expected[dim])):
                problems.append(f"the {dim!r} coordinate does not hold the stored spec's values (its chunk {dim}/c/0 "
                                f"is missing or altered): found {_preview(values)}, expected {_preview(expected[dim])}")
        if status.finalized:
            problems += _check_consolidated(target, group)
        problems += check_contents(where, group, status.spec, read_root_attrs(where))
    return problems


#: Arrays the tile hashes cover (label, steps, and margin through its slice digests).
TILE_ARRAYS = ("label", "steps", "margin")
#: Root attributes whose value is a function of the stored spec (their meaning is the labels' meaning).
SPEC_ATTRIBUTES = ("title", "spec_hash", "classification", "design_restitution", "id")


def check_contents(where: StoreLocation, group, spec: AtlasSpec, attrs: dict, *, list_chunks: bool = True) -> list[str]:
    """Problems with what the tile hashes do not cover: every other array's chunks and values, and the
    attributes that give the labels their meaning.

    - Every array other than label, steps and margin has all of its chunks (or shards) stored: a
      deleted chunk reads as the fill value, so keys are listed, never inferred from reading.
    - The orbit catalogue and certificate variables (``orbit_*``) equal, bit for bit, what the
      kernels compute from the stored spec (they are deterministic): a flipped byte that still
      decodes is found by its value.
    - The attributes that say what the labels mean agree with the stored spec: ``classification``
      (MODEL.md 9), ``design_restitution``, ``title``, ``spec_hash`` and ``id``; the kernels
      fingerprint is a 16-digit hex string.
    """
    problems = []
    for name, array in sorted(group.arrays()):
        if name in TILE_ARRAYS or not list_chunks:
            continue
        grid = array.shards or array.chunks
        counts = [-(-size // step) for size, step in zip(array.shape, grid, strict=True)]
        expected = {"c/" + "/".join(map(str, index)) for index in itertools.product(*map(range, counts))}
        try:
            stored = atlas_store.stored_chunk_keys(where, name)
        except Exception as error:  # noqa: BLE001 - reported: verify lists every problem
            problems.append(f"the chunks of {name!r} cannot be listed ({type(error).__name__}: {error})")
            continue
        lost = sorted(expected - stored)
        if lost:
            problems.append(f"{name}: {len(lost)} of {len(expected)} chunk(s) missing ({name}/{lost[0]}...): deleted "
                            "or never written; re-publish the atlas from an intact source")
    problems += _check_catalogue(group, spec)
    problems += _check_attributes(attrs, spec)
    return problems


def _check_catalogue(group, spec: AtlasSpec) -> list[str]:
    try:
        expected = atlas_catalogue(spec, *_catalogues(spec))
    except Exception as error:  # noqa: BLE001 - the spec itself is checked elsewhere; this must not stop verify
        return [f"the orbit catalogue of the stored spec cannot be recomputed ({type(error).__name__}: {error})"]
    problems = []
    # The orbit dimension's coordinate holds the catalogue's codes.
    expected = {**expected, "orbit": (None, expected["orbit_code"][1], None)} if "orbit_code" in expected else expected
    for name, (_, values, _) in expected.items():
        if name not in group:
            problems.append(f"the catalogue variable {name!r} is missing ({name}/zarr.json)")
            continue
        try:
            stored = group[name][...]
        except Exception as error:  # noqa: BLE001 - a damaged chunk fails in the codec
            problems.append(f"the catalogue variable {name!r} cannot be decoded ({type(error).__name__}: {error})")
            continue
        same = stored.shape == values.shape and np.array_equal(
            np.asarray(stored, dtype=np.float64), np.asarray(values, dtype=np.float64), equal_nan=True)
        if not same:
            problems.append(f"the catalogue variable {name!r} does not hold what the stored spec's kernels compute "
                            f"(its chunk {name}/c/... is altered, or was written by other code)")
    return problems


def _catalogues(spec: AtlasSpec):
    """The template's catalogues and certificates of ``spec`` (initialize's; certificates only when certified)."""
    return template_catalogues(spec)


def _check_attributes(attrs: dict, spec: AtlasSpec) -> list[str]:
    expected = {"title": spec.title, "spec_hash": spec.spec_hash, "classification": spec.settings.classification,
                "id": f"basin-atlas-{spec.spec_hash[:16]}"}
    if spec.excitation is not None:  # what the labels' paddle is (MODEL.md 10)
        expected.update(excitation_attributes(spec.excitation, spec.paddle))
    design = spec.parameters.design_restitution
    problems = []
    for name, value in expected.items():
        if attrs.get(name) != value:
            problems.append(f"the root attribute {name!r} = {attrs.get(name)!r} disagrees with the stored spec "
                            f"({value!r}): the attributes were edited")
    if (design is None) != ("design_restitution" not in attrs) or (
            design is not None and attrs.get("design_restitution") != float(design)):
        problems.append(f"the root attribute 'design_restitution' = {attrs.get('design_restitution')!r} disagrees "
                        f"with the stored spec ({design!r}): the attributes were edited")
    fingerprint = attrs.get("kernels_fingerprint")
    if not (isinstance(fingerprint, str) and len(fingerprint) == 16
            and all(char in "0123456789abcdef" for char in fingerprint)):
        problems.append(f"the root attribute 'kernels_fingerprint' = {fingerprint!r} is not a kernels fingerprint "
                        "(16 hex digits): the attributes were edited")
    return problems


def _check_consolidated(target, group) -> list[str]:
    """A finalized store's consolidated metadata must exist and agree with each array's own metadata.

    ``target``: a local path or a zarr store object (an object store's).
    """
    try:
        consolidated = zarr.open_group(target, mode="r", use_consolidated=True)
    except Exception as error:  # noqa: BLE001 - reported, not raised
        return [f"the store is finalized but has no readable consolidated metadata ({error}); re-publish it"]
    problems = []
    for name, array in group.arrays():
        try:
            copy = consolidated[name]
        except KeyError:
            problems.append(f"the consolidated metadata lacks the array {name!r}")
            continue
        if copy.metadata.to_dict() != array.metadata.to_dict():
            problems.append(f"the consolidated metadata of {name!r} differs from {name}/zarr.json")
    return problems


def _preview(values) -> str:
    values = np.asarray(values)
    shown = values.tolist() if values.size <= 4 else [*values[:2].tolist(), "...", values[-1].item()]
    return f"{values.size} value(s) {shown}"
