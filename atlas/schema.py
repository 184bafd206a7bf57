"""The atlas schema (ARCHITECTURE.md): dimensions, variables, attributes and encodings of the store.

One place (hence one module) says what an atlas looks like; the pipeline writes it, the query layer reads it.

- Eight dimensions, always present and in this order: :data:`DIMS`. An unswept parameter is an
  axis of length 1, so a planner can always select by every parameter.
- ``label`` (int8): MODEL.md section 4 codes, with CF ``flag_values``/``flag_meanings``.
- ``steps`` (int16): the impact index at which the label was decided.
- ``orbit`` dimension (:data:`kernels.labels.ORBIT_NAMES`) with the orbit catalogue. The catalogue
  depends on the model parameters but not on the phase or the grid, so the parameter-dependent
  catalogue variables carry the five parameter dimensions; ``l``, ``k`` and the phase index are
  fixed by the orbit's name and carry ``orbit`` only.
- ``margin`` (int8, ``orbit`` + the eight dims): derived at finalize, see :data:`MARGIN_ATTRS`.

A chunk that was never written reads as the fill value; the fill values (:data:`LABEL_FILL`,
:data:`STEPS_FILL`) are not valid data, so an incomplete atlas cannot pass for a complete one.
They are deliberately not declared as ``_FillValue``, which would make xarray turn the integer
variables into floats.
"""

from __future__ import annotations

import base64
import datetime
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__
from ..kernels.certificate import PROVEN, STATUS_NAMES, Certificate
from ..kernels.errors import BasinAtlasError
from ..kernels.fingerprint import kernels_fingerprint as _kernels_fingerprint
from ..kernels.labels import FLAG_MEANINGS, FLAG_VALUES, LABEL_CODES, LABEL_NAMES, ORBIT_NAMES, orbit_family

__all__ = [
    "CATALOGUE_VARIABLES",
    "DIMS",
    "EXCITATION_COORDINATE_ATTRS",
    "LABEL_FILL",
    "MARGIN_FILL",
    "MARGIN_LIMIT",
    "ORBIT_CODES",
    "PARAMETER_DIMS",
    "STEPS_FILL",
    "TemplateArray",
    "atlas_dims",
    "atlas_orbits",
    "label_names",
    "stored_label_names",
    "orbit_attributes",
    "selection_dims",
    "catalogue_variables",
    "append_history",
    "creator_attributes",
    "global_attributes",
    "margin_array",
    "margin_id",
    "package_version",
    "select_slice",
    "selection_index",
    "slice_id",
    "stored_certificates",
    "template_arrays",
]

#: The atlas dimensions, in storage order.
DIMS = ("restitution", "apex_height", "impact_acceleration", "stroke", "chaos_acceleration", "phase", "x", "v")
#: The five model-parameter dimensions (the sweepable ones besides phase).
PARAMETER_DIMS = DIMS[:5]

COORDINATE_ATTRS: dict[str, dict[str, str]] = {
    "restitution": {"long_name": "coefficient of restitution e", "units": "1"},
    "apex_height": {"long_name": "apex height h1 of the P11 orbit above the nominal impact", "units": "m"},
    "impact_acceleration": {"long_name": "paddle acceleration a_p on the stabilizing impact piece", "units": "m s-2"},
    "stroke": {"long_name": "chaos stroke amplitude A", "units": "m"},
    "chaos_acceleration": {"long_name": "chaos paddle acceleration a_c", "units": "m s-2"},
    "phase": {"long_name": "switching phase, fraction of the chaos period", "units": "1"},
    "x": {"long_name": "ball position at the switching instant, paddle frame", "units": "m"},
    "v": {"long_name": "ball velocity at the switching instant", "units": "m s-1"},
    "orbit": {"long_name": "periodic orbit of the stabilizing trajectory (MODEL.md section 4)"},
    # An [excitation] atlas's own axes (MODEL.md 10).
    "gamma": {"long_name": "peak paddle acceleration Gamma = A omega^2 / g of the excitation", "units": "1"},
    "frequency": {"long_name": "frequency f of the excitation's fundamental (at the slice's Gamma)", "units": "Hz"},
}
#: The coordinate attributes an [excitation] atlas stores in place of the thesis's (MODEL.md 10).
EXCITATION_COORDINATE_ATTRS: dict[str, dict[str, str]] = {
    "restitution": {"long_name": "coefficient of restitution e", "units": "1"},
    "phase": {"long_name": "paddle phase of the initial state, fraction of the excitation period T", "units": "1"},
    "x": {"long_name": "ball position at the initial instant t0 = phase T", "units": "m"},
    "v": {"long_name": "ball velocity at the initial instant t0 = phase T", "units": "m s-1"},
    "orbit": {"long_name": "periodic orbit branch of the excitation's own catalogue (MODEL.md section 10)"},
}
# ACDD: every coordinate is a coordinate. (No CF standard names exist for these quantities.)
for _attrs in (*COORDINATE_ATTRS.values(), *EXCITATION_COORDINATE_ATTRS.values()):
    _attrs["coverage_content_type"] = "coordinate"

