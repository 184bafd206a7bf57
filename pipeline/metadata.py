"""The store's zarr metadata: the template written once, the margin array, root attributes, consolidation.

Public zarr (``zarr.create_group``, ``Group.create_array``, ``zarr.consolidate_metadata``) is the
reference path for each job here. Two jobs have one faster path each, measured by
benchmarks/chunk_io.py and proven byte-identical to public zarr by tests/test_chunk_io.py:

- :func:`write_template` through :func:`encode_template`: every document and data chunk of the
  template encoded in this thread from zarr's own metadata classes, then written as whole files
  (public path: :func:`create_template`);
- :func:`consolidate`: the consolidated root ``zarr.json`` assembled from the arrays' own
  metadata documents and written once (public path: :func:`consolidate_through_zarr`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import warnings
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from ..atlas.excitation_schema import branch_catalogue_variables, excitation_attributes
from ..atlas.schema import append_history as history_line
from ..atlas.schema import catalogue_variables, global_attributes, margin_array, template_arrays
from ..atlas.stores import StoreLocation, ignoring_build_files
from .chunks import ChunkCodec
from .objects import get_objects, put_objects, read_store_file, write_store_file, write_text_atomically
from .plan import TilePlan
from .spec import AtlasSpec

try:  # zarr 3.1's metadata classes, for encode_template; another zarr takes the public path
    from zarr.core.array import AsyncArray, _parse_chunk_encoding_v3
    from zarr.core.buffer import default_buffer_prototype
    from zarr.core.dtype import parse_dtype
    from zarr.core.group import GroupMetadata
except ImportError:  # pragma: no cover - depends on the installed zarr
    AsyncArray = None

__all__ = [
    "REMOTE_ASYNC_CONCURRENCY",
    "TemplateContents",
    "add_margin_array",
    "append_history",
    "atlas_catalogue",
    "consolidate",
    "consolidate_through_zarr",
    "create_template",
    "encode_template",
    "initialize_store",
    "open_group",
    "read_root_attrs",
    "template_contents",
    "write_template",
]

logger = logging.getLogger(__name__)

#: The driver's concurrency for its own metadata passes over an object store (latency-bound, not CPU-bound).
REMOTE_ASYNC_CONCURRENCY = 32


def initialize_store(store, spec: AtlasSpec, plan: TilePlan, catalogues: dict, certificates: dict | None = None, *,
                     beside_build_files: bool = False, margin: bool = True) -> dict[str, dict]:
    """Write the atlas template once (``mode="w-"``): coordinates, catalogue, attributes, encodings.

    ``certificates``: parameter index -> ``kernels.orbit_certificates(...)`` (classification
    "certified"), stored in the ``orbit_certificate_*`` variables; None stores "not certified".
    ``beside_build_files``: an object store that already holds this build's lock and ledger
    marker, and nothing else (checked by the driver under the lock). With ``margin`` the (empty)
    derived ``margin`` array is created too, so finalize need not add it.

    Returns:
        array name -> its metadata (the parsed ``zarr.json``), for :func:`consolidate`.

    Raises:
        zarr.errors.ContainsGroupError: if an atlas already exists there; it is never overwritten.
    """
    where = StoreLocation.of(store)
    if read_store_file(where, "zarr.json") is not None:
        raise zarr.errors.ContainsGroupError(f"a zarr group already exists at {where.url!r}; it is never overwritten")
    members = write_template(where, template_contents(spec, plan, catalogues, certificates, margin=margin))
    logger.info("initialized atlas template %s (spec hash %s)", where.url, spec.spec_hash[:12])
    return members


@dataclasses.dataclass(frozen=True)
class TemplateContents:
    """What the template holds: the root attributes, each array's ``create_array`` arguments, the arrays' data."""

    attrs: dict[str, Any]
    arrays: list[dict[str, Any]]
    #: array name -> its values (the coordinates and the catalogue); the tile arrays have none.
    data: dict[str, np.ndarray]


def template_contents(spec: AtlasSpec, plan: TilePlan, catalogues: dict, certificates: dict | None = None, *,
                      margin: bool = True) -> TemplateContents:
    """The template of ``spec`` cut by ``plan`` (see :func:`initialize_store` for the arguments)."""
    coords = spec.coordinates()
    attrs = global_attributes(title=spec.title, spec_toml=spec.to_toml(), spec_hash=spec.spec_hash,
                              classification=spec.settings.classification,
                              design_restitution=spec.parameters.design_restitution)
    catalogue = atlas_catalogue(spec, catalogues, certificates)
    excitation = spec.excitation is not None
    if excitation:
        attrs.update(excitation_attributes(spec.excitation, spec.paddle))
    template = template_arrays(coords, plan.chunks, catalogue, plan.orbits if excitation else None)
    arrays = [array.create_arguments() for array in template]
    if margin:
        arrays.append(margin_array(plan.shape, plan.chunks, len(plan.orbits), plan.dims))
    return TemplateContents(attrs, arrays, {array.name: array.data for array in template if array.data is not None})


def atlas_catalogue(spec: AtlasSpec, catalogues, certificates: dict | None = None) -> dict:
    """The catalogue variables of ``spec``'s atlas from :func:`.initialize.template_catalogues`'s result.

    The thesis designs: ``atlas.schema.catalogue_variables``; an [excitation] atlas (MODEL.md 10):
    its branches' (``catalogues`` is ``spec.branches``), ``atlas.excitation_schema.branch_catalogue_variables``.
    """
    lengths = [len(values) for values in spec.parameter_axes().values()]
    if spec.excitation is not None:
        return branch_catalogue_variables(catalogues, spec.branch_path(), spec.parameter_dims, lengths)
    return catalogue_variables(catalogues, lengths, certificates)


def write_template(store, contents: TemplateContents) -> dict[str, dict]:
    """Write the template's files from :func:`encode_template`, else through :func:`create_template`: the same bytes.

    Locally the files are plain file writes (the driver writes a local template into a staging
    directory and renames it); on an object store they go out as one concurrent batch of whole
    objects (the driver's template ledger record, written after this returns, says it is complete).

    Returns:
        array name -> its metadata (the parsed ``zarr.json``).
    """
    where = StoreLocation.of(store)
    encoded = encode_template(contents)
    if encoded is None:
        return create_template(where, contents)
    if where.remote:
        put_objects(where, encoded)
    else:
        directories = set()
        for key, document in encoded.items():
            path = Path(where.url) / key
            if path.parent not in directories:
                path.parent.mkdir(parents=True, exist_ok=True)
                directories.add(path.parent)
            path.write_bytes(document)
    return {key[:-len("/zarr.json")]: json.loads(document) for key, document in encoded.items()
            if key.endswith("/zarr.json") and key.count("/") == 1}


def create_template(store, contents: TemplateContents) -> dict[str, dict]:
    """Create the template through public zarr: the root group, each array, each array's data.

    Every chunk is written, even one equal to the fill value (an all-NaN certificate).

    Returns:
        array name -> its metadata (the parsed ``zarr.json``, read back).
    """
    where = StoreLocation.of(store)
    group = zarr.create_group(store=where.zarr_store(), attributes=contents.attrs, zarr_format=3, overwrite=False)
    for arguments in contents.arrays:
        array = group.create_array(**arguments, config={"write_empty_chunks": True})
        if arguments["name"] in contents.data:
            array[...] = contents.data[arguments["name"]]
    names = [arguments["name"] for arguments in contents.arrays]
    documents = get_objects(where, [f"{name}/zarr.json" for name in names])
    return {name: json.loads(document) for name, document in sorted(zip(names, documents))}


def encode_template(contents: TemplateContents) -> dict[str, bytes] | None:
    """The template's files (store-relative key -> bytes) encoded in this thread; None where not possible.

    The metadata documents are zarr's own (``ArrayV3Metadata`` as ``init_array`` builds it,
    serialized by zarr) and each array's one data chunk is encoded by :class:`ChunkCodec` from
    that metadata, without a round trip through zarr's I/O loop per array. These are zarr
    internals, so any failure (another zarr version) returns None and the caller takes
    :func:`create_template`.
    """
    if AsyncArray is None:
        return None
    try:
        prototype = default_buffer_prototype()
        encoded = {"zarr.json": GroupMetadata(attributes=contents.attrs).to_buffer_dict(prototype)["zarr.json"].to_bytes()}
        dtypes: dict = {}  # zarr's dtype registry lookup is slow; the template has three dtypes
        for arguments in contents.arrays:
            native = np.dtype(arguments["dtype"])
            dtype = dtypes.get(native) or dtypes.setdefault(native, parse_dtype(native, zarr_format=3))
            filters, serializer, compressors = _parse_chunk_encoding_v3(
                compressors=arguments.get("compressors", "auto"), filters="auto", serializer="auto", dtype=dtype)
            metadata = AsyncArray._create_metadata_v3(
                shape=tuple(arguments["shape"]), dtype=dtype, fill_value=arguments["fill_value"],
                chunk_shape=tuple(arguments["chunks"]), chunk_key_encoding={"name": "default", "separator": "/"},
                codecs=(*filters, serializer, *compressors), dimension_names=arguments.get("dimension_names"),
                attributes=arguments.get("attributes"))
            name = arguments["name"]
            document = metadata.to_buffer_dict(prototype)["zarr.json"].to_bytes()
            encoded[f"{name}/zarr.json"] = document
            if name in contents.data:
                values = np.asarray(contents.data[name])
                codec = ChunkCodec.from_metadata(name, json.loads(document), single_chunk=True)
                if codec is None or tuple(arguments["chunks"]) != values.shape:
                    return None
                encoded[f"{name}/{codec.key((0,) * values.ndim)}"] = codec.encode_whole(values)
        return encoded
    except Exception as error:  # noqa: BLE001 - zarr internals changed: the public path gives the same store
        logger.debug("template through public zarr (%s: %s)", type(error).__name__, error)
        return None


def add_margin_array(store, plan: TilePlan) -> None:
    """Add the (empty) derived ``margin`` array to an initialized store, unless it is there already."""
    group = zarr.open_group(StoreLocation.of(store).zarr_store(), mode="r+", use_consolidated=False)
    if "margin" not in group:
        group.create_array(**margin_array(plan.shape, plan.chunks, len(plan.orbits), plan.dims))


def open_group(store):
    """The store's root group as readers open it (consolidated metadata when present)."""
    with ignoring_build_files():
        return zarr.open_group(StoreLocation.of(store).zarr_store(), mode="r")


