"""Publication of finished atlases: the read copy, its data card, checksum manifest, DataCite and STAC, and its verify.

It sits above the pipeline: it only reads a finished build store (through ``basin_atlas.pipeline``)
and never writes one, and the pipeline never imports it. One job per module:

- :mod:`.publisher`: ``publish()``, the orchestration (checks, staging, install);
- :mod:`.layout`: the files a publication directory holds, and whether a location is one;
- :mod:`.read_copy`: the re-sharded read copy and the digests it stores;
- :mod:`.metadata`: licence, creators, version label and the copy's global attributes;
- :mod:`.datacite`, :mod:`.stac`, :mod:`.card`: ``datacite.json``, ``stac/collection.json``, ``README.md``;
- :mod:`.manifest`: ``MANIFEST.sha256``;
- :mod:`.verify`: ``verify_publication()``.

Names are imported on first use, so ``import basin_atlas.publication`` loads no zarr, matplotlib or pystac.
"""

from ..kernels.lazy import attach

#: Public name -> (submodule, attribute).
_LAZY = {
    "PublishReport": ("publisher", "PublishReport"),
    "publish": ("publisher", "publish"),
    "CARD_NAME": ("layout", "CARD_NAME"),
    "DATACITE_NAME": ("layout", "DATACITE_NAME"),
    "MANIFEST_NAME": ("layout", "MANIFEST_NAME"),
    "STAC_NAME": ("layout", "STAC_NAME"),
    "ZARR_NAME": ("layout", "ZARR_NAME"),
    "ZIP_NAME": ("layout", "ZIP_NAME"),
    "is_publication": ("layout", "is_publication"),
    "DATA_LICENSES": ("metadata", "DATA_LICENSES"),
    "Creator": ("metadata", "Creator"),
    "check_license": ("metadata", "check_license"),
    "parse_creator": ("metadata", "parse_creator"),
    "validate_datacite": ("datacite", "validate_datacite"),
    "validate_stac": ("stac", "validate_stac"),
    "write_checksum_manifest": ("manifest", "write_checksum_manifest"),
    "PublicationVerifyReport": ("verify", "PublicationVerifyReport"),
    "verify_publication": ("verify", "verify_publication"),
}

__all__ = sorted(_LAZY)
__getattr__, __dir__ = attach(__name__, _LAZY)