#: The ``orbit`` coordinate's values: each orbit's label code (MODEL.md section 4), int8, in
#: :data:`ORBIT_NAMES` order, with the names as CF flags. Integer codes need no string data type,
#: which zarr v3 has only as extensions that other readers may not know.
ORBIT_CODES = tuple(LABEL_CODES[name] for name in ORBIT_NAMES)
ORBIT_ATTRS = {**COORDINATE_ATTRS["orbit"], "flag_values": list(ORBIT_CODES), "flag_meanings": " ".join(ORBIT_NAMES),
               "comment": "label code of the orbit; flag_meanings names it (select by position in ORBIT_NAMES or by code)"}


def orbit_attributes(orbits: Sequence[tuple[str, int]] | None = None) -> dict[str, Any]:
    """The ``orbit`` coordinate's attributes for (name, code) pairs; None: the thesis's :data:`ORBIT_ATTRS`."""
    if orbits is None:
        return dict(ORBIT_ATTRS)
    return {**EXCITATION_COORDINATE_ATTRS["orbit"], "flag_values": [code for _, code in orbits],
            "flag_meanings": " ".join(name for name, _ in orbits),
            "comment": "label code of the orbit branch; flag_meanings names it (one code = one branch in every slice)"}


def label_names(orbits: Sequence[tuple[str, int]] | None = None) -> dict[int, str]:
    """Label code -> name of every code an atlas may hold, in code order: MODEL.md 4's, with an
    [excitation] atlas's own orbits (``orbits``, (name, code) pairs) in place of the thesis's."""
    if orbits is None:
        return dict(LABEL_NAMES)
    names = {code: name for code, name in LABEL_NAMES.items() if code not in ORBIT_CODES}
    names.update((code, name) for name, code in orbits)
    return dict(sorted(names.items()))


def stored_label_names(dataset) -> dict[int, str]:
    """:func:`label_names` of a stored atlas: the thesis's for its eight dimensions, else its own ``orbit`` flags."""
    if tuple(dataset["label"].dims) == DIMS:
        return dict(LABEL_NAMES)
    return label_names(atlas_orbits(dataset))


def atlas_dims(dataset) -> tuple[str, ...]:
    """The dimensions of a stored atlas's ``label``, in storage order (:data:`DIMS` for the thesis designs).

    Readers take them from the store, not from :data:`DIMS`: an [excitation] atlas (MODEL.md 10)
    has its own parameter dimensions, e.g. ``("restitution", "gamma", "phase", "x", "v")``.
    """
    dims = tuple(dataset["label"].dims)
    if dims[-3:] != ("phase", "x", "v"):
        raise BasinAtlasError(f"'label' has dimensions {dims}; an atlas's end with ('phase', 'x', 'v')")
    return dims


def selection_dims(dataset) -> tuple[str, ...]:
    """The selection axes of a stored atlas: its parameter dimensions, then ``phase``."""
    return atlas_dims(dataset)[:-2]


def atlas_orbits(dataset) -> tuple[tuple[str, int], ...]:
    """(name, label code) of every entry of a stored atlas's ``orbit`` dimension, from its CF flags."""
    orbit = dataset["orbit"]
    codes = [int(code) for code in np.asarray(orbit.values).tolist()]
    names = str(orbit.attrs.get("flag_meanings", "")).split()
    if len(names) != len(codes):
        raise BasinAtlasError(f"the 'orbit' coordinate holds {len(codes)} codes but its flag_meanings names "
                              f"{len(names)} orbits ({names}); run basin-atlas verify on the store")
    return tuple(zip(names, codes, strict=True))