def read_root_attrs(store) -> dict[str, Any]:
    """The store's global attributes, read from the root group's own metadata (not the consolidated copy)."""
    return dict(zarr.open_group(StoreLocation.of(store).zarr_store(), mode="r", use_consolidated=False).attrs)


def append_history(store, what: str) -> None:
    """Append one line to the store's ``history`` attribute (:func:`atlas.schema.append_history`)."""
    group = zarr.open_group(StoreLocation.of(store).zarr_store(), mode="r+", use_consolidated=False)
    group.attrs.update({"history": history_line(group.attrs.get("history"), what)})


def consolidate(store, history: str | None = None, *, members: dict[str, dict] | None = None) -> None:
    """Consolidate the metadata, first appending ``history`` (one line) if given; the last write of a build.

    The consolidated root ``zarr.json`` is assembled from the arrays' own metadata and written
    once, without opening every array through zarr's I/O loop. A directory store reads its
    arrays' ``zarr.json`` files (and writes through a fsynced temporary and a rename); an object
    store uses ``members`` (array name -> metadata, what :func:`initialize_store` returned when
    this run wrote the template): one GET and one PUT. An object store without ``members`` goes
    through :func:`consolidate_through_zarr`.
    """
    where = StoreLocation.of(store)
    if not where.remote:
        root = Path(where.url)
        found = {}
        for child in sorted(os.scandir(root), key=lambda entry: entry.name):
            member = os.path.join(child.path, "zarr.json")
            if child.is_dir() and os.path.isfile(member):
                with open(member, encoding="utf-8") as handle:
                    found[child.name] = json.load(handle)
        metadata = json.loads((root / "zarr.json").read_text(encoding="utf-8"))
        write_text_atomically(root / "zarr.json", _consolidated_document(metadata, history, found))
        return
    if members is not None:
        metadata = json.loads(read_store_file(where, "zarr.json"))
        write_store_file(where, "zarr.json", _consolidated_document(metadata, history, dict(sorted(members.items()))))
        return
    consolidate_through_zarr(where, history)


