"""Certificates paid once (MODEL.md section 9): a user cache directory, the store, and parallel proofs.

A certified build needs the trapping-region certificates of every parameter point
(:func:`kernels.certify.prove_certificates`, about 0.1-0.4 s each).  They are looked up, in order:

1. in this process (:func:`kernels.certify.known_certificates`);
2. in the user cache, one JSON file per (parameters, settings, kernels fingerprint) under
   :func:`cache_directory` (``$BASIN_ATLAS_CACHE_DIR``, else ``$XDG_CACHE_HOME/basin-atlas``, else
   ``~/.cache/basin-atlas``), so a second build at the same parameters proves nothing;
3. proven, and written to the user cache (atomically: a temporary file renamed into place).

The template step (:func:`spec_certificates`) proves the misses of a sweep as parallel tasks on the
build's pool.  The store then holds them (the template's ``orbit_certificate_*`` variables), and a
tile task that finds none in its process reads them from there (:func:`tile_certificates`), so
resumed builds and remote workers never prove again.  The kernels fingerprint is part of every
key: a changed prover or impact map never reads an old certificate.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..atlas.schema import stored_certificates
from ..kernels import ModelParameters, SimulationSettings, kernels_fingerprint
from ..kernels.certificate import Certificate
from ..kernels.certify import known_certificates, orbit_certificates, remember_certificates

__all__ = ["CACHE_ENVIRONMENT", "cache_directory", "cached_certificates", "certificate_key", "prove_point",
           "spec_certificates", "tile_certificates"]

logger = logging.getLogger(__name__)

#: Environment variable naming the user cache directory (certificates go in its ``certificates/``).
CACHE_ENVIRONMENT = "BASIN_ATLAS_CACHE_DIR"
_FORMAT = 1  # the cache file layout; part of the key


def cache_directory() -> Path:
    """The user cache directory: ``$BASIN_ATLAS_CACHE_DIR``, ``$XDG_CACHE_HOME/basin-atlas`` or ``~/.cache/basin-atlas``."""
    explicit = os.environ.get(CACHE_ENVIRONMENT)
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "basin-atlas"


def certificate_key(params: ModelParameters, settings: SimulationSettings) -> str:
    """The cache key of (params, settings): sha256 of the parameters, the proof's settings and the kernels fingerprint."""
    settings_dict = {name: value for name, value in settings.as_dict().items() if name != "classification"}
    text = json.dumps({"format": _FORMAT, "kernels": kernels_fingerprint(), "parameters": params.as_dict(),
                       "settings": settings_dict}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _cache_file(params: ModelParameters, settings: SimulationSettings) -> Path:
    return cache_directory() / "certificates" / f"{certificate_key(params, settings)}.json"


def _encode(certificates: tuple) -> str:
    return json.dumps([{**cert._asdict(), "shape": [list(row) for row in cert.shape]} for cert in certificates])


def _decode(text: str) -> tuple:
    rows = json.loads(text)
    return tuple(Certificate(**{**row, "shape": tuple(tuple(float(value) for value in r) for r in row["shape"])})
                 for row in rows)


def _read_cache(params: ModelParameters, settings: SimulationSettings) -> tuple | None:
    path = _cache_file(params, settings)
    try:
        return _decode(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError, TypeError, KeyError) as error:  # a damaged or foreign file: prove again
        logger.warning("ignoring the unreadable certificate cache file %s (%s)", path, error)
        return None


def _write_cache(params: ModelParameters, settings: SimulationSettings, certificates: tuple) -> None:
    path = _cache_file(params, settings)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".partial", delete=False) as handle:
            handle.write(_encode(certificates))
        os.replace(handle.name, path)
    except OSError as error:  # a read-only home or a full disk costs a proof next time, nothing more
        logger.warning("could not write the certificate cache file %s (%s)", path, error)


def cached_certificates(params: ModelParameters, settings: SimulationSettings) -> tuple:
    """The certificates at (params, settings): from this process, the user cache, or proven (and cached)."""
    known = known_certificates(params, settings)
    if known is not None:
        return known
    certificates = _read_cache(params, settings)
    if certificates is None:
        # Proven under the kernels' lock: a prefetching tile thread and the template step prove once.
        certificates = orbit_certificates(params, settings)
        _write_cache(params, settings, certificates)
    else:
        logger.debug("certificates from the user cache %s", _cache_file(params, settings))
        remember_certificates(params, settings, certificates)
    return certificates


def prove_point(parameters: dict, settings: dict) -> tuple:
    """A task: the certificates of one parameter point (bundles as dicts), through the worker's caches."""
    return cached_certificates(ModelParameters(**parameters), SimulationSettings(**settings))


def spec_certificates(spec: Any, pool: Any = None) -> dict:
    """The certificates of every parameter point of ``spec`` (parameter index -> tuple), misses proven on ``pool``.

    ``pool``: the build's client (a dask ``Client`` or an in-process pool); None proves here.  Points
    found in this process or the user cache cost a file read; the rest run as one task each.
    """
    found: dict = {}
    missing = []
    for index in spec.parameter_indices():
        params = spec.parameters_at(index)
        known = known_certificates(params, spec.settings)
        if known is None:
            known = _read_cache(params, spec.settings)
            if known is not None:
                remember_certificates(params, spec.settings, known)
        if known is None:
            missing.append(index)
        else:
            found[index] = known
    if len(missing) > 1 and pool is not None:
        futures = {index: pool.submit(prove_point, spec.parameters_at(index).as_dict(), spec.settings.as_dict(),
                                      pure=False) for index in missing}
        for index, future in futures.items():
            found[index] = tuple(future.result())
            params = spec.parameters_at(index)
            remember_certificates(params, spec.settings, found[index])
            _write_cache(params, spec.settings, found[index])  # a remote worker's cache is not the driver's
    else:
        for index in missing:
            found[index] = cached_certificates(spec.parameters_at(index), spec.settings)
    return found


def tile_certificates(dataset_opener: Any, parameter_index: tuple, parameters: Mapping, settings: Mapping) -> None:
    """Make a certified tile's certificates known in this process: this process, the user cache, the store, a proof.

    ``dataset_opener()`` opens the store's dataset; it is called only when neither this process nor
    the user cache holds the tile's parameter point (a remote worker, a fresh node).  Model-mode
    tiles return at once.
    """
    if settings.get("classification") != "certified":
        return
    params, simulation = ModelParameters(**parameters), SimulationSettings(**settings)
    if known_certificates(params, simulation) is not None:
        return
    cached = _read_cache(params, simulation)
    if cached is not None:
        remember_certificates(params, simulation, cached)
        return
    stored = stored_certificates(dataset_opener(), parameter_index)
    if stored:  # the proven ones (a FAILED certificate contributes no region either way)
        logger.debug("certificates of parameter point %s from the store", parameter_index)
        remember_certificates(params, simulation, tuple(cert._replace(agreement=math.nan) for cert in stored))
        return
    cached_certificates(params, simulation)  # a template without certificates: prove here