LABEL_FILL = -128
STEPS_FILL = -1
MARGIN_FILL = -128
#: Saturation of ``margin`` [cells]; int8 holds at most 127.
MARGIN_LIMIT = 127
#: Largest margin chunk edge [grid points].
MARGIN_CHUNK_EDGE = 1024

LABEL_ATTRS = {
    "long_name": "orbit reached after switching from chaos to the stabilizing trajectory",
    "flag_values": list(FLAG_VALUES),
    "valid_min": min(FLAG_VALUES),
    "valid_max": max(FLAG_VALUES),
    "coverage_content_type": "modelResult",
    "flag_meanings": FLAG_MEANINGS,
    "comment": f"{LABEL_FILL} marks a tile that was never written",
}
STEPS_ATTRS = {
    "long_name": "impact index at which the label was decided",
    "units": "1",
    "valid_min": 0,
    "valid_max": 32767,
    "coverage_content_type": "auxiliaryInformation",
    "comment": f"{STEPS_FILL} marks a tile that was never written",
}
MARGIN_ATTRS = {
    "long_name": "Chebyshev distance in grid cells from the point to the nearest point outside the orbit's basin",
    "units": "1",
    "comment": "0 outside the basin, 1 on its edge or on the grid's edge; margin >= k means the "
    "(2k-1) x (2k-1) block around the point lies on the grid and in the basin",
    "margin_limit_cells": MARGIN_LIMIT,
    "valid_min": 0,
    "valid_max": MARGIN_LIMIT,
    "coverage_content_type": "auxiliaryInformation",
}

#: The data licence a built atlas carries until ``basin-atlas publish --license`` sets another
#: (SPDX id); the code's own licence is recorded separately as ``code_license``.
DATA_LICENSE = "CC-BY-4.0"
CODE_LICENSE = "MIT"
PROJECT_URL = "https://github.com/basin-atlas/basin-atlas"
KEYWORDS = ("basins of attraction, juggling robot, bouncing ball, impact map, chaos control, "
            "periodic orbits, dynamical systems")

#: Catalogue variables: name -> (dims, long_name, units). ``impact`` indexes the l impacts of one period.
CATALOGUE_VARIABLES: dict[str, tuple[tuple[str, ...], str, str | None]] = {
    "orbit_code": (("orbit",), "label code of the orbit", None),
    "orbit_l": (("orbit",), "impacts per repetition l of the P_l^k orbit", "1"),
    "orbit_k": (("orbit",), "paddle periods per repetition k of the P_l^k orbit", "1"),
    "orbit_phase_index": (("orbit",), "phase of the orbit among its shifts (A=0, B=1, C=2)", "1"),
    "orbit_impact_time": (("orbit", "impact", *PARAMETER_DIMS), "fixed-point impact time within the stabilizing period", "s"),
    "orbit_impact_position": (("orbit", "impact", *PARAMETER_DIMS), "fixed-point impact position", "m"),
    "orbit_impact_velocity": (("orbit", "impact", *PARAMETER_DIMS), "fixed-point pre-impact ball velocity", "m s-1"),
    "orbit_apex_height": (("orbit", "impact", *PARAMETER_DIMS), "apex height of the flight after each impact", "m"),
    "orbit_eigenvalue_modulus": (("orbit", *PARAMETER_DIMS), "largest eigenvalue modulus of the return map", "1"),
    "orbit_stable": (("orbit", *PARAMETER_DIMS), "1 if the orbit is locally stable", None),
    # Certified trapping regions (MODEL.md 9, kernels.certify): |C (z - z*)| <= r around the fixed point
    # z* = (impact time, post-impact velocity) of each impact; re-check with kernels.check_certificate.
    "orbit_certificate_status": (("orbit", "impact", *PARAMETER_DIMS), "trapping-region certificate status", None),
    "orbit_certificate_time": (("orbit", "impact", *PARAMETER_DIMS),
                               "certificate center: fixed-point impact time, phase-0 frame", "s"),
    "orbit_certificate_velocity": (("orbit", "impact", *PARAMETER_DIMS),
                                   "certificate center: fixed-point post-impact ball velocity", "m s-1"),
    "orbit_certificate_shape": (("orbit", "impact", "shape_entry", *PARAMETER_DIMS),
                                "certificate shape matrix C (row major C_tt, C_tv, C_vt, C_vv; 1/s and s/m)", None),
    "orbit_certificate_radius": (("orbit", "impact", *PARAMETER_DIMS), "certificate radius r of |C (z - z*)| <= r", "1"),
    "orbit_certificate_rho": (("orbit", "impact", *PARAMETER_DIMS),
                              "proven bound of the return map's Jacobian norm over the region", "1"),
}