def consolidate_through_zarr(store, history: str | None = None) -> None:
    """:func:`consolidate` through public zarr: :func:`append_history`, then ``zarr.consolidate_metadata``."""
    where = StoreLocation.of(store)
    if history is not None:
        append_history(where, history)
    with ignoring_build_files(), warnings.catch_warnings():
        # Deliberate: consolidated v3 metadata is a zarr-python extension that xarray reads.
        warnings.filterwarnings("ignore", "Consolidated metadata is currently not part", UserWarning)
        with zarr.config.set({"async.concurrency": REMOTE_ASYNC_CONCURRENCY}) if where.remote else nullcontext():
            zarr.consolidate_metadata(where.zarr_store(), zarr_format=3)


def _consolidated_document(metadata: dict, history: str | None, members: dict[str, dict]) -> str:
    """The consolidated root ``zarr.json`` text: zarr's own layout (``GroupMetadata.to_dict``), its JSON indent."""
    attributes = dict(metadata.get("attributes") or {})
    if history is not None:
        attributes["history"] = history_line(attributes.get("history"), history)
    consolidated = {"attributes": attributes, "zarr_format": 3,
                    "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": members},
                    "node_type": "group"}
    return json.dumps(consolidated, indent=zarr.config.get("json_indent"), allow_nan=True)
