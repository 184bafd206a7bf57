"""The model an atlas was built with, recovered from the spec stored in the atlas itself.

A build writes its whole spec, as canonical TOML with every key spelled out, into the store's
``spec_toml`` attribute (:func:`atlas.schema.global_attributes`).  Every study that simulates
against an atlas (the reliability study, the planner, the attractor study) recovers the model from
there through :func:`atlas_model`, and only through it: the physical parameters, the trajectory
design (stabilizing h1, a_p, c; chaos stroke A and a_c; transfer a_t) and the simulation settings
are exactly those the labels were computed with.  A store without its spec, or a spec that lacks a
key, is an error: a default would be a silent guess at how the atlas was built.

``atlas`` lies below ``pipeline`` in the layer order (workflows -> publication -> pipeline -> atlas ->
kernels) and never imports it, so the stored TOML is read with :mod:`tomllib` and the key names below. They are the spec format's
names (``workflows/specs/reference.toml``), kept here once: ``pipeline.spec`` imports them.

The example needs a built atlas store, so it is not run as a doctest:

>>> params, settings = atlas_model(atlas.open("reference.zarr"), {"restitution": 0.8})  # doctest: +SKIP
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from typing import Any

from ..kernels import ModelParameters, SimulationSettings
from ..kernels.errors import BasinAtlasError
from .schema import PARAMETER_DIMS, selection_index

__all__ = ["MODEL_KEYS", "OPTIONAL_MODEL_KEYS", "SIMULATION_KEYS", "atlas_model", "require_switching"]

#: Spec key (section, key) -> field of :class:`kernels.ModelParameters` (the spec format's names).
MODEL_KEYS: dict[tuple[str, str], str] = {
    ("model", "gravity"): "gravity",
    ("model", "restitution"): "restitution",
    ("stabilizing", "apex_height"): "apex_height",
    ("stabilizing", "impact_acceleration"): "impact_acceleration",
    ("stabilizing", "start_velocity_factor"): "start_velocity_factor",
    ("chaos", "stroke"): "stroke",
    ("chaos", "acceleration"): "chaos_acceleration",
    ("transition", "acceleration"): "transition_acceleration",
    # Optional: absent, the design follows the ball's restitution (every atlas built before the key).
    ("model", "design_restitution"): "design_restitution",
}
#: Model keys a stored spec may omit (their ModelParameters default, None, is then the build's value).
OPTIONAL_MODEL_KEYS: tuple[tuple[str, str], ...] = (("model", "design_restitution"),)
#: Keys of the spec's ``[simulation]`` section, each a field of :class:`kernels.SimulationSettings`.
SIMULATION_KEYS: tuple[str, ...] = ("max_impacts", "rest_interval", "height_limit", "orbit_tolerance", "classification")

_SPEC_ATTRIBUTE = "spec_toml"
_SELECTABLE = (*PARAMETER_DIMS, "phase")


def require_switching(atlas) -> None:
    """Refuse an atlas without the thesis's switched paddle: an [excitation] atlas (MODEL.md 10) has no
    chaos trajectory, no switching phase and no stabilizing design, so nothing can be planned on it.

    Raises:
        BasinAtlasError: "this atlas has no switching: ...", naming the atlas's excitation and dimensions.
    """
    dataset = getattr(atlas, "dataset", atlas)
    if "label" in getattr(dataset, "data_vars", {}) and "stroke" not in dataset["label"].dims:
        kind = dataset.attrs.get("excitation_kind", "an excitation")
        raise BasinAtlasError(
            f"this atlas has no switching: its paddle is the [excitation] {kind!r} (MODEL.md 10) over "
            f"{tuple(dataset['label'].dims)}, not the thesis's chaos and stabilizing trajectories; the switching "
            "planner needs an atlas of a thesis design (e.g. the built-in spec 'planner')")


def atlas_model(atlas, selection: Mapping[str, float] | None = None) -> tuple[ModelParameters, SimulationSettings]:
    """``(ModelParameters, SimulationSettings)`` an atlas (or one slice of it) was built with.

    Args:
        atlas: an opened :class:`atlas.Atlas`, or its xarray Dataset.
        selection: parameter coordinate values of one slice (``AtlasSlice.selection``), in SI units:
            any of restitution, apex_height, impact_acceleration, stroke, chaos_acceleration (a
            ``phase`` entry is allowed and ignored: it is not a model parameter).  Each must be a
            coordinate value of its axis, and replaces the stored spec's base value.  An axis the
            atlas sweeps must be given; an unswept one takes the spec's value.  ``None`` (default) means no selection: the atlas must sweep nothing.

    Returns:
        The model parameters at the selection and the simulation settings of the build.

    Raises:
        BasinAtlasError: the store has no ``spec_toml`` attribute (it was not built by basin-atlas),
            the spec is not TOML or lacks a key, a stored value is invalid, or the selection names an
            unknown axis, a value off its axis, or leaves out a swept axis.
    """
    dataset = getattr(atlas, "dataset", atlas)
    attrs = getattr(dataset, "attrs", None)
    if attrs is None:
        raise BasinAtlasError(f"atlas={atlas!r} is not an opened atlas; pass basin_atlas.open(store) or its Dataset")
    require_switching(dataset)  # ModelParameters describe the thesis's paddle only
    tables = _stored_spec(attrs)
    selection = dict(selection or {})
    unknown = sorted(set(selection) - set(_SELECTABLE))
    if unknown:
        raise BasinAtlasError(f"selection has unknown key(s) {unknown}; valid keys are {list(_SELECTABLE)}")

    values: dict[str, Any] = {name: _stored_value(tables, section, key) for (section, key), name in MODEL_KEYS.items()
                              if (section, key) not in OPTIONAL_MODEL_KEYS or key in tables.get(section, {})}
    for dim in PARAMETER_DIMS:
        available = dataset[dim].values.tolist() if dim in dataset.coords else None
        if dim in selection:
            # The one selection rule; the model then takes the atlas's own coordinate value.
            values[dim] = (selection[dim] if available is None
                           else available[selection_index(dim, available, selection[dim])])
        elif available is not None and len(available) > 1:
            raise BasinAtlasError(f"selection={selection!r} gives no {dim}; the atlas sweeps it over "
                                  f"{available}, so choose one of those values")
    simulation = {key: _stored_value(tables, "simulation", key) for key in SIMULATION_KEYS
                  if not (key == "classification" and key not in tables.get("simulation", {}))}
    # A spec stored before the key existed has none: every such atlas was built in mode "model",
    # SimulationSettings' default (a fact about those builds, not a guess).
    try:
        return ModelParameters(**values), SimulationSettings(**simulation)
    except BasinAtlasError as error:
        raise BasinAtlasError(f"the atlas's {_SPEC_ATTRIBUTE} attribute (or the selection {selection!r}) does not "
                              f"describe a valid model: {error}") from None


def _stored_spec(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """The stored spec as parsed TOML tables."""
    text = attrs.get(_SPEC_ATTRIBUTE)
    if not text:
        raise BasinAtlasError(f"the store has no {_SPEC_ATTRIBUTE!r} attribute (attributes: {sorted(attrs)}), so the "
                              "model it was built with is unknown; open an atlas built by `basin-atlas build`")
    if not isinstance(text, str):
        raise BasinAtlasError(f"the store's {_SPEC_ATTRIBUTE!r} attribute is {type(text).__name__}, not the spec's "
                              "TOML text; open an atlas built by `basin-atlas build`")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise BasinAtlasError(f"the store's {_SPEC_ATTRIBUTE!r} attribute is not valid TOML ({error}); "
                              "open an atlas built by `basin-atlas build`") from None


def _stored_value(tables: Mapping[str, Any], section: str, key: str) -> Any:
    table = tables.get(section)
    if not isinstance(table, Mapping) or key not in table:
        raise BasinAtlasError(f"the store's {_SPEC_ATTRIBUTE!r} attribute has no [{section}] {key}; the model needs "
                              f"it (a spec stored by `basin-atlas build` spells out every key)")
    return table[key]