def package_version() -> str:
    """The basin-atlas version (``basin_atlas.__version__``), recorded in every atlas."""
    return __version__


def slice_id(index: Sequence[int]) -> str:
    """The name of one (x, v) slice: its six selection indices (five parameters, then phase) joined by dots.

    The one spelling of a slice in build digests, verification reports and publications.

    >>> slice_id((1, 0, 0, 0, 0, 2))
    '1.0.0.0.0.2'
    """
    return ".".join(map(str, index))


def margin_id(orbit: str, slice_name: str) -> str:
    """The name of one orbit's margin on a slice (the key of its digest): ``"<orbit>/<slice id>"``.

    >>> margin_id("P11", slice_id((1, 0, 0, 0, 0, 2)))
    'P11/1.0.0.0.0.2'
    """
    return f"{orbit}/{slice_name}"


#: Relative tolerance of :func:`selection_index`: far below any real grid spacing of a parameter
#: axis, far above the round-off of a value that went through text or arithmetic (0.1 + 0.2).
SELECTION_RTOL = 1e-9


def selection_index(dim: str, available: np.ndarray, value: float | None) -> int:
    """Position of ``value`` on the selection axis ``dim`` (a parameter or ``phase``): the one rule.

    Every selection (queries, the planner, ``plot``) uses this. A value matches a coordinate
    within :data:`SELECTION_RTOL` (relative, with an absolute floor of 1e-12 for values near
    0); ``None`` selects the only value of an axis of length 1.

    Raises:
        BasinAtlasError: the value matches no coordinate, or a swept axis was given none.
    """
    available = np.asarray(available, dtype=np.float64)
    if value is None:
        if available.size != 1:
            raise BasinAtlasError(f"{dim} must be given: the atlas holds {available.size} values, {available.tolist()}")
        return 0
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise BasinAtlasError(f"{dim}={value!r} is not a number; the atlas holds {available.tolist()}")
    try:
        number = float(value)
    except OverflowError:
        raise BasinAtlasError(f"{dim}={value!r} is too large for a float; the atlas holds {available.tolist()}") from None
    matches = np.flatnonzero(np.isclose(available, number, rtol=SELECTION_RTOL, atol=1e-12))
    if matches.size == 0:
        # The hint: a damaged coordinate chunk can decode to a nearby value (found by the fuzz suite).
        raise BasinAtlasError(f"{dim}={number!r} is not in the atlas; available values are {available.tolist()} "
                              "(if the store should hold it, run basin-atlas verify on the store)")
    return int(matches[np.argmin(np.abs(available[matches] - number))])


def select_slice(variable, selection: Mapping[str, float | None]):
    """The 2-D (x, v) slice of an atlas variable (``label``, ``steps``, ...) at the given values.

    ``selection`` maps parameter names and ``phase`` to values; an axis of length 1 needs none.
    Every axis is matched by :func:`selection_index`, the rule of every query. The axes are the
    variable's own (the thesis's :data:`DIMS`, or an [excitation] atlas's); a key given None is
    "not given" and may name an axis the atlas does not have.
    """
    axes = [dim for dim in variable.dims if dim not in ("x", "v", "orbit", "impact")]
    unknown = sorted(key for key, value in selection.items() if key not in axes and value is not None)
    if unknown:
        raise BasinAtlasError(f"selection has unknown key(s) {unknown}; valid keys are {axes}")
    return variable.isel({dim: selection_index(dim, variable[dim].values, selection.get(dim)) for dim in axes})


