"""Publication (ARCHITECTURE.md "Publication"): the read copy of a finished atlas, its data card,
checksum manifest, DataCite and STAC metadata, and the verification of a publication.

``publish(store, out, ...)`` never changes ``store``. It writes everything into a staging
directory beside ``out`` (or a temporary directory, for an ``s3://`` target) and renames it into
place last; ``MANIFEST.sha256`` is the last file written, so an interrupted publish leaves
nothing that :func:`verify_publication` accepts. A publication directory holds exactly::

    atlas.zarr/            read copy: each variable of one (parameters, phase) slice is one shard,
                           crc32c on every chunk and on the shard index, consolidated metadata,
                           tile_hashes.json (the per-tile digests of the build), no lock or ledger
    atlas.zarr.zip         the same copy as one zip (``zip_copy=True``)
    README.md              the data card; figures/ holds its basin figures
    MANIFEST.sha256        ``sha256sum -c`` lines for every other file, paths relative to the directory
    datacite.json          DataCite Metadata Schema 4.5 (JSON representation)
    stac/collection.json   STAC Collection with the datacube extension
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime
import hashlib
import itertools
import json
import logging
import os
import re
import shutil
import tempfile
import time
import uuid
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from ..atlas import schema
from ..atlas.stores import StoreLocation, ignoring_build_files, is_url
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES
from . import store as atlas_store
from .plan import TilePlan
from .spec import parse_spec

__all__ = [
    "CARD_NAME",
    "DATACITE_NAME",
    "DATA_LICENSES",
    "MANIFEST_NAME",
    "STAC_NAME",
    "ZARR_NAME",
    "ZIP_NAME",
    "Creator",
    "PublicationReport",
    "PublishReport",
    "check_license",
    "is_publication",
    "parse_creator",
    "publish",
    "validate_datacite",
    "validate_stac",
    "verify_publication",
]

logger = logging.getLogger(__name__)

ZARR_NAME = "atlas.zarr"
ZIP_NAME = "atlas.zarr.zip"
CARD_NAME = "README.md"
MANIFEST_NAME = "MANIFEST.sha256"
DATACITE_NAME = "datacite.json"
STAC_NAME = "stac/collection.json"
FIGURES_DIR = "figures"
#: Basin figures on the card: the first slices, at most this many (each costs ~0.3 s).
MAX_FIGURES = 6
#: The tile variables and the per-orbit derived one, sharded per slice in the read copy.
SLICE_VARIABLES = ("label", "steps", "margin")

#: Data licences a publication may carry (SPDX id -> URL): open data licences, distinct from the
#: code's MIT licence. Others are refused, so a card never cites a licence that does not exist.
DATA_LICENSES = {
    "CC-BY-4.0": "https://creativecommons.org/licenses/by/4.0/",
    "CC-BY-SA-4.0": "https://creativecommons.org/licenses/by-sa/4.0/",
    "CC-BY-NC-4.0": "https://creativecommons.org/licenses/by-nc/4.0/",
    "CC-BY-ND-4.0": "https://creativecommons.org/licenses/by-nd/4.0/",
    "CC-BY-NC-SA-4.0": "https://creativecommons.org/licenses/by-nc-sa/4.0/",
    "CC0-1.0": "https://creativecommons.org/publicdomain/zero/1.0/",
    "ODbL-1.0": "https://opendatacommons.org/licenses/odbl/1-0/",
    "ODC-By-1.0": "https://opendatacommons.org/licenses/by/1-0/",
    "PDDL-1.0": "https://opendatacommons.org/licenses/pddl/1-0/",
    "CDLA-Permissive-2.0": "https://cdla.dev/permissive-2-0/",
    "CDLA-Sharing-1.0": "https://cdla.dev/sharing-1-0/",
}
DEFAULT_LICENSE = "CC-BY-4.0"
PUBLISHER = "basin-atlas"
REPOSITORY_URL = "https://github.com/basin-atlas/basin-atlas"

_ORCID = re.compile(r"^(?:https?://orcid\.org/)?(\d{4}-\d{4}-\d{4}-\d{3}[\dX])$")
_EMAIL = re.compile(r"^[^@\s<>]+@[^@\s<>]+\.[^@\s<>]+$")
_CREATOR = re.compile(r"^\s*(?P<name>[^<>]*\S)\s*<(?P<id>[^<>]*)>\s*$")


@dataclasses.dataclass(frozen=True)
class Creator:
    """A creator of the dataset: a name and an ORCID iD or an e-mail address."""

    name: str
    orcid: str | None = None
    email: str | None = None

    def __str__(self) -> str:
        return f"{self.name} <{self.orcid or self.email}>"


def _orcid_checksum_ok(orcid: str) -> bool:
    digits = orcid.replace("-", "")
    total = 0
    for digit in digits[:-1]:
        total = (total + int(digit)) * 2
    check = (12 - total % 11) % 11
    return digits[-1] == ("X" if check == 10 else str(check))


def parse_creator(text: str) -> Creator:
    """Parse ``"Name <orcid or email>"`` (ORCID as ``0000-0002-1825-0097`` or its https://orcid.org/ URL).

    Raises:
        BasinAtlasError: the text is not of that form, or the ORCID's check digit is wrong.
    """
    match = _CREATOR.match(str(text))
    if match is None:
        raise BasinAtlasError(f"--creator {text!r} is malformed; give it as \"Name <ORCID or e-mail>\", e.g. "
                              "\"Ada Lovelace <0000-0002-1825-0097>\" or \"Ada Lovelace <ada@example.org>\"")
    name, identifier = match["name"].strip(), match["id"].strip()
    orcid = _ORCID.match(identifier)
    if orcid:
        if not _orcid_checksum_ok(orcid[1]):
            raise BasinAtlasError(f"--creator {text!r}: {orcid[1]!r} is not a valid ORCID iD (its check digit is wrong)")
        return Creator(name, orcid=orcid[1])
    if _EMAIL.match(identifier):
        return Creator(name, email=identifier)
    raise BasinAtlasError(f"--creator {text!r}: {identifier!r} is neither an ORCID iD (0000-0000-0000-0000) nor an "
                          "e-mail address")


def check_license(license_id: str) -> str:
    """The SPDX id of a data licence in :data:`DATA_LICENSES` (matched case-insensitively)."""
    for known in DATA_LICENSES:
        if str(license_id).lower() == known.lower():
            return known
    raise BasinAtlasError(f"--license {license_id!r} is not a known open data licence; valid SPDX ids are "
                          f"{sorted(DATA_LICENSES)} (the MIT code licence is not a data licence)")


def _check_version(version: str) -> str:
    version = str(version)
    if not re.fullmatch(r"[0-9A-Za-z][0-9A-Za-z.+_-]*", version):
        raise BasinAtlasError(f"--version {version!r} is not a version label; use e.g. '1.0.0' (letters, digits, "
                              "'.', '+', '_', '-')")
    return version


@dataclasses.dataclass(frozen=True)
class PublishReport:
    """What :func:`publish` wrote.

    Attributes:
        out: the publication directory or URL.
        files: every file of the publication, relative to ``out`` (as in the manifest, plus it).
        tiles: tiles whose values were checked identical to the store.
        seconds: wall time in all; ``figure_seconds`` of it went into the card's figures.
    """

    out: str
    files: tuple[str, ...]
    tiles: int
    seconds: float
    figure_seconds: float


# --------------------------------------------------------------------------------------------------
# The read copy


def _slice_indices(shape: Sequence[int]) -> list[tuple[int, ...]]:
    return list(itertools.product(*(range(n) for n in shape[:6])))


def _copy_array_attrs(array: zarr.Array) -> dict[str, Any]:
    attrs = dict(array.attrs)
    # The builder's xarray encoding leaves a _FillValue attribute on coordinates; CF forbids it there.
    if array.metadata.dimension_names in ((name,) for name in (*schema.DIMS, "orbit")):
        attrs.pop("_FillValue", None)
    return attrs


def _read_copy_codecs():
    from zarr.codecs import Crc32cCodec, ZstdCodec

    return (ZstdCodec(level=3), Crc32cCodec())


def write_read_copy(store: str | Path, target: Path, plan: TilePlan, attrs: dict[str, Any],
                    threads: int = 4) -> tuple[dict[str, str], dict[str, str], dict[str, list[int]]]:
    """Write the read copy of ``store`` into ``target`` and return what it holds, from the data copied.

    Returns:
        (tile id -> digest of label and steps, margin id -> digest, slice id -> label counts -1..10)
    """
    with ignoring_build_files():
        source = zarr.open_group(str(store), mode="r", use_consolidated=False)
        names = sorted(source.array_keys())
    group = zarr.open_group(str(target), mode="w-", zarr_format=3, attributes=attrs)
    inner = plan.chunks[-2:]
    created = {}
    for name in names:
        array = source[name]
        dims = tuple(array.metadata.dimension_names)
        if name in SLICE_VARIABLES:
            lead = array.ndim - 2
            created[name] = group.create_array(
                name, shape=array.shape, dtype=array.dtype, fill_value=array.fill_value,
                shards=(1,) * lead + array.shape[-2:], chunks=(1,) * lead + tuple(inner),
                compressors=_read_copy_codecs(), dimension_names=dims, attributes=_copy_array_attrs(array))
            continue
        data, attributes, fill = array[...], _copy_array_attrs(array), array.fill_value
        if name == "orbit":  # integer codes with flags, also for a store built with the orbit names as strings
            data, attributes, fill = np.array(schema.ORBIT_CODES, dtype=np.int8), dict(schema.ORBIT_ATTRS), 0
        copy = group.create_array(name, shape=array.shape, dtype=data.dtype, fill_value=fill, chunks=array.shape,
                                  compressors=_read_copy_codecs(), dimension_names=dims, attributes=attributes)
        copy[...] = data
    by_slice: dict[tuple[int, ...], list] = {}
    for tile in plan.tiles:
        by_slice.setdefault((*tile.parameter_index, tile.phase_index), []).append(tile)

    def copy_slice(index: tuple[int, ...]):
        blocks = {}
        for name in SLICE_VARIABLES:
            if name not in created:
                continue
            key = (slice(None), *index) if name == "margin" else index
            block = source[name].with_config({"write_empty_chunks": True})[key]
            created[name].with_config({"write_empty_chunks": True})[key] = block
            blocks[name] = block
        label, steps = blocks["label"], blocks["steps"]
        tiles = {tile.tile_id: atlas_store.digest(label[tile.x_start:tile.x_stop, tile.v_start:tile.v_stop],
                                                  steps[tile.x_start:tile.x_stop, tile.v_start:tile.v_stop])
                 for tile in by_slice[index]}
        slice_id = ".".join(map(str, index))
        margins = ({f"{orbit}/{slice_id}": atlas_store.digest(blocks["margin"][position])
                    for position, orbit in enumerate(ORBIT_NAMES)} if "margin" in blocks else {})
        if (label == schema.LABEL_FILL).any() or (steps == schema.STEPS_FILL).any():
            raise BasinAtlasError(f"slice {slice_id} of {str(store)!r} holds never-written fill values; nothing was "
                                  "published")
        return tiles, margins, slice_id, atlas_store.label_counts(label)

    tile_digests, margin_digests, counts = {}, {}, {}
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for tiles, margins, slice_id, slice_counts in pool.map(copy_slice, _slice_indices(plan.shape)):
            tile_digests.update(tiles)
            margin_digests.update(margins)
            counts[slice_id] = slice_counts
    return tile_digests, margin_digests, counts


def stored_digests(zarr_root: str, plan: TilePlan, storage_options: dict | None = None,
                   threads: int = 4) -> tuple[dict[str, str], dict[str, str]]:
    """Digests of every tile (label + steps) and margin slice decoded from a read copy, one shard per read."""
    group = zarr.open_group(zarr_root, mode="r", storage_options=storage_options)
    by_slice: dict[tuple[int, ...], list] = {}
    for tile in plan.tiles:
        by_slice.setdefault((*tile.parameter_index, tile.phase_index), []).append(tile)

    def one(index):
        slice_id = ".".join(map(str, index))
        tiles, margins = {}, {}
        try:
            label, steps = group["label"][index], group["steps"][index]
            for tile in by_slice[index]:
                tiles[tile.tile_id] = atlas_store.digest(label[tile.x_start:tile.x_stop, tile.v_start:tile.v_stop],
                                                         steps[tile.x_start:tile.x_stop, tile.v_start:tile.v_stop])
        except Exception as error:  # a corrupted shard fails in the codec (crc32c): name it, do not stop
            tiles = {tile.tile_id: f"undecodable: {type(error).__name__}: {error}" for tile in by_slice[index]}
        if "margin" in group:
            try:
                margin = group["margin"][(slice(None), *index)]
                margins = {f"{orbit}/{slice_id}": atlas_store.digest(margin[position])
                           for position, orbit in enumerate(ORBIT_NAMES)}
            except Exception as error:  # noqa: BLE001
                margins = {f"{orbit}/{slice_id}": f"undecodable: {error}" for orbit in ORBIT_NAMES}
        return tiles, margins

    tiles, margins = {}, {}
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for slice_tiles, slice_margins in pool.map(one, _slice_indices(plan.shape)):
            tiles.update(slice_tiles)
            margins.update(slice_margins)
    return tiles, margins


def shard_file(variable: str, tile_id: str) -> str:
    """The file of the read copy (relative to the publication) that holds ``tile_id`` of ``variable``."""
    return f"{ZARR_NAME}/{variable}/c/" + "/".join([*tile_id.split(".")[:6], "0", "0"])


# --------------------------------------------------------------------------------------------------
# Metadata: attributes, DataCite, STAC, the card


def publication_attrs(source_attrs: dict[str, Any], *, version: str, license_id: str,
                      creators: Sequence[Creator], issued: datetime.datetime) -> dict[str, Any]:
    """The read copy's global attributes: the store's, with the publication's licence, creators and history."""
    stamp = issued.isoformat(timespec="seconds")
    attrs = {key: value for key, value in source_attrs.items()
             if key not in ("creator_email", "creator_url", "creator_institution", "creator_type")}
    attrs.update(schema.creator_attributes([(c.name, c.email, f"https://orcid.org/{c.orcid}" if c.orcid else None)
                                            for c in creators]))
    attrs.update({
        "license": license_id,
        "license_url": DATA_LICENSES[license_id],
        "product_version": version,
        "date_issued": stamp,
        "date_modified": stamp,
        "date_metadata_modified": stamp,
    })
    attrs["history"] = schema.append_history(attrs.get("history"), f"published as version {version} "
                                             f"(basin-atlas publish, licence {license_id})", when=issued)
    return attrs


def datacite_record(attrs: dict[str, Any], *, version: str, license_id: str, creators: Sequence[Creator],
                    issued: datetime.datetime, sizes: Sequence[str]) -> dict[str, Any]:
    """The DataCite Metadata Schema 4.5 record (JSON representation) of a publication."""
    def creator(c: Creator) -> dict[str, Any]:
        entry: dict[str, Any] = {"name": c.name, "nameType": "Personal"}
        if c.orcid:
            entry["nameIdentifiers"] = [{"nameIdentifier": f"https://orcid.org/{c.orcid}",
                                         "nameIdentifierScheme": "ORCID", "schemeUri": "https://orcid.org"}]
        return entry

    created = str(attrs.get("date_created", issued.isoformat(timespec="seconds")))
    return {
        "types": {"resourceTypeGeneral": "Dataset", "resourceType": "basin-of-attraction atlas (zarr v3)"},
        "creators": [creator(c) for c in creators],
        "titles": [{"title": str(attrs.get("title", "basin atlas"))}],
        "publisher": {"name": PUBLISHER},
        "publicationYear": str(issued.year),
        "subjects": [{"subject": keyword.strip()} for keyword in str(attrs.get("keywords", "")).split(",")
                     if keyword.strip()],
        "dates": [{"date": created[:10], "dateType": "Created"}, {"date": issued.date().isoformat(), "dateType": "Issued"}],
        "language": "en",
        "alternateIdentifiers": [{"alternateIdentifier": str(attrs.get("id", attrs.get("spec_hash"))),
                                  "alternateIdentifierType": "basin-atlas id"},
                                 {"alternateIdentifier": str(attrs.get("spec_hash")),
                                  "alternateIdentifierType": "basin-atlas spec hash (sha256)"}],
        "relatedIdentifiers": [{"relatedIdentifier": REPOSITORY_URL, "relatedIdentifierType": "URL",
                                "relationType": "IsCompiledBy", "resourceTypeGeneral": "Software"}],
        "sizes": list(sizes),
        "formats": ["application/vnd+zarr", "application/zip"],
        "version": version,
        "rightsList": [{"rights": license_id, "rightsUri": DATA_LICENSES[license_id], "rightsIdentifier": license_id,
                        "rightsIdentifierScheme": "SPDX", "schemeUri": "https://spdx.org/licenses/"}],
        "descriptions": [
            {"description": str(attrs.get("summary", "")), "descriptionType": "Abstract"},
            {"description": str(attrs.get("source", "")), "descriptionType": "Methods"},
        ],
        "schemaVersion": "http://datacite.org/schema/kernel-4",
    }


def validate_datacite(record: dict[str, Any]) -> None:
    """Check ``record`` against the DataCite 4.5 JSON schema shipped in the ``datacite`` package, offline.

    Raises:
        BasinAtlasError: the record is invalid (with the first error).
    """
    import importlib.resources

    import jsonschema

    text = (importlib.resources.files("datacite") / "schemas/datacite-v4.5.json").read_text(encoding="utf-8")
    schema_document = json.loads(text)
    validator_class = jsonschema.validators.validator_for(schema_document)
    errors = sorted(validator_class(schema_document, format_checker=validator_class.FORMAT_CHECKER)
                    .iter_errors(record), key=str)
    if errors:
        raise BasinAtlasError(f"datacite.json is not valid DataCite 4.5: {errors[0].message} at "
                              f"{'/'.join(map(str, errors[0].absolute_path))!r}")


def _dimension_type(dim: str) -> str:
    return "parameter" if dim in schema.PARAMETER_DIMS else {"phase": "switching-phase", "x": "state", "v": "state"}[dim]


def stac_collection(attrs: dict[str, Any], coords: dict[str, np.ndarray], *, license_id: str,
                    creators: Sequence[Creator], issued: datetime.datetime, has_zip: bool) -> dict[str, Any]:
    """The STAC Collection (with the datacube extension) of a publication, built with pystac, as a dict.

    The atlas is not geospatial: the spatial extent is the whole globe (STAC requires one), and
    its axes are non-spatial datacube dimensions.
    """
    import pystac
    from pystac.extensions.datacube import DatacubeExtension, Dimension, Variable

    collection = pystac.Collection(
        id=str(attrs.get("id", "basin-atlas")),
        title=str(attrs.get("title", "")),
        description=str(attrs.get("summary", "")),
        extent=pystac.Extent(pystac.SpatialExtent([[-180.0, -90.0, 180.0, 90.0]]),
                             pystac.TemporalExtent([[issued, issued]])),
        license=license_id,
        keywords=[k.strip() for k in str(attrs.get("keywords", "")).split(",") if k.strip()],
        providers=[pystac.Provider(c.name, roles=[pystac.ProviderRole.PRODUCER]) for c in creators],
    )
    cube = DatacubeExtension.ext(collection, add_if_missing=True)
    dimensions = {}
    for dim in schema.DIMS:
        values = np.asarray(coords[dim], dtype=np.float64)
        entry = {"type": _dimension_type(dim), "description": schema.COORDINATE_ATTRS[dim]["long_name"],
                 "unit": schema.COORDINATE_ATTRS[dim].get("units", "1")}
        if values.size > 16:
            entry.update(extent=[float(values[0]), float(values[-1])],
                         step=float((values[-1] - values[0]) / (values.size - 1)))
        else:
            entry["values"] = [float(value) for value in values]
        dimensions[dim] = Dimension(entry)
    dimensions["orbit"] = Dimension({"type": "orbit", "description": schema.COORDINATE_ATTRS["orbit"]["long_name"],
                                     "values": list(ORBIT_NAMES)})
    cube.dimensions = dimensions
    cube.variables = {
        "label": Variable({"type": "data", "dimensions": list(schema.DIMS), "description": schema.LABEL_ATTRS["long_name"],
                           "values": sorted(LABEL_NAMES)}),
        "steps": Variable({"type": "data", "dimensions": list(schema.DIMS), "unit": "1",
                           "description": schema.STEPS_ATTRS["long_name"]}),
        "margin": Variable({"type": "data", "dimensions": ["orbit", *schema.DIMS], "unit": "1",
                            "description": schema.MARGIN_ATTRS["long_name"]}),
    }
    collection.add_asset("zarr", pystac.Asset(f"../{ZARR_NAME}", title="read copy (zarr v3, consolidated)",
                                              media_type="application/vnd+zarr", roles=["data"]))
    if has_zip:
        collection.add_asset("zip", pystac.Asset(f"../{ZIP_NAME}", title="read copy as one zip",
                                                 media_type="application/zip", roles=["data"]))
    collection.add_asset("card", pystac.Asset(f"../{CARD_NAME}", title="data card", media_type="text/markdown",
                                              roles=["metadata"]))
    collection.add_asset("datacite", pystac.Asset(f"../{DATACITE_NAME}", title="DataCite 4.5 record",
                                                  media_type="application/json", roles=["metadata"]))
    payload = collection.to_dict(include_self_link=False, transform_hrefs=False)
    payload["links"] = [link for link in payload.get("links", []) if link.get("rel") != "root"]
    return payload


def validate_stac(collection: dict[str, Any]) -> None:
    """Validate a STAC Collection and each extension it declares against schemas shipped in pystac, offline.

    Raises:
        BasinAtlasError: invalid, or it declares an extension whose schema is not bundled.
    """
    import importlib.resources

    import jsonschema
    from pystac.validation.local_validator import get_local_schema_cache
    from referencing import Registry, Resource
    from referencing.jsonschema import DRAFT7

    cache = get_local_schema_cache()
    extensions = importlib.resources.files("pystac.extensions") / "json-schema"
    for uri in collection.get("stac_extensions", []):
        match = re.fullmatch(r"https://stac-extensions\.github\.io/([\w-]+)/(v[\d.]+)/schema\.json", uri)
        path = extensions / match[1] / f"{match[2]}.json" if match else None
        if path is None or not path.is_file():
            raise BasinAtlasError(f"the STAC extension {uri!r} has no bundled schema to validate offline")
        cache[uri] = json.loads(path.read_text(encoding="utf-8"))
    registry = Registry().with_resources((uri, Resource.from_contents(document, default_specification=DRAFT7))
                                         for uri, document in cache.items())
    core = next(uri for uri in cache if uri.endswith("collection-spec/json-schema/collection.json"))
    for uri in [core, *collection.get("stac_extensions", [])]:
        validator_class = jsonschema.validators.validator_for(cache[uri], default=jsonschema.Draft7Validator)
        errors = sorted(validator_class(cache[uri], registry=registry).iter_errors(collection), key=str)
        if errors:
            raise BasinAtlasError(f"stac/collection.json is not valid against {uri}: {errors[0].message}")


def _basin_figures(zarr_root: Path, plan: TilePlan, figures_dir: Path) -> list[tuple[str, str]]:
    """PNG basin maps of the first :data:`MAX_FIGURES` slices: (slice id, path relative to the card)."""
    import xarray as xr

    from ..atlas.plots import plot_basins

    figures_dir.mkdir(parents=True, exist_ok=True)
    dataset = xr.open_zarr(str(zarr_root), consolidated=True, chunks=None)
    written = []
    for grid_slice in plan.slices()[:MAX_FIGURES]:
        basin = dataset.label.isel(dict(zip(schema.DIMS[:6], (*grid_slice.parameter_index, grid_slice.phase_index))))
        figure = plot_basins(basin.load())
        name = f"{FIGURES_DIR}/basins-{grid_slice.slice_id}.png"
        figure.savefig(figures_dir.parent / name, dpi=110)
        written.append((grid_slice.slice_id, name))
    return written


def _slice_description(spec, plan: TilePlan, slice_id: str) -> str:
    index = [int(part) for part in slice_id.split(".")]
    parts = []
    for dim, position in zip(schema.DIMS[:6], index):
        values = spec.phases if dim == "phase" else spec.axis_values(dim)
        if len(values) > 1:
            parts.append(f"{dim}={values[position]:g}")
    return ", ".join(parts) or "the only slice"


def data_card(attrs: dict[str, Any], spec, plan: TilePlan, *, version: str, license_id: str,
              creators: Sequence[Creator], issued: datetime.datetime, counts: dict[str, list[int]],
              figures: Sequence[tuple[str, str]], checks: Sequence[str], has_zip: bool) -> str:
    """The publication's README.md."""
    codes = sorted(LABEL_NAMES)
    lines = [f"# {attrs.get('title')} (version {version})", "", str(attrs.get("summary", "")), "",
             "## What it is", "",
             f"A zarr v3 atlas ({ZARR_NAME}{' and ' + ZIP_NAME if has_zip else ''}) of the orbit reached from every "
             "grid state (x, v) at the switching instant, per switching phase and model parameters. "
             "Variables: `label` (int8, MODEL.md section 4 codes, CF flags), `steps` (int16, impact index of the "
             "decision), `margin` (int8, per orbit: Chebyshev distance in cells to the basin edge), and the orbit "
             "catalogue (`orbit_*`).", "",
             "| axis | points | first | last | units |", "|---|---|---|---|---|"]
    for dim in schema.DIMS:
        values = spec.phases if dim == "phase" else (spec.x() if dim == "x" else spec.v() if dim == "v"
                                                      else spec.axis_values(dim))
        values = np.asarray(values, dtype=np.float64)
        lines.append(f"| {dim} | {values.size} | {values[0]:.6g} | {values[-1]:.6g} | "
                     f"{schema.COORDINATE_ATTRS[dim].get('units', '1')} |")
    lines += ["", "## How it was computed", "",
              f"- Model: MODEL.md of basin-atlas; the full spec is the `spec_toml` attribute, spec hash "
              f"`{attrs.get('spec_hash')}`.",
              f"- Simulation: at most {spec.settings.max_impacts if hasattr(spec.settings, 'max_impacts') else '?'} "
              f"impacts per state, orbit tolerance {getattr(spec.settings, 'orbit_tolerance', '?')}, height limit "
              f"{getattr(spec.settings, 'height_limit', '?')} m, rest interval {getattr(spec.settings, 'rest_interval', '?')} s.",
              f"- Code: basin-atlas {attrs.get('basin_atlas_version')}, kernels fingerprint "
              f"`{attrs.get('kernels_fingerprint')}` (strict IEEE arithmetic: bit-identical on every machine).",
              f"- {len(plan.tiles)} tiles in {len(plan.slices())} slices; history:", "", "```",
              str(attrs.get("history", "")), "```", "",
              "## How it was validated", ""]
    lines += [f"- {check}" for check in checks]
    lines += ["", "## Label fractions per slice", "",
              "| slice | " + " | ".join(LABEL_NAMES[code] for code in codes) + " |",
              "|---|" + "---|" * len(codes)]
    for slice_id, slice_counts in sorted(counts.items()):
        total = max(sum(slice_counts), 1)
        lines.append(f"| {slice_id} ({_slice_description(spec, plan, slice_id)}) | "
                     + " | ".join(f"{slice_counts[code + 1] / total:.4f}" for code in codes) + " |")
    if figures:
        lines += ["", "## Basins", ""]
        lines += [f"![basins of slice {slice_id}]({path})" for slice_id, path in figures]
    lines += ["", "## Open it", "", "```python", "import xarray as xr",
              f'atlas = xr.open_zarr("{ZARR_NAME}")   # or an https:// or s3:// URL of it',
              "basin = atlas.label[0, 0, 0, 0, 0, 0].load()  # first (x, v) slice; .sel(phase=..., restitution=...)",
              "```", "", "## How to cite", "",
              f"{'; '.join(c.name for c in creators)} ({issued.year}). *{attrs.get('title')}*, version {version}. "
              f"{PUBLISHER}. Dataset, licence {license_id} ({DATA_LICENSES[license_id]}). "
              "Computed with basin-atlas after T. Sutter, A Dynamical Approach to Create Different Juggling Patterns "
              "Using Chaos, ETH Zurich, 2010.", "",
              f"Files: `{MANIFEST_NAME}` (`sha256sum -c {MANIFEST_NAME}`), `{DATACITE_NAME}` (DataCite 4.5), "
              f"`{STAC_NAME}` (STAC with the datacube extension). `basin-atlas verify DIR` re-checks all of it.", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Files, manifest, publish


def _sha256_file(path: Path) -> str:
    hasher = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            hasher.update(block)
    return hasher.hexdigest()


def _files_below(root: Path) -> list[str]:
    return sorted(path.relative_to(root).as_posix() for path in root.rglob("*") if path.is_file())


def write_manifest(root: Path) -> list[str]:
    """Write ``MANIFEST.sha256`` (``sha256sum -c`` format) over every other file below ``root``; return them."""
    files = [name for name in _files_below(root) if name != MANIFEST_NAME]
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        hashes = list(pool.map(lambda name: _sha256_file(root / name), files))
    text = "".join(f"{digest}  {name}\n" for digest, name in zip(hashes, files))
    temporary = root / (MANIFEST_NAME + ".tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, root / MANIFEST_NAME)
    return files


def _zip_directory(source: Path, target: Path) -> None:
    # Stored, not deflated: chunks are already compressed, and a stored member can be range-read.
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name in _files_below(source):
            archive.write(source / name, name)


def _target(out: str | Path, storage_options: dict | None):
    """(filesystem, root path) of the publication target; the local filesystem for a path.

    A local path is resolved (symlinks too: :func:`_check_out` compares it with the store's resolved path).
    """
    return StoreLocation.of(out if is_url(out) else Path(out).resolve(), storage_options).filesystem()


def _check_out(filesystem, root: str, out: str, overwrite: bool, store: str) -> None:
    if not is_url(out):
        resolved, store_root = Path(root), Path(store).resolve()
        if resolved == store_root or store_root in resolved.parents or resolved in store_root.parents:
            raise BasinAtlasError(f"--out {out!r} overlaps the store {store!r}; a publication never changes its store. "
                                  "Choose a directory outside it")
        if resolved.exists() and not resolved.is_dir():
            raise BasinAtlasError(f"--out {out!r} is a file; give a directory (new or empty, or --overwrite)")
    if filesystem.exists(root) and filesystem.ls(root, detail=False):
        if not overwrite:
            raise BasinAtlasError(f"--out {out!r} is not empty; choose a new or empty directory, or pass --overwrite "
                                  "to replace what it holds")


def publish(store: str | Path, out: str | Path, *, zip_copy: bool = False, version: str = "1.0.0",
            license: str = DEFAULT_LICENSE, creators: Iterable[str | Creator] = (), overwrite: bool = False,
            figures: bool = True, storage_options: dict | None = None) -> PublishReport:
    """Publish the finished, verified atlas ``store`` into ``out`` (a directory or an ``s3://`` URL).

    Args:
        store: a finalized build store (local directory).
        out: the publication directory (new or empty unless ``overwrite``) or an fsspec URL.
        zip_copy: also write ``atlas.zarr.zip``.
        version: the dataset version label.
        license: SPDX id of the data licence (:data:`DATA_LICENSES`).
        creators: at least one ``"Name <ORCID or e-mail>"`` (or :class:`Creator`).
        overwrite: replace a non-empty ``out``.
        figures: draw the card's basin figures (matplotlib).
        storage_options: fsspec options for a URL ``out`` (endpoint, credentials; or the environment).

    Raises:
        BasinAtlasError: bad licence, creator or version; an incomplete, unfinalized or altered store;
            a non-empty ``out`` without ``overwrite``.
    """
    from .verify import store_status, verify_store

    started = time.perf_counter()
    license_id, version = check_license(license), _check_version(version)
    creators = [c if isinstance(c, Creator) else parse_creator(c) for c in creators]
    if not creators:
        raise BasinAtlasError("publish needs at least one --creator \"Name <ORCID or e-mail>\": a citable dataset "
                              "names who made it")
    filesystem, root = _target(out, storage_options)
    _check_out(filesystem, root, str(out), overwrite, str(store))
    status = store_status(store)
    if status.missing or not status.finalized:
        raise BasinAtlasError(f"store {str(store)!r} is incomplete ({len(status.missing)} of {len(status.plan.tiles)} "
                              f"tiles missing{', not finalized' if not status.finalized else ''}); finish it with "
                              "basin-atlas build, then publish")
    report = verify_store(store)
    if not report.ok:
        raise BasinAtlasError(f"store {str(store)!r} does not verify ({len(report.missing)} missing, "
                              f"{len(report.altered)} altered tiles, problems: {list(report.problems)[:3]}); "
                              "run basin-atlas verify on it; only a store that verifies is published")
    issued = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    source_attrs = atlas_store.read_root_attrs(store)
    attrs = publication_attrs(source_attrs, version=version, license_id=license_id, creators=creators, issued=issued)
    if is_url(out):
        staging = Path(tempfile.mkdtemp(prefix="basin-atlas-publish-"))
    else:
        Path(root).parent.mkdir(parents=True, exist_ok=True)
        staging = Path(root).with_name(f".{Path(root).name}.{uuid.uuid4().hex[:8]}.publishing")
        staging.mkdir()
    try:
        figure_seconds = _stage(store, staging, status, attrs, version=version, license_id=license_id,
                                creators=creators, issued=issued, zip_copy=zip_copy, figures=figures)
        files = _install(staging, filesystem, root, str(out), overwrite)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    seconds = time.perf_counter() - started
    logger.info("published %s into %s in %.2f s (%.2f s of figures)", store, out, seconds, figure_seconds)
    return PublishReport(str(out), tuple(files), len(status.plan.tiles), seconds, figure_seconds)


def _stage(store, staging: Path, status, attrs, *, version, license_id, creators, issued, zip_copy, figures) -> float:
    """Write the whole publication into ``staging``; the manifest last. Returns the seconds spent on figures."""
    plan, spec = status.plan, status.spec
    zarr_root = staging / ZARR_NAME
    tiles, margins, counts = write_read_copy(store, zarr_root, plan, attrs)
    atlas_store.write_json_atomically(zarr_root / atlas_store.TILE_HASHES_NAME, {
        "spec_hash": spec.spec_hash, "algorithm": "pipeline.store.digest: sha256 over dtype, shape and little-endian "
        "bytes of label then steps", "tiles": tiles, "margin": margins or None})
    _consolidate(zarr_root)
    found_tiles, found_margins = stored_digests(str(zarr_root), plan)
    if found_tiles != tiles or found_margins != margins:
        bad = sorted(k for k in {**tiles, **margins} if {**found_tiles, **found_margins}.get(k) != {**tiles, **margins}[k])
        raise BasinAtlasError(f"the read copy differs from the store in {bad[:5]}; nothing was published")
    checks = [
        f"`basin-atlas verify` of the build store: all {len(plan.tiles)} tiles present and equal to their recorded "
        "SHA-256 digests (label and steps), every margin slice equal to its recorded digest.",
        f"The read copy decodes to the same values: the digests of all {len(plan.tiles)} tiles and "
        f"{len(margins)} margin slices, recomputed from the copy, equal those of the store "
        f"(`{ZARR_NAME}/{atlas_store.TILE_HASHES_NAME}`).",
        "No grid point holds a never-written fill value.",
        "Every chunk and every shard index carries a crc32c checksum; the metadata are consolidated.",
        f"`{DATACITE_NAME}` validates against the DataCite 4.5 JSON schema and `{STAC_NAME}` against the STAC 1.1 "
        "collection and datacube 2.2 schemas (offline).",
    ]
    figure_started = time.perf_counter()
    drawn = _basin_figures(zarr_root, plan, staging / FIGURES_DIR) if figures else []
    figure_seconds = time.perf_counter() - figure_started
    if zip_copy:
        _zip_directory(zarr_root, staging / ZIP_NAME)
    sizes = [f"{sum(p.stat().st_size for p in zarr_root.rglob('*') if p.is_file())} bytes ({ZARR_NAME})",
             f"{int(np.prod(plan.shape))} grid points"]
    record = datacite_record(attrs, version=version, license_id=license_id, creators=creators, issued=issued,
                             sizes=sizes)
    validate_datacite(record)
    (staging / DATACITE_NAME).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    coords = {**spec.parameter_axes(), "phase": spec.phases, "x": spec.x(), "v": spec.v()}
    collection = stac_collection(attrs, coords, license_id=license_id, creators=creators, issued=issued,
                                 has_zip=zip_copy)
    validate_stac(collection)
    (staging / "stac").mkdir()
    (staging / STAC_NAME).write_text(json.dumps(collection, indent=2) + "\n", encoding="utf-8")
    card = data_card(attrs, spec, plan, version=version, license_id=license_id, creators=creators, issued=issued,
                     counts=counts, figures=drawn, checks=checks, has_zip=zip_copy)
    (staging / CARD_NAME).write_text(card, encoding="utf-8")
    write_manifest(staging)
    return figure_seconds


def _consolidate(zarr_root: Path) -> None:
    with ignoring_build_files(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Consolidated metadata is currently not part", UserWarning)
        zarr.consolidate_metadata(str(zarr_root), zarr_format=3)


def _install(staging: Path, filesystem, root: str, out: str, overwrite: bool) -> list[str]:
    """Move the staged publication into place; the manifest arrives last. Returns its files."""
    files = _files_below(staging)
    if not is_url(out):
        target = Path(root)
        old = None
        if target.exists() and any(target.iterdir()):
            old = target.with_name(f".{target.name}.{uuid.uuid4().hex[:8]}.replaced")
            os.rename(target, old)
        elif target.exists():
            target.rmdir()
        os.rename(staging, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return files
    if overwrite and filesystem.exists(root):
        filesystem.rm(root, recursive=True)
    for name in files:
        if name != MANIFEST_NAME:
            filesystem.put_file(str(staging / name), f"{root}/{name}")
    filesystem.put_file(str(staging / MANIFEST_NAME), f"{root}/{MANIFEST_NAME}")
    return files


# --------------------------------------------------------------------------------------------------
# Verify a publication


@dataclasses.dataclass(frozen=True)
class PublicationReport:
    """Result of :func:`verify_publication`; the same fields as ``pipeline.verify.VerifyReport``.

    ``missing``, ``altered`` and ``problems`` name files (``"file README.md"``) and tiles
    (``"tile 0.0.0.0.0.0.1.0"``); ``extra`` lists files that the manifest does not.
    """

    store: str
    tiles_total: int
    reference: str
    files_total: int = 0
    missing: tuple[str, ...] = ()
    altered: dict[str, str] = dataclasses.field(default_factory=dict)
    extra: tuple[str, ...] = ()
    problems: tuple[str, ...] = ()
    item_prefix = ""

    @property
    def ok(self) -> bool:
        return not (self.missing or self.altered or self.extra or self.problems)


def is_publication(location: str | Path, storage_options: dict | None = None) -> bool:
    """Whether ``location`` looks like a publication directory (a manifest or ``atlas.zarr`` and no root zarr.json)."""
    try:
        filesystem, root = _target(location, storage_options)
        if filesystem.exists(f"{root}/zarr.json"):
            return False
        return filesystem.exists(f"{root}/{MANIFEST_NAME}") or filesystem.exists(f"{root}/{ZARR_NAME}/zarr.json")
    except (BasinAtlasError, OSError):
        return False


def verify_publication(location: str | Path, storage_options: dict | None = None) -> PublicationReport:
    """Check a publication: every manifest line, files missing from or extra to it, and every tile's digest."""
    filesystem, root = _target(location, storage_options)
    missing, extra, problems, altered = [], [], [], {}
    manifest_path = f"{root}/{MANIFEST_NAME}"
    listed: dict[str, str] = {}
    if not filesystem.exists(manifest_path):
        problems.append(f"{MANIFEST_NAME} is missing: this is no complete publication (an interrupted publish "
                        "writes it last)")
    else:
        for number, line in enumerate(filesystem.cat_file(manifest_path).decode("utf-8").splitlines(), start=1):
            match = re.fullmatch(r"([0-9a-f]{64})  (\S.*)", line)
            if match is None:
                problems.append(f"{MANIFEST_NAME} line {number} is malformed: {line[:80]!r}")
            else:
                listed[match[2]] = match[1]
    try:
        present = sorted(path[len(root) + 1:] for path in filesystem.find(root) if path != manifest_path)
    except Exception:  # noqa: BLE001 - HTTP has no listing (403, 404): only the manifest's files are checked
        present = None

    def check(name: str) -> tuple[str, str | None]:
        path = f"{root}/{name}"
        if not filesystem.exists(path):
            return name, "missing"
        hasher = hashlib.sha256()
        with filesystem.open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                hasher.update(block)
        return name, None if hasher.hexdigest() == listed[name] else "sha256 differs from MANIFEST.sha256"

    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        for name, why in pool.map(check, sorted(listed)):
            if why == "missing":
                missing.append(f"file {name}")
            elif why:
                altered[f"file {name}"] = why
    if present is not None:
        extra = [f"file {name}" for name in present if name not in listed and not name.endswith("/")]
    tiles_total = 0
    zarr_root = f"{root}/{ZARR_NAME}"
    if filesystem.exists(f"{zarr_root}/zarr.json"):
        tiles_total = _verify_tiles(location, zarr_root, filesystem, storage_options, altered, problems)
    else:
        problems.append(f"{ZARR_NAME}/zarr.json is missing: no read copy")
    return PublicationReport(str(location), tiles_total, MANIFEST_NAME + " and " + f"{ZARR_NAME}/"
                             + atlas_store.TILE_HASHES_NAME, len(listed), tuple(missing), altered, tuple(extra),
                             tuple(problems))


def _verify_tiles(location, zarr_root, filesystem, storage_options, altered, problems) -> int:
    try:
        attrs = json.loads(filesystem.cat_file(f"{zarr_root}/zarr.json"))["attributes"]
        spec = parse_spec(attrs["spec_toml"], source=f"{location} spec_toml attribute")
        hashes = json.loads(filesystem.cat_file(f"{zarr_root}/{atlas_store.TILE_HASHES_NAME}"))
    except Exception as error:  # noqa: BLE001 - an edited or missing metadata file is a finding, not a crash
        problems.append(f"the read copy's metadata cannot be read ({type(error).__name__}: {error})")
        return 0
    if attrs.get("spec_hash") != spec.spec_hash or hashes.get("spec_hash") != spec.spec_hash:
        problems.append("the read copy's spec_hash, spec_toml and tile hashes disagree: the attributes were edited")
    plan = TilePlan.from_spec(spec)
    if is_url(location):
        found_tiles, found_margins = stored_digests(f"{str(location).rstrip('/')}/{ZARR_NAME}", plan, storage_options)
    else:
        found_tiles, found_margins = stored_digests(zarr_root, plan)
    for tile_id, found in sorted(found_tiles.items()):
        if found != hashes["tiles"].get(tile_id):
            why = found if found.startswith("undecodable") else "hash differs"
            altered[f"tile {tile_id}"] = f"{why} (in {shard_file('label', tile_id)} or {shard_file('steps', tile_id)})"
    for margin_id, found in sorted(found_margins.items()):
        if found != (hashes.get("margin") or {}).get(margin_id):
            altered[f"margin {margin_id}"] = "hash differs"
    return len(plan.tiles)
