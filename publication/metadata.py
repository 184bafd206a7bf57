"""Who and what a publication names: its data licence, creators (ORCID or e-mail), version label, and global attributes.

:class:`PublicationInfo` gathers them once, checked, so the read copy's attributes, the DataCite
record, the STAC collection and the data card all say the same thing.
"""

from __future__ import annotations

import dataclasses
import datetime
import re
from collections.abc import Iterable, Mapping
from typing import Any

from ..atlas import schema
from ..kernels.errors import BasinAtlasError

__all__ = [
    "CREATOR_KINDS",
    "DATA_LICENSES",
    "PUBLISHER",
    "REPOSITORY_URL",
    "Creator",
    "PublicationInfo",
    "check_license",
    "check_version",
    "keywords",
    "parse_creator",
    "parse_creators",
    "publication_info",
]

#: Data licences a publication may carry (SPDX id -> URL): open data licences, distinct from the
#: code's MIT licence. Others are refused, so a card never cites a licence that does not exist.
#: The default is ``atlas.schema.DATA_LICENSE``, the licence every built atlas carries (one of these).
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
PUBLISHER = "basin-atlas"
REPOSITORY_URL = "https://github.com/basin-atlas/basin-atlas"

_ORCID = re.compile(r"^(?:https?://orcid\.org/)?(\d{4}-\d{4}-\d{4}-\d{3}[\dX])$")
_ROR = re.compile(r"^https?://ror\.org/(0[a-z0-9]{6}\d{2})$")
#: ``"Test Lab (organisation) <lab@example.org>"``: the creator is an organisation, not a person.
_ORGANISATION = re.compile(r"\s*\((?:organisation|organization)\)$", re.IGNORECASE)
#: Creator kinds -> (DataCite nameType, ACDD creator_type).
CREATOR_KINDS = {"person": ("Personal", "person"), "organisation": ("Organizational", "institution")}
_EMAIL = re.compile(r"^[^@\s<>]+@[^@\s<>]+\.[^@\s<>]+$")
_CREATOR = re.compile(r"^\s*(?P<name>[^<>]*\S)\s*<(?P<id>[^<>]*)>\s*$")
_VERSION = re.compile(r"[0-9A-Za-z][0-9A-Za-z.+_-]*")


@dataclasses.dataclass(frozen=True)
class Creator:
    """A creator of the dataset: a name and an ORCID iD, a ROR id or an e-mail address, and what it is.

    ``name`` is as given; ``orcid`` (``0000-0002-1825-0097``, check digit verified), ``ror`` and
    ``email`` are the identifier the text held, if any.
    ``kind`` is ``"person"`` (an ORCID iD is a person's), ``"organisation"`` (a ROR id, or a name ending in
    ``(organisation)``), or None when the text does not say (DataCite's nameType and ACDD's creator_type are
    then left out rather than guessed).
    """

    name: str
    orcid: str | None = None
    email: str | None = None
    kind: str | None = None
    ror: str | None = None

    def __str__(self) -> str:
        mark = " (organisation)" if self.kind == "organisation" and not self.ror else ""
        identifier = self.orcid or (f"https://ror.org/{self.ror}" if self.ror else self.email)
        return f"{self.name}{mark} <{identifier}>"


def _orcid_checksum_ok(orcid: str) -> bool:
    """ISO 7064 MOD 11-2, the check digit of an ORCID iD (``X`` stands for 10)."""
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
                              "\"Ada Lovelace <0000-0002-1825-0097>\" or \"Ada Lovelace <ada@example.org>\"; an "
                              "organisation as \"Test Lab (organisation) <lab@example.org>\" or with its ROR id")
    name, identifier = match["name"].strip(), match["id"].strip()
    organisation = _ORGANISATION.search(name) is not None
    name = _ORGANISATION.sub("", name).strip()
    orcid = _ORCID.match(identifier)
    if orcid:
        if organisation:
            raise BasinAtlasError(f"--creator {text!r}: an ORCID iD names a person, not an organisation; give an "
                                  "organisation its ROR id (https://ror.org/...) or an e-mail address")
        if not _orcid_checksum_ok(orcid[1]):
            raise BasinAtlasError(f"--creator {text!r}: {orcid[1]!r} is not a valid ORCID iD (its check digit is wrong)")
        return Creator(name, orcid=orcid[1], kind="person")
    ror = _ROR.match(identifier)
    if ror:
        return Creator(name, kind="organisation", ror=ror[1])
    if _EMAIL.match(identifier):
        return Creator(name, email=identifier, kind="organisation" if organisation else None)
    raise BasinAtlasError(f"--creator {text!r}: {identifier!r} is neither an ORCID iD (0000-0000-0000-0000), a ROR id "
                          "(https://ror.org/...) nor an e-mail address")