def catalogue_variables(
    catalogues: Mapping[tuple[int, ...], Sequence[Any]], axis_lengths: Sequence[int],
    certificates: Mapping[tuple[int, ...], Sequence[Any]] | None = None,
) -> dict[str, tuple[tuple[str, ...], np.ndarray, dict]]:
    """Stack per-parameter orbit catalogues into the atlas's catalogue variables.

    Args:
        catalogues: parameter index (five ints, atlas order) -> ``kernels.orbit_catalogue(...)``
            result, one ``OrbitInfo`` per name in ``ORBIT_NAMES``.
        axis_lengths: lengths of the five parameter axes.
        certificates: parameter index -> ``kernels.orbit_certificates(...)`` (classification
            "certified"), or None: every certificate variable then says "not certified" (NaN).

    Returns:
        name -> ``(dims, values, attrs)``; impact arrays shorter than the longest orbit are NaN-padded.
    """
    axis_lengths = tuple(axis_lengths)
    first = next(iter(catalogues.values()))
    impacts = max(info.l for info in first)
    shape = (len(ORBIT_NAMES), *axis_lengths)
    per_impact = {name: np.full((len(ORBIT_NAMES), impacts, *axis_lengths), np.nan) for name in (
        "orbit_impact_time", "orbit_impact_position", "orbit_impact_velocity", "orbit_apex_height")}
    modulus = np.full(shape, np.nan)
    stable = np.zeros(shape, dtype=np.int8)
    fixed = {name: np.zeros(len(ORBIT_NAMES), dtype=np.int8) for name in ("orbit_code", "orbit_l", "orbit_k", "orbit_phase_index")}
    for index, catalogue in catalogues.items():
        names = tuple(info.name for info in catalogue)
        if names != ORBIT_NAMES:
            raise BasinAtlasError(f"catalogue at parameter index {index} lists orbits {names}; expected {ORBIT_NAMES}")
        for position, info in enumerate(catalogue):
            for name, value in (("orbit_code", info.code), ("orbit_l", info.l), ("orbit_k", info.k),
                                ("orbit_phase_index", info.phase_index)):
                if index == next(iter(catalogues)):
                    fixed[name][position] = value
                elif fixed[name][position] != value:
                    raise BasinAtlasError(f"{name} of orbit {info.name} changes with the parameters ({value!r} at {index})")
            for name, values in (("orbit_impact_time", info.impact_times), ("orbit_impact_position", info.impact_positions),
                                 ("orbit_impact_velocity", info.impact_velocities), ("orbit_apex_height", info.apex_heights)):
                per_impact[name][(position, slice(0, info.l), *index)] = values
            modulus[(position, *index)] = info.eigenvalue_modulus
            stable[(position, *index)] = bool(info.stable)
    arrays = {**fixed, **per_impact, "orbit_eigenvalue_modulus": modulus, "orbit_stable": stable,
              **_certificate_arrays(certificates or {}, impacts, axis_lengths)}
    variables = {}
    for name, (dims, long_name, units) in CATALOGUE_VARIABLES.items():
        attrs = {"long_name": long_name, **({"units": units} if units else {})}
        if name == "orbit_stable":
            attrs.update(flag_values=[0, 1], flag_meanings="unstable stable")
        if name == "orbit_certificate_status":
            attrs.update(flag_values=list(STATUS_NAMES), flag_meanings=" ".join(STATUS_NAMES.values()))
        variables[name] = (dims, arrays[name], attrs)
    return variables


def _certificate_arrays(certificates, impacts, axis_lengths):
    """The ``orbit_certificate_*`` arrays; an orbit shares the certificate of its fixed point (P12A/B, P13A/B/C)."""
    shape = (len(ORBIT_NAMES), impacts, *axis_lengths)
    arrays = {name: np.full(shape, np.nan) for name in (
        "orbit_certificate_time", "orbit_certificate_velocity", "orbit_certificate_radius", "orbit_certificate_rho")}
    arrays["orbit_certificate_shape"] = np.full((len(ORBIT_NAMES), impacts, 4, *axis_lengths), np.nan)
    arrays["orbit_certificate_status"] = np.zeros(shape, dtype=np.int8)
    for index, certs in certificates.items():
        for cert in certs:
            for position, code in enumerate(ORBIT_CODES):
                if orbit_family(code) != cert.orbit:
                    continue
                at = (position, cert.impact, *index)
                arrays["orbit_certificate_status"][at] = cert.status
                arrays["orbit_certificate_time"][at] = cert.center_time
                arrays["orbit_certificate_velocity"][at] = cert.center_velocity
                arrays["orbit_certificate_radius"][at] = cert.radius
                arrays["orbit_certificate_rho"][at] = cert.rho
                arrays["orbit_certificate_shape"][(position, cert.impact, slice(None), *index)] = np.ravel(cert.shape)
    return arrays


