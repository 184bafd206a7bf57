"""The STAC Collection of a publication (``stac/collection.json``, datacube extension) and its offline validation.

The atlas is not geospatial: the spatial extent is the whole globe because STAC requires one (the
collection's description says so, :data:`SPATIAL_EXTENT_NOTE`), and its axes are non-spatial datacube
dimensions. The ``orbit`` dimension lists the int8 label codes that the store's ``orbit`` coordinate holds.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..atlas import schema
from ..atlas.excitation_schema import EXCITATION_STATE_FRAME
from ..atlas.glossary import STATE_FRAME
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import ORBIT_NAMES
from .layout import CARD_NAME, DATACITE_NAME, STAC_NAME, ZARR_NAME, ZIP_NAME
from .metadata import PublicationInfo, keywords

__all__ = ["SPATIAL_EXTENT_NOTE", "stac_collection", "validate_stac"]

#: Why a non-geospatial dataset has a whole-Earth bbox: said in the collection's description.
SPATIAL_EXTENT_NOTE = ("This dataset is not geospatial: its spatial extent (the whole globe) is the placeholder STAC "
                       "requires; the atlas's axes are the model parameters, the switching phase and the ball's state "
                       "(the datacube dimensions).")
#: A datacube axis listed with ``extent`` and ``step`` when it has more values than this, else with its values.
MAX_LISTED_VALUES = 16


def _dimension_type(dim: str, excitation: bool = False) -> str:
    if dim not in ("phase", "x", "v"):
        return "parameter"
    return {"phase": "initial-phase" if excitation else "switching-phase", "x": "state", "v": "state"}[dim]


def stac_collection(info: PublicationInfo, coords: Mapping[str, np.ndarray], *, has_zip: bool,
                    orbits: Sequence[tuple[str, int]] | None = None) -> dict[str, Any]:
    """The STAC Collection of the publication ``info`` describes, built with pystac, as a dict.

    Args:
        info: the publication's checked metadata.
        coords: the values of every dimension of the atlas, in storage order (:data:`atlas.schema.DIMS`,
            or an [excitation] atlas's own, MODEL.md 10).
        has_zip: whether the publication holds ``atlas.zarr.zip`` (then an asset too).
        orbits: an [excitation] atlas's (name, code) orbits; None: the thesis's.
    """
    excitation = orbits is not None
    dims = tuple(coords) if excitation else schema.DIMS
    attributes = {**schema.COORDINATE_ATTRS, **(schema.EXCITATION_COORDINATE_ATTRS if excitation else {})}
    orbits = tuple(orbits) if excitation else tuple(zip(ORBIT_NAMES, schema.ORBIT_CODES))
    import pystac
    from pystac.extensions.datacube import DatacubeExtension, Dimension, Variable

    attrs, issued = info.attrs, info.issued
    collection = pystac.Collection(
        id=str(attrs.get("id", "basin-atlas")),
        title=str(attrs.get("title", "")),
        description=f"{attrs.get('summary', '')}\n\n{SPATIAL_EXTENT_NOTE} "
                    f"{EXCITATION_STATE_FRAME if excitation else STATE_FRAME}".strip(),
        extent=pystac.Extent(pystac.SpatialExtent([[-180.0, -90.0, 180.0, 90.0]]),
                             pystac.TemporalExtent([[issued, issued]])),
        license=info.license_id,
        keywords=keywords(attrs),
        providers=[pystac.Provider(c.name, roles=[pystac.ProviderRole.PRODUCER]) for c in info.creators],
    )
    cube = DatacubeExtension.ext(collection, add_if_missing=True)
    dimensions = {}
    for dim in dims:
        values = np.asarray(coords[dim], dtype=np.float64)
        entry = {"type": _dimension_type(dim, excitation), "description": attributes[dim]["long_name"],
                 "unit": attributes[dim].get("units", "1")}
        if values.size > MAX_LISTED_VALUES:
            entry.update(extent=[float(values[0]), float(values[-1])],
                         step=float((values[-1] - values[0]) / (values.size - 1)))
        else:
            entry["values"] = [float(value) for value in values]
        dimensions[dim] = Dimension(entry)
    # The values the store's orbit coordinate holds (int8 label codes), their names in the description.
    names = ", ".join(f"{code} {name}" for name, code in orbits)
    dimensions["orbit"] = Dimension({"type": "orbit", "description": f"{attributes['orbit']['long_name']}: "
                                                                     f"label codes ({names})",
                                     "values": [int(code) for _, code in orbits]})
    cube.dimensions = dimensions
    codes = sorted(schema.label_names(orbits if excitation else None))
    cube.variables = {
        "label": Variable({"type": "data", "dimensions": list(dims), "description": schema.LABEL_ATTRS["long_name"],
                           "values": codes}),
        "steps": Variable({"type": "data", "dimensions": list(dims), "unit": "1",
                           "description": schema.STEPS_ATTRS["long_name"]}),
        "margin": Variable({"type": "data", "dimensions": ["orbit", *dims], "unit": "1",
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

    Args:
        collection: the Collection as a JSON document (a dict, as ``stac/collection.json`` holds it).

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
            raise BasinAtlasError(f"{STAC_NAME} is not valid against {uri}: {errors[0].message}")