def parse_creators(creators: Iterable[str | Creator]) -> tuple[Creator, ...]:
    """Each of ``creators`` as a :class:`Creator` (:func:`parse_creator` for text); at least one is needed.

    Raises:
        BasinAtlasError: a malformed creator, or none at all.
    """
    parsed = tuple(c if isinstance(c, Creator) else parse_creator(c) for c in creators)
    if not parsed:
        raise BasinAtlasError("publish needs at least one --creator \"Name <ORCID or e-mail>\": a citable dataset "
                              "names who made it")
    return parsed


def check_license(license_id: str) -> str:
    """The SPDX id of a data licence in :data:`DATA_LICENSES` (matched case-insensitively).

    Args:
        license_id: an SPDX licence id, e.g. ``"cc-by-4.0"``.

    Returns:
        The id as :data:`DATA_LICENSES` spells it (``"CC-BY-4.0"``).

    Raises:
        BasinAtlasError: not an open data licence of :data:`DATA_LICENSES`.
    """
    for known in DATA_LICENSES:
        if str(license_id).lower() == known.lower():
            return known
    raise BasinAtlasError(f"--license {license_id!r} is not a known open data licence; valid SPDX ids are "
                          f"{sorted(DATA_LICENSES)} (the MIT code licence is not a data licence)")


def check_version(version: str) -> str:
    """``version`` if it is a version label (letters, digits, ``.+_-``), which file names and DOIs can carry."""
    version = str(version)
    if not _VERSION.fullmatch(version):
        raise BasinAtlasError(f"--version {version!r} is not a version label; use e.g. '1.0.0' (letters, digits, "
                              "'.', '+', '_', '-')")
    return version


@dataclasses.dataclass(frozen=True)
class PublicationInfo:
    """What one publication says about itself, checked: the source of every metadata file it writes.

    Attributes:
        attrs: the read copy's global attributes (:func:`publication_info` derives them from the store's).
        version: the dataset version label.
        license_id: SPDX id of the data licence, a key of :data:`DATA_LICENSES`.
        creators: who made the dataset, at least one.
        issued: when it was published (UTC, whole seconds).
    """

    attrs: dict[str, Any]
    version: str
    license_id: str
    creators: tuple[Creator, ...]
    issued: datetime.datetime

    @property
    def license_url(self) -> str:
        return DATA_LICENSES[self.license_id]


def publication_info(source_attrs: Mapping[str, Any], *, version: str, license_id: str,
                     creators: Iterable[str | Creator], issued: datetime.datetime) -> PublicationInfo:
    """Check the licence, version and creators, and derive the read copy's attributes from the store's.

    The attributes are the store's, with the publication's licence, creators, dates and one more
    ``history`` line; the build's own creator contact attributes are dropped.

    Raises:
        BasinAtlasError: an unknown licence, a bad version label, a malformed creator, or no creator.
    """
    license_id, version, creators = check_license(license_id), check_version(version), parse_creators(creators)
    stamp = issued.isoformat(timespec="seconds")
    attrs = {key: value for key, value in source_attrs.items()
             if key not in ("creator_email", "creator_url", "creator_institution", "creator_type")}
    attrs.update(schema.creator_attributes([(c.name, c.email, _creator_url(c)) for c in creators]))
    # ACDD's creator_type (person, institution, ...) only where every creator's kind is known: a name and an
    # e-mail address do not tell a person from a lab, and ACDD reads a missing creator_type as "person".
    if all(c.kind for c in creators):
        attrs["creator_type"] = ", ".join(CREATOR_KINDS[c.kind][1] for c in creators)
    else:
        attrs.pop("creator_type", None)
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
    return PublicationInfo(attrs, version, license_id, creators, issued)


def _creator_url(creator: Creator) -> str | None:
    if creator.orcid:
        return f"https://orcid.org/{creator.orcid}"
    return f"https://ror.org/{creator.ror}" if creator.ror else None


def keywords(attrs: Mapping[str, Any]) -> list[str]:
    """The ACDD ``keywords`` attribute (comma-separated) as a list."""
    return [keyword.strip() for keyword in str(attrs.get("keywords", "")).split(",") if keyword.strip()]