def stored_certificates(dataset, index: Sequence[int]) -> list:
    """The proven certificates an atlas stores at parameter index ``index`` (five ints), as ``kernels.Certificate``.

    Re-check each with ``kernels.check_certificate(cert, params, settings)`` (``atlas.model.atlas_model``).
    """
    certificates, seen = [], set()
    status = dataset["orbit_certificate_status"].values
    for position, code in enumerate(ORBIT_CODES):
        family = orbit_family(code)  # P12A/B and P13A/B/C store their family's certificate
        for impact in range(status.shape[1]):
            at = (position, impact, *index)
            if status[at] != PROVEN or (family, impact) in seen:
                continue
            seen.add((family, impact))
            entries = dataset["orbit_certificate_shape"].values[(position, impact, slice(None), *index)]
            certificates.append(Certificate(
                family, int(dataset["orbit_l"].values[position]), int(dataset["orbit_k"].values[position]), impact,
                float(dataset["orbit_certificate_time"].values[at]),
                float(dataset["orbit_certificate_velocity"].values[at]),
                ((float(entries[0]), float(entries[1])), (float(entries[2]), float(entries[3]))),
                float(dataset["orbit_certificate_radius"].values[at]), float(dataset["orbit_certificate_rho"].values[at]),
                float("nan"), PROVEN))
    return certificates


def append_history(history: str | None, what: str, *, when: datetime.datetime | None = None) -> str:
    """``history`` with one more line: a UTC time stamp, the basin-atlas version and ``what`` happened.

    The one rule for the CF ``history`` attribute, which build, resume, finalize and publish append to.
    """
    stamp = (when or datetime.datetime.now(datetime.UTC)).isoformat(timespec="seconds")
    line = f"{stamp} basin-atlas {package_version()}: {what}"
    return f"{history}\n{line}" if history else line


def creator_attributes(creators: Sequence[tuple[str, str | None, str | None]]) -> dict[str, str]:
    """ACDD ``creator_*`` attributes of people given as (name, e-mail or None, URL such as an ORCID or None).

    Several creators are listed comma-separated in each attribute, as ACDD asks.
    """
    attributes = {
        "creator_name": ", ".join(name for name, _, _ in creators),
        "creator_email": ", ".join(email or "" for _, email, _ in creators),
        "creator_url": ", ".join(url or "" for _, _, url in creators),
        "creator_type": ", ".join("person" for _ in creators),
    }
    return {key: value for key, value in attributes.items() if value.strip(", ")}


