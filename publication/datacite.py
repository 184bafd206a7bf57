"""The DataCite Metadata Schema 4.5 record of a publication (``datacite.json``) and its offline validation."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from ..kernels.errors import BasinAtlasError
from .layout import DATACITE_NAME
from .metadata import CREATOR_KINDS, PUBLISHER, REPOSITORY_URL, Creator, PublicationInfo, keywords

__all__ = ["datacite_record", "validate_datacite"]


def _creator(creator: Creator) -> dict[str, Any]:
    """A DataCite creator; nameType only where the creator's kind is known (:class:`Creator`), never guessed."""
    entry: dict[str, Any] = {"name": creator.name}
    if creator.kind:
        entry["nameType"] = CREATOR_KINDS[creator.kind][0]
    if creator.orcid:
        entry["nameIdentifiers"] = [{"nameIdentifier": f"https://orcid.org/{creator.orcid}",
                                     "nameIdentifierScheme": "ORCID", "schemeUri": "https://orcid.org"}]
    elif creator.ror:
        entry["nameIdentifiers"] = [{"nameIdentifier": f"https://ror.org/{creator.ror}",
                                     "nameIdentifierScheme": "ROR", "schemeUri": "https://ror.org"}]
    return entry


def datacite_record(info: PublicationInfo, sizes: Sequence[str]) -> dict[str, Any]:
    """The DataCite 4.5 record (JSON representation) of the publication ``info`` describes.

    Args:
        info: the publication's checked metadata.
        sizes: human-readable sizes (``"1234 bytes (atlas.zarr)"``, ``"262144 grid points"``).
    """
    attrs, issued = info.attrs, info.issued
    created = str(attrs.get("date_created", issued.isoformat(timespec="seconds")))
    return {
        "types": {"resourceTypeGeneral": "Dataset", "resourceType": "basin-of-attraction atlas (zarr v3)"},
        "creators": [_creator(c) for c in info.creators],
        "titles": [{"title": str(attrs.get("title", "basin atlas"))}],
        "publisher": {"name": PUBLISHER},
        "publicationYear": str(issued.year),
        "subjects": [{"subject": keyword} for keyword in keywords(attrs)],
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
        "version": info.version,
        "rightsList": [{"rights": info.license_id, "rightsUri": info.license_url, "rightsIdentifier": info.license_id,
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
        raise BasinAtlasError(f"{DATACITE_NAME} is not valid DataCite 4.5: {errors[0].message} at "
                              f"{'/'.join(map(str, errors[0].absolute_path))!r}")