def global_attributes(*, title: str, spec_toml: str, spec_hash: str, created: datetime.datetime | None = None,
                      kernels_fingerprint: str | None = None, classification: str = "model",
                      design_restitution: float | None = None) -> dict:
    """CF/ACDD discovery attributes plus the spec (canonical TOML) and its hash and the package version.

    ``design_restitution`` (the spec's ``[model] design_restitution``) is recorded when the design
    is pinned: the ``restitution`` axis is then the ball's own e_ball (MODEL.md 2.1); without it
    the attribute is absent and the design follows the axis.

    ``id`` is the spec hash's first 16 hex digits under ``naming_authority``; the data carry
    :data:`DATA_LICENSE` (``license``), distinct from the code's ``code_license``; creator and
    publisher are the basin-atlas project until ``basin-atlas publish`` names the creators.
    """
    created = created or datetime.datetime.now(datetime.UTC)
    stamp = created.isoformat(timespec="seconds")
    version = package_version()
    return {
        "Conventions": "CF-1.10, ACDD-1.3",
        "title": title,
        "summary": (
            "Basins of attraction of the periodic orbits of a ball on a paddle (the Blind Juggling Robot) "
            "after switching from a chaotic paddle trajectory to a stabilizing one, on a grid of ball "
            "states (x, v) at the switching instant, per switching phase and model parameters."
        ),
        "id": f"basin-atlas-{spec_hash[:16]}",
        "naming_authority": "io.github.basin-atlas",
        "keywords": KEYWORDS,
        "history": append_history(None, "created (basin-atlas build)", when=created),
        "source": f"basin-atlas {version}: exact impact-time simulation of every grid state (MODEL.md)",
        "processing_level": "model output, exact event-driven simulation",
        "license": DATA_LICENSE,
        "code_license": CODE_LICENSE,
        "references": (
            "T. Sutter, A Dynamical Approach to Create Different Juggling Patterns Using Chaos, "
            "bachelor thesis, ETH Zurich IDSC, 2010"
        ),
        "creator_name": "basin-atlas project",
        "creator_type": "group",
        "creator_url": PROJECT_URL,
        "creator_institution": "basin-atlas project",
        "institution": "basin-atlas project",
        "project": "basin-atlas",
        "publisher_name": "basin-atlas project",
        "publisher_type": "group",
        "publisher_url": PROJECT_URL,
        "acknowledgment": "Model and thesis: T. Sutter, ETH Zurich, Institute for Dynamic Systems and Control (IDSC)",
        "standard_name_vocabulary": "CF Standard Name Table v93",
        "date_created": stamp,
        "date_modified": stamp,
        "date_metadata_modified": stamp,
        "basin_atlas_version": version,
        "spec_hash": spec_hash,
        "spec_toml": spec_toml,
        # MODEL.md 9: "model" (section 4 exactly) or "certified" (early decisions in proven regions).
        "classification": classification,
        # The label-deciding kernel source (kernels.kernels_fingerprint): a store is built by one version.
        "kernels_fingerprint": kernels_fingerprint if kernels_fingerprint is not None else _kernels_fingerprint(),
    } | ({} if design_restitution is None else {
        "design_restitution": float(design_restitution),
        "restitution_axis": "ball restitution e_ball; the stabilizing design is held at design_restitution",
    })


@dataclass(frozen=True)
class TemplateArray:
    """One array of the atlas template: the arguments of ``zarr``'s ``create_array`` and its data.

    ``data`` is written with the template; ``None`` (``label``, ``steps``, ``margin``) leaves every
    chunk to the tasks that own it.
    """

    name: str
    dims: tuple[str, ...]
    shape: tuple[int, ...]
    dtype: Any
    chunks: tuple[int, ...]
    fill_value: Any
    attributes: dict[str, Any]
    compressors: Any = "auto"
    data: np.ndarray | None = None

    def create_arguments(self) -> dict[str, Any]:
        """Keyword arguments of ``zarr`` ``Group.create_array`` (``AsyncGroup.create_array``)."""
        return {"name": self.name, "shape": self.shape, "dtype": self.dtype, "chunks": self.chunks,
                "fill_value": self.fill_value, "compressors": self.compressors, "dimension_names": self.dims,
                "attributes": self.attributes}


def _stored_array(name: str, dims: tuple[str, ...], values: np.ndarray, attrs: Mapping[str, Any], *,
                  coordinate: bool = False) -> TemplateArray:
    """A coordinate or catalogue array stored the way ``xarray.Dataset.to_zarr`` stores it.

    One chunk, zarr's default compressors; a float array gets the NaN fill value and, unless it is
    a ``coordinate`` (CF: coordinates carry no ``_FillValue``; xarray's ``_FillValue: None``
    encoding), the base64 ``_FillValue`` attribute xarray writes (so ``xarray.open_zarr`` decodes
    both stores alike); an integer one the dtype's zero, strings zarr's variable-length UTF-8.
    """
    attributes = dict(attrs)
    if values.dtype.kind == "f":
        fill_value = np.nan
        if not coordinate:
            attributes["_FillValue"] = base64.standard_b64encode(np.array(np.nan, values.dtype.newbyteorder("<")).tobytes()).decode()
    elif values.dtype.kind in "OUT":
        fill_value, values = "", values.astype(object)
    else:
        fill_value = 0
    dtype = str if values.dtype.kind == "O" else values.dtype
    return TemplateArray(name, dims, values.shape, dtype, values.shape, fill_value, attributes, data=values)


def template_arrays(
    coords: Mapping[str, np.ndarray],
    chunks: Sequence[int],
    catalogue: Mapping[str, tuple[tuple[str, ...], np.ndarray, dict]],
    orbits: Sequence[tuple[str, int]] | None = None,
) -> list[TemplateArray]:
    """Every array of the atlas template: ``label``/``steps`` (no data), coordinates, catalogue.

    The store it gives is byte-for-byte the one ``xarray.Dataset.to_zarr(..., compute=False)``
    wrote for the same dataset (a test checks it), without importing xarray or dask.

    Args:
        coords: the eight dimension coordinates (:data:`DIMS`), 1-D float64 each.
        chunks: chunk shape over the eight dims (one chunk = one tile).
        catalogue: output of :func:`catalogue_variables`.
        orbits: (name, code) of the ``orbit`` dimension of an [excitation] atlas (MODEL.md 10), whose
            ``coords`` are its own dimensions (e.g. restitution, gamma, phase, x, v); None: the
            thesis's :data:`DIMS` and :data:`ORBIT_NAMES`.
    """
    from zarr.codecs import ZstdCodec

    dims = DIMS if orbits is None else tuple(coords)
    missing = [dim for dim in dims if dim not in coords]
    if missing:
        raise BasinAtlasError(f"coords lacks dimensions {missing}; an atlas has all of {dims}")
    shape = tuple(len(coords[dim]) for dim in dims)
    chunks = tuple(chunks)
    compressors = (ZstdCodec(level=3),)
    label_attrs = dict(LABEL_ATTRS)
    if orbits is not None:  # the flags name the atlas's own orbits (MODEL.md 10)
        names = label_names(orbits)
        label_attrs.update(long_name="orbit reached from the initial state (MODEL.md sections 4 and 10)",
                           flag_values=list(names), valid_min=min(names), valid_max=max(names),
                           flag_meanings=" ".join(names.values()))
    arrays = [
        TemplateArray("label", dims, shape, np.dtype(np.int8), chunks, LABEL_FILL, label_attrs, compressors),
        TemplateArray("steps", dims, shape, np.dtype(np.int16), chunks, STEPS_FILL, dict(STEPS_ATTRS), compressors),
    ]
    attributes = COORDINATE_ATTRS if orbits is None else {**COORDINATE_ATTRS, **EXCITATION_COORDINATE_ATTRS}
    # CF: no _FillValue on coordinate variables.
    arrays += [_stored_array(dim, (dim,), np.asarray(coords[dim], dtype=np.float64), attributes[dim],
                             coordinate=True) for dim in dims]
    codes = ORBIT_CODES if orbits is None else tuple(code for _, code in orbits)
    arrays.append(_stored_array("orbit", ("orbit",), np.array(codes, dtype=np.int8), orbit_attributes(orbits),
                                coordinate=True))
    arrays += [_stored_array(name, dims, values, attrs) for name, (dims, values, attrs) in catalogue.items()]
    return arrays


def margin_array(shape: Sequence[int], chunks: Sequence[int], orbits: int = len(ORBIT_NAMES),
                 dims: Sequence[str] = DIMS) -> dict[str, Any]:
    """Arguments of ``zarr.Group.create_array`` for the derived ``margin`` variable (orbit + the atlas's ``dims``).

    Args:
        shape: the atlas shape over :data:`DIMS`.
        chunks: the tile chunk shape over :data:`DIMS`.  A margin chunk is one orbit of one
            (parameters, phase) slice, up to :data:`MARGIN_CHUNK_EDGE` points per grid axis: a query
            reads one orbit's slice, and the one task per slice is the only writer of its chunks;
            a few large chunks cost finalize far fewer zarr calls than tile-sized ones.
        orbits, dims: the length of the ``orbit`` dimension and the atlas's dimensions (an
            [excitation] atlas's own; the thesis's by default).
    """
    from zarr.codecs import ZstdCodec
    spatial = tuple(min(int(n), MARGIN_CHUNK_EDGE) for n in shape[-2:])
    return {
        "name": "margin",
        "shape": (orbits, *shape),
        "chunks": (1, *(1 for _ in shape[:-2]), *spatial),
        "dtype": "int8",
        "fill_value": MARGIN_FILL,
        "compressors": (ZstdCodec(level=3),),
        "dimension_names": ("orbit", *dims),
        "attributes": MARGIN_ATTRS,
    }
